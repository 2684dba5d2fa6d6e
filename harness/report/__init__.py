"""Reports from a results folder: ``report.html`` (opens offline from ``file:``; the sweep's
``images/`` beside it) and ``summary.md``; :func:`findings`, the sentences that open the page."""

from .findings import Finding, findings
from .html import write_report
from .summary import summary_table

__all__ = ["Finding", "findings", "write_report", "summary_table"]
