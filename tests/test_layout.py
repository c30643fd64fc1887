"""Project layout rules: the solver side never depends on the RL side."""

import ast
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _imported_modules(path: pathlib.Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            mods.add(node.module.split(".")[0])
    return mods


def test_solvers_never_imports_cvxlspi_statically():
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "solvers").rglob("*.py") if "cvxlspi" in _imported_modules(p)]
    assert offenders == []


def test_solvers_never_imports_cvxlspi_at_runtime():
    code = (
        "import sys, numpy as np, solvers\n"
        "p = solvers.Ridge(np.eye(3), np.ones(3), lam=0.1)\n"
        "solvers.solve(p, solver='closed-form')\n"
        "assert not any(m == 'cvxlspi' or m.startswith('cvxlspi.') for m in sys.modules), sorted(sys.modules)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_no_tests_package_shadowing():
    assert not (ROOT / "tests" / "__init__.py").exists()
    assert not (ROOT / "tests" / "solvers").exists()


def test_required_layout():
    for rel in ["pyproject.toml", "README.md", ".ci/run", "cvxlspi/__init__.py", "solvers/__init__.py", "notebooks"]:
        assert (ROOT / rel).exists(), rel
