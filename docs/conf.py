"""Sphinx configuration of the wmr-control API reference (numpydoc docstrings)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

sys.path.insert(0, os.path.abspath(".."))

import wmr_control  # noqa: E402

project = "wmr-control"
author = "wmr-control contributors"
copyright = "2026, wmr-control contributors"
release = version = wmr_control.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
]

# Only the .rst pages are Sphinx sources; the design notes are Markdown (no
# Markdown parser is a dependency) and are copied next to the HTML as they are.
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = ["_build", "*.md"]
html_extra_path = sorted(p.name for p in Path(__file__).resolve().parent.glob("*.md"))

autosummary_generate = False
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"  # the numpydoc sections state the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_static_path: list[str] = []

# Docstrings write absolute values as |s_i| in plain text; reStructuredText
# would read that as a substitution, so it is defined as itself.
rst_prolog = r"""
.. |s_i| replace:: \|s_i\|
"""
