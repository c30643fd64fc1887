"""Sphinx configuration of the cvxlspi documentation.

Build (warnings are errors, as in CI)::

    pip install -e ".[docs]"
    python -m sphinx -W --keep-going -b html docs docs/_build/html

At every build two small scripts generate pages: ``_scripts/bench_pages.py`` renders
``docs/bench_*.json`` into ``docs/results/`` (each benchmark figure lives in its JSON only) and
``_scripts/api_pages.py`` writes the API reference pages from the public modules' ``__all__``
into ``docs/api/``. The notebooks of ``notebooks/`` are executed by myst-nb (outputs cached in
``docs/_build/.jupyter_cache``; set ``CVXLSPI_DOCS_EXECUTE=off`` to render them unexecuted).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))  # document this checkout, not another installed copy
sys.path.insert(0, str(DOCS / "_scripts"))

# Single-threaded BLAS for the notebooks' kernels (inherited from this process): on a loaded
# 2-core machine threaded OpenBLAS makes the small dense solves far slower. No MPLBACKEND: the
# kernel then uses matplotlib's inline backend, so the figures are part of the outputs.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.pop("MPLBACKEND", None)
# the notebooks' kernels import this checkout too
os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)

import api_pages  # noqa: E402
import bench_pages  # noqa: E402

import cvxlspi  # noqa: E402

bench_pages.main(DOCS / "results")
api_pages.main(DOCS / "api")


def _copy_notebooks() -> None:
    """Sphinx reads sources under docs/ only: copy notebooks/*.ipynb to docs/notebooks/ (not committed)."""
    target = DOCS / "notebooks"
    target.mkdir(exist_ok=True)
    for source in sorted((ROOT / "notebooks").glob("*.ipynb")):
        text = source.read_text(encoding="utf-8")
        copy = target / source.name
        if not copy.exists() or copy.read_text(encoding="utf-8") != text:  # unchanged copies keep their mtime
            copy.write_text(text, encoding="utf-8")


_copy_notebooks()

# -- project ----------------------------------------------------------------------------------
project = "cvxlspi"
author = "cvxlspi developers"
copyright = "2026, cvxlspi developers"
version = release = cvxlspi.__version__

# -- general ----------------------------------------------------------------------------------
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",  # Markdown pages (it loads myst-parser) and the notebooks
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
root_doc = "index"
exclude_patterns = ["_build", "_scripts", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints", "README.md"]
templates_path = ["_templates"]
default_role = "code"

# -- autodoc / autosummary / numpydoc -----------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"  # numpydoc's Parameters section carries the types
autodoc_member_order = "bysource"
numpydoc_show_class_members = False  # the class template lists methods with autosummary
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()  # tests/test_docstrings.py validates the docstrings
nitpicky = False

# -- MyST / myst-nb -----------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
nb_execution_mode = os.environ.get("CVXLSPI_DOCS_EXECUTE", "cache")
nb_execution_timeout = 600
nb_execution_in_temp = True  # the notebooks write nothing next to their sources
nb_execution_raise_on_error = True  # a failing notebook fails the build
nb_execution_show_tb = True
nb_merge_streams = True
nb_kernel_rgx_aliases = {".*": "python3"}

# -- HTML ---------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"cvxlspi {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "navbar_align": "left",
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version", "theme-version"],
}
