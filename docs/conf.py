"""Sphinx configuration of the roboctrl documentation (``make docs``).

The front page is the formulary map (``formulary.md``); one page per formulary section is
generated from it at build time with the section's example plot (``_ext/formulary_pages.py``);
the API reference comes from the docstrings (autodoc + napoleon for the numpydoc sections).
Maths is MathML written at build time (``_ext/mathml_math.py``): the site needs no network.
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(HERE.parent / "src"))

project = "roboctrl"
author = "roboctrl developers"
copyright = "roboctrl developers"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "mathml_math",
    "docstring_rst",
    "formulary_pages",
    "api_pages",
]
html_math_renderer = "mathml"

root_doc = "index"
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "formulary.md", "README.md"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 0

autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"      # the numpydoc sections give the types; signatures stay short
autodoc_typehints_format = "short"
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_param = False      # types stay text: "(T, *batch, n)" is a shape, not a reference
napoleon_use_keyword = False
napoleon_use_ivar = True        # an Attributes section is a field list (autodoc lists members)

html_theme = "furo"
html_title = "roboctrl"
html_static_path = ["_static"]
html_css_files = ["roboctrl.css"]
html_permalinks_icon = "¶"
html_show_sourcelink = False
html_copy_source = False
