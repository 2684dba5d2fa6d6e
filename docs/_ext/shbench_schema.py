"""Sphinx directives that document the sweep and gate configurations from their own schema.

``.. shbench-sweep-config::`` lists every TOML key that :func:`harness.sweep.config.from_dict`
accepts (the key sets ``_TOP_KEYS`` / ``_TABLE_KEYS`` it checks against), the
:class:`~harness.sweep.config.SweepConfig` / :class:`~harness.sweep.config.GroundTruthConfig`
field each key fills, its type and default (read from the dataclasses) and its description (the
class's numpydoc ``Attributes``, else the field's trailing source comment, else the small table
``EXTRA`` below). A key that maps to no field, a field that no key reaches, or an ``EXTRA``
entry for a key that does not exist fails the build, so the page cannot drift from the code.

``.. shbench-gate-config::`` lists :class:`~harness.gate.config.GateConfig`'s dataclass tree
(section, field, type, default, comment).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import textwrap
import tokenize

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.errors import ExtensionError
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

# Descriptions of keys whose dataclass field documents itself nowhere else (GroundTruthConfig's
# fields are described in its prose docstring, not field by field). Keyed by the TOML key.
EXTRA = {
    "ground_truth.spp": "samples per pixel of the first Mitsuba render (two halves of spp/2 with different seeds "
                        "give the per-pixel variance, the noise floor)",
    "ground_truth.sampler": "Mitsuba sampler of the ground truth",
    "ground_truth.max_depth": "path length of the `path` integrator: 2 = direct light with shadows, -1 = unlimited",
    "ground_truth.resolution": "image width and height in pixels of every render of the sweep",
    "ground_truth.seed": "seed of the ground-truth render",
    "ground_truth.variant": "Mitsuba variant: `auto` (cuda_ad_rgb with a GPU, else llvm_ad_rgb), `llvm_ad_rgb`, "
                            "`cuda_ad_rgb` or `scalar_rgb`",
    "ground_truth.subpixel": "G-buffer rays per pixel side: the SH image averages the pixel footprint like the "
                             "GT's box filter",
    "ground_truth.target_noise": "a relative RMS noise floor the progressive GT reaches as well (0: only the "
                                 "1/3-of-the-smallest-error rule)",
    "ground_truth.max_spp": "progressive GT: refine up to this many spp (0 = `spp`: no refinement)",
    "ground_truth.reference": "`auto`: the exact reference on convex scenes (the Mitsuba GT still rendered as its "
                              "validation); `mitsuba`: always the path tracer",
    "quadrature.enabled": "include the exact quadrature method",
    "seeds": "MC seeds (repeats): a count N (seeds 0..N-1) or a list",
    "name": "the sweep's name (recorded in results.json)",
    "rotations.angles": "rotating environment: angles in degrees about `axis` (empty or absent: no rotation "
                        "study); Mitsuba renders the rotated map, the SH lighting is the unrotated projection "
                        "rotated by `rotate_coefficients`",
    "rotations.axis": "rotation axis [x, y, z], world frame, non-zero",
    "rotations.scenes": "scenes of the rotation study (a non-empty list when `angles` is set)",
    "rotations.envmaps": "envmaps of the rotation study (a non-empty list when `angles` is set)",
    "rotations.degrees": "SH degrees of the rotation study, each at most max(`degrees`); default: [max(degrees)]",
}


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (tuple, list)):
        if value and all(isinstance(v, int) and not isinstance(v, bool) for v in value) and len(value) > 4 and \
                list(value) == list(range(value[0], value[0] + len(value))):
            return f"[{value[0]}, {value[1]}, ..., {value[-1]}]"
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if dataclasses.is_dataclass(value):
        return f"{type(value).__name__}()"
    return repr(value)


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        return f.default_factory()  # type: ignore[misc]
    return dataclasses.MISSING


def field_comments(cls) -> dict[str, str]:
    """``{field: trailing comment}`` of a dataclass's field lines in its source."""
    source = textwrap.dedent(inspect.getsource(cls))
    lines = source.splitlines()
    tree = ast.parse(source)
    comments = {}
    by_line = {}
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            by_line[tok.start[0]] = tok.string.lstrip("#").strip()
    for node in tree.body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            for line in range(node.lineno, (node.end_lineno or node.lineno) + 1):
                if line in by_line:
                    comments[node.target.id] = by_line[line]
                    break
    del lines
    return comments


