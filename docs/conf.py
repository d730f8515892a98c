"""Sphinx configuration: Markdown pages (myst-parser) and the API reference from the numpydoc
docstrings of the packages (autosummary). Build: ``sphinx-build -W --keep-going -b html docs
out/docs`` (``tests/test_docs_build.py`` runs it with warnings as errors)."""

import os
import re
import sys
from pathlib import Path

# the repository's root: the packages are imported from it (VARLOAD_ROOT when the pages are
# built from a copy, as the test does)
ROOT = Path(os.environ.get("VARLOAD_ROOT", Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(ROOT))

from varload.fmus.base import VERSION  # noqa: E402  (after the path is set)

project = "varload"
author = "the varload developers"
release = version = VERSION

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.autosummary", "numpydoc", "sphinx.ext.mathjax"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
myst_heading_anchors = 3  # [text](page.md#a-heading) links to headings
myst_enable_extensions = ["dollarmath"]

autosummary_generate = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc would list them again
numpydoc_class_members_toctree = False

html_theme = "alabaster"
html_title = f"varload {release}"


def _bars_are_absolute_values(app, what, name, obj, options, lines):
    """The docstrings are plain text in numpydoc sections: ``|x|`` is an absolute value and
    ``||x||`` a norm, never a reStructuredText substitution, so every bar outside an inline
    literal is escaped."""
    for i, line in enumerate(lines):
        parts = re.split(r"(``.+?``)", line)
        lines[i] = "".join(p if p.startswith("``") else p.replace("|", r"\|") for p in parts)


def setup(app):
    app.connect("autodoc-process-docstring", _bars_are_absolute_values, priority=600)  # after numpydoc
