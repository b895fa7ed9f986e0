"""Sphinx configuration of the fpe-arrival documentation (see docs/developer.md).

Build (warnings are errors)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The build runs code: sphinx-gallery executes ``docs/examples/NN_*.py`` into ``docs/auto_examples/``,
and ``docs/_ext/quick_figures.py`` runs ``fpe figures --quick`` into ``docs/_generated/figures/``
(both cached between builds, both git-ignored; any failure fails the build).
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "fpe-arrival"
author = "fpe-arrival developers"
copyright = "fpe-arrival developers"
release = importlib.metadata.version("fpe-arrival")
version = release

extensions = [
    "myst_parser",  # the pages are Markdown (MyST)
    "sphinx.ext.autodoc",  # API reference from the docstrings
    "numpydoc",  # the docstrings are numpydoc-style
    "sphinx.ext.mathjax",  # .. math:: in docstrings and $$ blocks in the pages
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",  # docs/examples -> docs/auto_examples, run with their figures and output
    "quick_figures",  # docs/_ext: `fpe figures --quick` at build time, the {fpe-figure} directive
]
# No intersphinx: the build must work offline (CI has no access to other docs sites).

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
root_doc = "index"
# docs/examples is the gallery's source; the pages built from it live in auto_examples/
exclude_patterns = ["_build", "_ext", "_generated", "examples"]

# sphinx-gallery: every docs/examples/NN_*.py is executed (Agg backend) and rendered with its
# output and figures; a failing example fails the build.  Other *.py in that folder are ignored.
sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/\d\d_[^/]+\.py$",
    "ignore_pattern": r"(^|/)(?!\d\d_)[^/]+\.py$",
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": False,  # run them all, then fail the build listing every broken one
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "remove_config_comments": True,
    "min_reported_time": 1,
    "show_memory": False,
}

# quick figures: number of `fpe figures --quick` processes run side by side (0 = the number of
# cores, at most 4); the figures do not depend on it.
quick_figures_jobs = int(os.environ.get("FPE_DOCS_JOBS", "0"))

# MyST: $...$ and $$...$$ math, ::: fences, definition lists, anchors for ## headings
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_dmath_double_inline = True

# autodoc + numpydoc
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "signature"
autoclass_content = "class"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "furo"
html_title = f"fpe-arrival {release}"
pygments_style = "sphinx"


# ---------------------------------------------------------------------------
# The docstrings write plain-text math so that they read well in help():
# |x| is an absolute value, not a reStructuredText substitution.  Escape every
# "|" outside ``literals``, :math:`roles`, `interpreted text`, ".. math::"
# blocks and "::" literal blocks before docutils sees it.
# ---------------------------------------------------------------------------
_PROTECTED = re.compile(r"(``.*?``|:[a-z:]+:`[^`]*`|`[^`]*`)")


def _escape_bars(line: str) -> str:
    parts = _PROTECTED.split(line)
    return "".join(p if i % 2 else re.sub(r"(?<!\\)\|", r"\\|", p) for i, p in enumerate(parts))


def _escape_docstring_bars(app, what, name, obj, options, lines) -> None:
    block_indent = None  # indentation of the directive that opened a math / literal block
    for i, line in enumerate(lines):
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if block_indent is not None:
            if not stripped or indent > block_indent:
                continue
            block_indent = None
        if stripped.startswith(".. math::"):
            block_indent = indent
            continue
        if stripped.startswith(".. "):
            continue
        lines[i] = _escape_bars(line)
        if stripped.endswith("::"):
            block_indent = indent


def setup(app):
    # before numpydoc (priority 500) so that the parsed sections see the escaped text
    app.connect("autodoc-process-docstring", _escape_docstring_bars, priority=100)
