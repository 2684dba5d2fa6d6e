"""Sphinx configuration of the shbench documentation (``bash run.sh docs``).

Builds offline: no intersphinx, no remote images, nothing fetched.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(DOCS / "_ext"))

import harness  # noqa: E402

project = "shbench"
author = "the shbench authors"
copyright = "the shbench authors (BSD-3-Clause)"
release = harness.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "shbench_schema",
    "shbench_cli",
    "shbench_plugins",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "examples/README.rst", "**/GALLERY_HEADER.rst"]
root_doc = "index"

myst_enable_extensions: list[str] = ["deflist"]  # the method lists of glossy.md and scoring.md
myst_heading_anchors = 3

# Offline: no maths extension (MathJax would be fetched from a CDN); formulas are written in
# Unicode or as literals, as in the docstrings.

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

html_theme = "furo"
html_title = f"shbench {release}"
html_show_sourcelink = False

sphinx_gallery_conf = {
    "examples_dirs": str(DOCS / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "plot_gallery": os.environ.get("SHBENCH_DOCS_GALLERY", "True"),
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "matplotlib_animations": False,
    "image_scrapers": ("matplotlib",),
    "reference_url": {},
    "backreferences_dir": None,
    "doc_module": (),
}

nitpicky = False
suppress_warnings = ["config.cache"]
smartquotes = False  # "--degree" stays two hyphens, quotes stay straight (CLI text and TOML)
