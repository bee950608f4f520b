"""Sphinx configuration of the wmr-control API reference (numpydoc docstrings)."""

from __future__ import annotations

import os
import sys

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
    "myst_parser",
]

# The design notes are Markdown, rendered by MyST (myst-parser, in the test
# extra) like the .rst pages; every page is in the index's toctree.
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
myst_heading_anchors = 4  # [text](design.md#section-title) links resolve
myst_enable_extensions = ["dollarmath"]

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
.. |deviation| replace:: \|deviation\|
"""
