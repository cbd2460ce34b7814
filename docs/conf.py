"""Sphinx configuration: the API reference from the numpydoc docstrings, the notebooks as
stored (never executed here), and the architecture page."""

from __future__ import annotations

import shutil
from pathlib import Path

import acrobot_ocp

ROOT = Path(__file__).resolve().parents[1]

project = "acrobot_ocp"
author = "acrobot_ocp developers"
release = version = acrobot_ocp.__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.mathjax", "numpydoc", "myst_nb"]
source_suffix = {".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints"]

# The notebooks live at the top of the repository; Sphinx reads sources only below docs/, so
# a copy is made for each build (ignored by git). Outputs are not stored in git, so the pages
# show the code and the prose; run the notebooks to see the figures.
_notebooks = Path(__file__).parent / "notebooks"
shutil.rmtree(_notebooks, ignore_errors=True)
shutil.copytree(ROOT / "notebooks", _notebooks, ignore=shutil.ignore_patterns("*.py", ".*"))
nb_execution_mode = "off"

autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc's Parameters sections already state the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

html_theme = "alabaster"
html_title = "acrobot_ocp"
