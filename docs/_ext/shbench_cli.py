"""``.. shbench-cli::``: the command-line reference, generated from ``harness.cli.build_parser()``.

One section per sub-command (in ``harness.cli.COMMANDS`` order): its usage line, its description,
and a table of its arguments (names, metavar, default, help) as argparse itself holds them, so the
page cannot drift from the parser.
"""

from __future__ import annotations

import argparse

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def _escape(text: str) -> str:
    return (text or "").replace("\\", "\\\\").replace("*", "\\*").replace("`", "\\`").replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _arguments(parser: argparse.ArgumentParser) -> list[list[str]]:
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        if action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            metavar = ""
            if action.nargs != 0:
                metavar = action.metavar or action.dest.upper()
                if isinstance(metavar, tuple):
                    metavar = " ".join(metavar)
            names = ", ".join(f"{o} {metavar}".strip() for o in action.option_strings)
        else:
            names = action.metavar or action.dest
            if isinstance(names, tuple):
                names = " ".join(names)
        default = ""
        if action.option_strings and action.nargs != 0 and action.default not in (None, argparse.SUPPRESS):
            default = f"``{action.default!r}``"
        help_text = _escape(action.help % vars(action) if action.help and "%(" in action.help else action.help or "")
        if action.choices and not isinstance(action, argparse._SubParsersAction):
            help_text += f" (choices: {', '.join(f'``{c}``' for c in action.choices)})"
        rows.append([f"``{names}``", default, help_text])
    return rows


def _table(rows: list[list[str]]) -> list[str]:
    out = [".. list-table::", "   :header-rows: 1", "   :widths: 30 15 55", ""]
    for row in [["argument", "default", "meaning"], *rows]:
        for i, cell in enumerate(row):
            out.append(("   * - " if i == 0 else "     - ") + (cell or " "))
    return out + [""]


class CliDirective(SphinxDirective):
    has_content = False

    def run(self):
        from harness.cli import COMMANDS, build_parser

        parser = build_parser()
        subs = _subparsers(parser)
        lines: list[str] = []
        for name in COMMANDS:
            sub = subs[name]
            title = f"``shbench {name}``"
            lines += [f".. _cli-{name}:", "", title, "-" * len(title), ""]
            usage = " ".join(sub.format_usage().replace("usage:", "").split())
            lines += ["::", "", f"   {usage}", ""]
            description = sub.description or ""
            if description:
                lines += [_escape(" ".join(description.split())), ""]
            rows = _arguments(sub)
            if rows:
                lines += _table(rows)
        node = nodes.section()
        node.document = self.state.document
        nested_parse_with_titles(self.state, StringList(lines, source="shbench-cli"), node)
        return node.children


def setup(app):
    app.add_directive("shbench-cli", CliDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
