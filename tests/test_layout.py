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


def _tracked_text_files() -> list[pathlib.Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    suffixes = {".py", ".md", ".ipynb", ".toml", ".txt", ".cfg"}
    return [ROOT / f for f in out.split() if pathlib.Path(f).suffix in suffixes and (ROOT / f).exists()]


def test_the_repository_is_self_contained():
    # a user who clones the project has docs/errata.md, not the spec folder it was written from
    # assembled, so that this file does not contain what it looks for
    needles = (".." + "/shared", "shared" + "/spec", "ERRATA" + " item", "ERRATA" + ".md")
    offenders = [
        f"{p.relative_to(ROOT)}: {needle}"
        for p in _tracked_text_files()
        for needle in needles
        if needle in p.read_text(encoding="utf-8", errors="replace")
    ]
    assert offenders == []


def test_errata_references_point_at_existing_items():
    import re

    items = set(re.findall(r"^(\d+)\. ", (ROOT / "docs" / "errata.md").read_text(encoding="utf-8"), flags=re.M))
    cited = set()
    for p in _tracked_text_files():
        for m in re.finditer(r"docs/errata\.md items? (\d+(?:\s*[,–-]\s*\d+)*)", p.read_text(encoding="utf-8")):
            cited.update(re.findall(r"\d+", m.group(1)))
    assert cited and cited <= items, sorted(cited - items, key=int)