def attribute_docs(cls) -> dict[str, str]:
    """``{field: description}`` from the numpydoc ``Attributes`` section of ``cls``'s docstring.

    Read line by line (``name[, name] : text`` then more-indented continuation lines), because
    these entries often put the whole description after the colon, where a type would go.
    """
    lines = (inspect.getdoc(cls) or "").splitlines()
    out: dict[str, str] = {}
    try:
        start = next(k for k, line in enumerate(lines) if line.strip() == "Attributes"
                     and k + 1 < len(lines) and set(lines[k + 1].strip()) == {"-"})
    except StopIteration:
        return out
    names: list[str] = []
    parts: list[str] = []

    def flush():
        if parts and parts[0].startswith("{") and parts[0].endswith("}") and len(parts) > 1:
            parts[0] += ":"  # a choice set, then its explanation
        for name in names:
            out[name] = " ".join(parts).strip()

    for line in lines[start + 2:]:
        if not line.strip():
            continue
        if not line.startswith(" "):
            if " : " not in line and not line.rstrip().endswith(":"):
                break  # the next section
            flush()
            head, _, rest = line.partition(" : ") if " : " in line else (line.rstrip(":"), "", "")
            names, parts = [n.strip() for n in head.split(",")], [rest.strip()]
        else:
            parts.append(line.strip())
    flush()
    return out


def sweep_keys():
    """Rows (toml key, dataclass, field) for every key the sweep config accepts; checked both ways."""
    from harness.sweep import config as cfg

    sweep_fields = {f.name: f for f in dataclasses.fields(cfg.SweepConfig)}
    gt_fields = {f.name: f for f in dataclasses.fields(cfg.GroundTruthConfig)}
    table_rule = {  # how from_dict names the field a table's key fills
        "quadrature": lambda k: {"enabled": "quadrature"}.get(k, k),
        "mc": lambda k: {"samplers": "samplers", "samples": "samples"}.get(k, f"mc_{k}"),
        "prt": lambda k: f"prt_{k}",
        "report": lambda k: k,
        "rotations": lambda k: f"rotation_{k}",
    }
    rows = []
    reached = set()
    for key in sorted(cfg._TOP_KEYS - set(cfg._TABLE_KEYS), key=lambda k: (k not in ("name",), k)):
        if key not in sweep_fields:
            raise ExtensionError(f"sweep config: top-level key {key!r} fills no SweepConfig field")
        rows.append((key, cfg.SweepConfig, sweep_fields[key]))
        reached.add(key)
    known = [t for t in ("quadrature", "mc", "ground_truth", "prt", "rotations", "report") if t in cfg._TABLE_KEYS]
    others = sorted(set(cfg._TABLE_KEYS) - set(known))

    irregular = {"materials.methods": "glossy_methods"}  # keys whose field name follows no rule

    def generic_rule(table):  # a table added later: [materials] names -> material_names, and so on
        def rule(key):
            if f"{table}.{key}" in irregular:
                return irregular[f"{table}.{key}"]
            for name in (f"{table.rstrip('s')}_{key}", f"{table}_{key}", key):
                if name in sweep_fields:
                    return name
            return f"{table.rstrip('s')}_{key}"
        return rule

    for table in others:
        table_rule[table] = generic_rule(table)
    for table in known + others:
        for key in sorted(cfg._TABLE_KEYS[table]):
            if table == "ground_truth":
                rows.append((f"{table}.{key}", cfg.GroundTruthConfig, gt_fields[key]))
                continue
            name = table_rule[table](key)
            if name not in sweep_fields:
                raise ExtensionError(f"sweep config: key {table}.{key} fills no SweepConfig field ({name!r})")
            rows.append((f"{table}.{key}", cfg.SweepConfig, sweep_fields[name]))
            reached.add(name)
    unreached = set(sweep_fields) - reached - {"ground_truth"}
    if unreached:
        raise ExtensionError(f"sweep config: SweepConfig fields {sorted(unreached)} have no TOML key here")
    unknown_extra = set(EXTRA) - {r[0] for r in rows}
    if unknown_extra:
        raise ExtensionError(f"docs/_ext/shbench_schema.py EXTRA describes keys that do not exist: {sorted(unknown_extra)}")
    return rows


