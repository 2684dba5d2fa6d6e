"""``shbench report``: regenerate report.html and summary.md of a results folder."""

from __future__ import annotations


def add_parser(sub):
    p = sub.add_parser("report", help="regenerate report.html / summary.md from a results folder")
    p.add_argument("folder", metavar="DIR", help="a folder written by `shbench sweep`")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..report import write_report

    print(f"wrote {write_report(args.folder)}")
    return 0
