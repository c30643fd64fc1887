"""Execute every example notebook (they end with assertions) and keep outputs out of git.

The kernel is this interpreter (``sys.executable -m ipykernel_launcher``), declared in a
kernelspec written to a temporary directory, so the test works on a fresh machine where
``pip install -e ".[test]"`` installed ipykernel but no kernelspec was registered, and never
picks up another Python that a globally registered ``python3`` kernel might point to.
Notebooks run with a temporary working directory (they write nothing into the repo).
"""

from __future__ import annotations

import importlib.util
import json
import sys
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(p.name for p in NB_DIR.glob("*.ipynb"))
EXPECTED = ["01_lqr_exact_basis.ipynb", "02_regularization.ipynb", "03_cartpole.ipynb", "04_solvers.ipynb",
            "05_your_data.ipynb"]
KERNEL = "cvxlspi-test-python"

# Single-threaded BLAS in the kernel: on a loaded 2-core machine multi-threaded OpenBLAS makes
# the small dense solves of the notebooks 10-100x slower. A headless matplotlib backend.
KERNEL_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def test_expected_notebooks_exist():
    assert set(EXPECTED) <= set(NOTEBOOKS), NOTEBOOKS


@pytest.fixture(scope="module")
def kernel_manager_factory(tmp_path_factory):
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager

    kdir = tmp_path_factory.mktemp("kernels")
    spec_dir = kdir / KERNEL
    spec_dir.mkdir()
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "cvxlspi test kernel",
        "language": "python",
        "env": KERNEL_ENV,
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec), encoding="utf-8")
    ksm = KernelSpecManager(kernel_dirs=[str(kdir)])

    def make():
        return KernelManager(kernel_name=KERNEL, kernel_spec_manager=ksm)

    return make


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, kernel_manager_factory, tmp_path):
    nb = nbformat.read(NB_DIR / name, as_version=4)
    client = nbclient.NotebookClient(
        nb, km=kernel_manager_factory(), timeout=300, allow_errors=False,
        resources={"metadata": {"path": str(tmp_path)}},
    )
    before = sorted(p.name for p in NB_DIR.iterdir())
    t0 = time.perf_counter()
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{name} failed:\n{exc}", pytrace=False)
    print(f"{name}: {time.perf_counter() - t0:.1f} s")
    assert sorted(p.name for p in NB_DIR.iterdir()) == before, f"{name} wrote into notebooks/"
    last = [c for c in nb.cells if c.cell_type == "code"][-1]
    text = "".join(o.get("text", "") for o in last.get("outputs", []) if o.get("output_type") == "stream")
    assert "all checks passed" in text, f"{name}: the final assertion cell did not finish"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_committed_notebook_has_no_outputs(name):
    nb = nbformat.read(NB_DIR / name, as_version=4)
    nbformat.validate(nb)
    dirty = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not dirty, f"{name}: cells {dirty} have outputs or execution counts; strip them (python notebooks/_build.py)"


def test_notebooks_match_their_source():
    """The committed .ipynb files are exactly what notebooks/_build.py generates."""
    spec = importlib.util.spec_from_file_location("_nb_build", NB_DIR / "_build.py")
    build = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build)
    assert set(build.NOTEBOOKS) == set(NOTEBOOKS)
    for fname, cells in build.NOTEBOOKS.items():
        assert (NB_DIR / fname).read_text(encoding="utf-8") == build.render(cells), (
            f"{fname} differs from notebooks/_build.py; run python notebooks/_build.py"
        )