def _cell(text: str) -> list[str]:
    return (text or " ").replace("\n", " ").split("\n")


def _list_table(header: list[str], rows: list[list[str]], widths: str) -> list[str]:
    out = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header, *rows]:
        for i, cell in enumerate(row):
            out.append(("   * - " if i == 0 else "     - ") + (cell or " "))
    out.append("")
    return out


class SweepConfigDirective(SphinxDirective):
    has_content = False

    def run(self):
        from harness.sweep import config as cfg

        docs = {cfg.SweepConfig: attribute_docs(cfg.SweepConfig), cfg.GroundTruthConfig: {}}
        comments = {cls: field_comments(cls) for cls in docs}
        rows_by_table: dict[str, list[list[str]]] = {}
        for key, cls, f in sweep_keys():
            table = key.split(".")[0] if "." in key else ""
            text = EXTRA.get(key) or docs[cls].get(f.name) or comments[cls].get(f.name)
            if not text:
                logger.warning(f"sweep config key {key} ({cls.__name__}.{f.name}) has no description: "
                               "add it to the dataclass's docstring (or docs/_ext/shbench_schema.py EXTRA)",
                               location=self.get_location())
                text = ""
            default = _default(f)
            rows_by_table.setdefault(table, []).append(
                [f"``{key.split('.')[-1]}``", f"``{f.type}``", f"``{_toml_value(default)}``",
                 f"``{cls.__name__}.{f.name}``", text.replace("|", "\\|")])
        lines: list[str] = []
        for table, rows in rows_by_table.items():
            title = "Top level" if not table else f"``[{table}]``"
            lines += [title, "-" * len(title), ""]
            lines += _list_table(["key", "type", "default", "field", "meaning"], rows, "12 14 16 18 40")
        node = nodes.section()
        node.document = self.state.document
        from sphinx.util.nodes import nested_parse_with_titles

        nested_parse_with_titles(self.state, StringList(lines, source="shbench-sweep-config"), node)
        return node.children


class GateConfigDirective(SphinxDirective):
    has_content = False

    def run(self):
        from harness.gate import config as gcfg

        lines: list[str] = []

        def describe(cls, prefix: str):
            comments = field_comments(cls)
            rows, subs = [], []
            for f in dataclasses.fields(cls):
                default = _default(f)
                if dataclasses.is_dataclass(default) and not isinstance(default, type):
                    subs.append((f.name, type(default)))
                    continue
                if f.name == "source":
                    continue
                rows.append([f"``{f.name}``", f"``{f.type}``", f"``{_toml_value(default)}``",
                             comments.get(f.name, "").replace("|", "\\|")])
            title = "Top level" if not prefix else f"``[{prefix}]`` (``{cls.__name__}``)"
            doc = (inspect.getdoc(cls) or "").split("\n\n")[0].replace("\n", " ")
            lines.extend([title, "-" * len(title), "", doc, ""])
            lines.extend(_list_table(["field", "type", "default", "comment"], rows, "18 22 20 40"))
            for name, sub in subs:
                describe(sub, name)

        describe(gcfg.GateConfig, "")
        node = nodes.section()
        node.document = self.state.document
        from sphinx.util.nodes import nested_parse_with_titles

        nested_parse_with_titles(self.state, StringList(lines, source="shbench-gate-config"), node)
        return node.children


def setup(app):
    app.add_directive("shbench-sweep-config", SweepConfigDirective)
    app.add_directive("shbench-gate-config", GateConfigDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
