"""``.. shbench-registry:: KIND``: a plugin kind's registered plugins, read from its registry.

KIND is ``representations`` (:mod:`harness.representations`), ``engines``
(:data:`harness.engines.FORMATS`) or ``materials`` (``harness.materials``, when that plugin kind
exists: its ``material_names()`` / ``get_material()`` or a ``MATERIALS`` / ``_REGISTRY`` dict).
The tables list what the registries hold at build time, so a new plugin appears without an edit
here.
"""

from __future__ import annotations

import importlib

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.errors import ExtensionError
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles


def _esc(text) -> str:
    return " ".join(str(text or "").split()).replace("|", "\\|").replace("*", "\\*").replace("`", "\\`")


def _table(header, rows, widths) -> list[str]:
    out = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header, *rows]:
        for i, cell in enumerate(row):
            out.append(("   * - " if i == 0 else "     - ") + (cell or " "))
    return out + [""]


def representation_rows():
    from harness.representations import get_representation, representation_names

    rows = []
    for name in representation_names():
        rep = get_representation(name)
        rows.append([f"``{name}``", str(rep.floats_per_channel), f"``{type(rep).__module__}``",
                     _esc(getattr(rep, "family", "")), _esc(rep.citation)])
    return _table(["name", "floats / channel", "module", "family", "citation"], rows, "18 10 26 8 38")


def engine_rows():
    from harness.engines import FORMATS

    rows = []
    for name, fmt in FORMATS.items():
        variants = "; ".join(f"``{v}``: {_esc(d)}" for v, d in fmt.variants.items())
        aliases = ", ".join(f"``{a}``" for a in fmt.aliases) or " "
        rows.append([f"``{name}``", aliases, variants, _esc(fmt.source)])
    return _table(["name", "aliases", "variants (the first is the default)", "source"], rows, "12 10 48 30")


def material_rows():
    try:
        mod = importlib.import_module("harness.materials")
    except ModuleNotFoundError:
        mod = None
    if mod is None or getattr(mod, "__file__", None) is None:  # absent, or a folder without __init__.py yet
        return ["*The material plugin kind is not in this checkout yet.*", ""]
    names = None
    for attr in ("material_names", "names"):
        if callable(getattr(mod, attr, None)):
            names = tuple(getattr(mod, attr)())
            break
    registry = None
    for attr in ("MATERIALS", "_REGISTRY", "REGISTRY"):
        if isinstance(getattr(mod, attr, None), dict):
            registry = getattr(mod, attr)
            break
    if names is None and registry is not None:
        names = tuple(registry)
    if names is None:
        raise ExtensionError("harness.materials has no material_names() or registry dict to document")
    get = getattr(mod, "get_material", None)
    rows = []
    for name in names:
        plugin = None
        if callable(get):
            try:
                plugin = get(name)
            except Exception:  # a constructor that needs arguments: document the registry entry
                plugin = None
        if plugin is None and registry is not None:
            plugin = registry.get(name)
        doc = (getattr(plugin, "__doc__", "") or "").strip().split("\n\n")[0]
        module = getattr(type(plugin), "__module__", "") if plugin is not None else ""
        rows.append([f"``{name}``", f"``{module}``" if module else " ", _esc(getattr(plugin, "citation", "")
                                                                            or doc)])
    return _table(["name", "module", "what (citation or docstring)"], rows, "20 30 50")


KINDS = {"representations": representation_rows, "engines": engine_rows, "materials": material_rows}


class RegistryDirective(SphinxDirective):
    required_arguments = 1
    has_content = False

    def run(self):
        kind = self.arguments[0]
        if kind not in KINDS:
            raise self.error(f"unknown plugin kind {kind!r}; choose one of {', '.join(KINDS)}")
        node = nodes.section()
        node.document = self.state.document
        nested_parse_with_titles(self.state, StringList(KINDS[kind](), source=f"shbench-registry {kind}"), node)
        return node.children


def setup(app):
    app.add_directive("shbench-registry", RegistryDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
