"""Sphinx configuration of the arm_sqp docs (see building.md for how to build them).

The build is strict: ``sphinx-build -W --keep-going -n`` in ``.ci/run`` turns every warning,
every unresolved cross-reference included, into an error.  It needs no network.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import arm_sqp

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

project = "arm_sqp"
author = "arm_sqp developers"
copyright = "arm_sqp developers"  # noqa: A001 - Sphinx's name
version = release = arm_sqp.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",  # the page loads MathJax when it is read; the build needs no network
    "numpydoc",
    "myst_parser",
    "arm_sqp_docs",
]

root_doc = "index"
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "README.md"]
templates_path: list[str] = []

# -- the API reference ------------------------------------------------------------------------
# Public pages, one per package or top-level module; an object is documented on the most
# specific page that exports it (arm_sqp.Arm is documented as arm_sqp.model.Arm).
arm_sqp_api_pages = [
    "arm_sqp",
    "arm_sqp.model",
    "arm_sqp.dynamics",
    "arm_sqp.ocp",
    "arm_sqp.qp",
    "arm_sqp.sqp",
    "arm_sqp.mpc",
    "arm_sqp.estimation",
    "arm_sqp.viz",
    "arm_sqp.sweep",
    "arm_sqp.trajectories",
    "arm_sqp.errors",
    "arm_sqp.limits",
    "arm_sqp.expressions",
    "arm_sqp.cli",
]

autodoc_member_order = "bysource"
autodoc_preserve_defaults = True  # ``x0=REPORT_X0``, not the array's repr
autodoc_typehints = "signature"
autodoc_typehints_format = "short"
autodoc_class_signature = "mixed"
autodoc_inherit_docstrings = True
python_maximum_signature_line_length = 96  # longer signatures: one parameter per line
add_module_names = False
toc_object_entries_show_parents = "hide"

# numpydoc renders parameter types as text (numpydoc_xref_param_type is off): "float,
# optional" is prose, not a cross-reference to a class named "optional".
numpydoc_show_class_members = False  # autodoc's :members: documents them
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True
numpydoc_xref_param_type = False

# -- unresolved references --------------------------------------------------------------------
# nitpicky: every reference must resolve.  arm_sqp's own names resolve by any import path
# (docs/_ext/arm_sqp_docs.py); other libraries' types have no page here, since the build loads
# no intersphinx inventory (no network), so only those are ignored.
nitpicky = True
# the libraries arm_sqp depends on (pyproject.toml, its extras), under their import names
# and the aliases the package imports them as
_OTHERS = [
    *("numpy", "np", "scipy", "matplotlib", "mpl", "pinocchio", "pin", "coal", "casadi", "ca"),
    *("osqp", "qpsolvers", "piqp", "yourdfpy", "meshcat", "example_robot_data", "mujoco"),
    *("dask", "distributed", "pandas", "pd", "pyarrow"),
]
_STDLIB = sorted(sys.stdlib_module_names)
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(map(re.escape, _OTHERS))})(\..+)?"),
    # the standard library's modules, and anything in them (pathlib.Path, collections.abc.*);
    # a bare name such as ``signal`` only as a module, so that an arm_sqp name that happens to
    # be spelled like a standard module still has to resolve
    (r"py:.*", rf"({'|'.join(map(re.escape, _STDLIB))})\..+"),
    (r"py:mod", rf"({'|'.join(map(re.escape, _STDLIB))})"),
]

# -- markdown pages ---------------------------------------------------------------------------
myst_enable_extensions = ["colon_fence", "dollarmath", "deflist"]
myst_heading_anchors = 3

# -- HTML -------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"arm_sqp {release}"
html_static_path: list[str] = []
