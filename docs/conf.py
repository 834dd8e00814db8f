"""Sphinx configuration of damper_casadi's documentation (``python -m sphinx -W docs OUT``).

The guide, the notebooks, the command and API references are written from the project's
sources by ``_ext/generated.py`` at the start of every build.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

from damper_casadi._version import __version__  # noqa: E402

project = "damper_casadi"
author = "the damper_casadi developers"
copyright = "2026, the damper_casadi developers"
release = version = __version__

extensions = [
    "generated",
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
]

# notebooks are shown with the outputs stored in them; the test suite executes them
nb_execution_mode = "off"
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"exclude-members": "__init__, __new__"}
napoleon_numpy_docstring = True
napoleon_google_docstring = False

exclude_patterns = ["_build", "_ext", "*.png"]
html_theme = "furo"
html_title = f"damper_casadi {release}"
