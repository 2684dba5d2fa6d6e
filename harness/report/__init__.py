"""Reports from a results folder: ``report.html`` (self-contained) and ``summary.md``."""

from .html import write_report
from .summary import summary_table

__all__ = ["write_report", "summary_table"]
