"""Sphinx configuration of vitrail's API reference (``make docs``).

The reference is built from the numpydoc docstrings of the public names (``vitrail.__all__``
and the engine-process contract) by autodoc and napoleon; warnings are errors.
"""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "engine"))  # the sources beside this file, installed or not

import vitrail  # noqa: E402

project = "vitrail"
author = "vitrail developers"
copyright = "2026, vitrail developers"
release = vitrail.__version__
version = ".".join(release.split(".")[:2])

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
# Only the reference's own .rst files; the Markdown pages are published as they are.
source_suffix = {".rst": "restructuredtext"}
exclude_patterns = ["_build", "images"]
root_doc = "index"

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True, "show-inheritance": True}

html_theme = "alabaster"
html_static_path: list[str] = []
