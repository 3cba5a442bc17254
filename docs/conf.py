"""Sphinx configuration of the hybrid-deepc documentation (``make docs``)."""

import sys
from pathlib import Path

from hybrid_deepc import __version__

sys.path.insert(0, str(Path(__file__).parent))
from api_pages import write_pages

project = "hybrid-deepc"
author = "hybrid-deepc developers"
release = __version__
version = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
]

exclude_patterns = ["_build"]

# numpydoc docstrings, rendered by napoleon
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
# Types as written (shapes such as "(n, m)" are not cross-references to attributes n, m)
napoleon_use_param = False

# The API reference: one page per module of hybrid_deepc, written by api_pages
# into api/generated (not tracked) at every build.
write_pages(Path(__file__).parent / "api" / "generated")
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"show-inheritance": True}

html_theme = "alabaster"
html_title = f"hybrid-deepc {release}"
html_theme_options = {
    "description": "hybrid data-driven predictive control",
    "fixed_sidebar": True,
    "show_powered_by": False,
}
html_show_sphinx = False

# The Python domain splits an attribute's type ("numpy.ndarray, shape (n, m)")
# into words and looks each up; a shape letter that several classes use as an
# attribute name (n, m, p) is reported as an ambiguous reference. Those words
# are dimensions, not references: keep those reports out of the build.
suppress_warnings = ["ref.python"]


def resolve_in_parent_packages(app, env, node, contnode):
    """Resolve ``X.y`` written in module ``a.b.c`` as ``a.b.X.y`` or ``a.X.y`` when only
    a parent package documents ``X`` (see api_pages: re-exported objects live there)."""
    if node.get("refdomain") != "py" or not node.get("py:module"):
        return None
    domain = env.get_domain("py")
    module, target = node["py:module"], node["reftarget"]
    while "." in module:
        module = module.rpartition(".")[0]
        if f"{module}.{target}" in domain.objects:
            return domain.resolve_xref(
                env,
                node["refdoc"],
                app.builder,
                node["reftype"],
                f"{module}.{target}",
                node,
                contnode,
            )
    return None


def setup(app):
    app.connect("missing-reference", resolve_in_parent_packages)
