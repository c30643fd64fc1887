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


#: the packages beside the library: the thesis' reproduction and the benchmarks
APPLICATIONS = ("cvxlspi_reproduction", "cvxlspi_bench")
#: library files that may name them: the CLI dispatches to them, the deprecated alias re-exports one
DISPATCH = ("cvxlspi/cli.py", "cvxlspi/experiments.py")


def test_the_library_imports_neither_the_reproduction_nor_a_benchmark():
    library = [p for pkg in ("cvxlspi", "solvers") for p in (ROOT / pkg).rglob("*.py")]
    offenders = [str(p.relative_to(ROOT)) for p in library
                 if str(p.relative_to(ROOT)) not in DISPATCH and _imported_modules(p) & set(APPLICATIONS)]
    assert offenders == []
    # nor by name through importlib (the CLI's table of benchmarks is the one such place)
    named = [str(p.relative_to(ROOT)) for p in library if str(p.relative_to(ROOT)) not in DISPATCH
             and any(app in p.read_text(encoding="utf-8") for app in APPLICATIONS)]
    assert named == []


def test_importing_the_library_loads_no_application_module():
    code = (
        "import sys, cvxlspi, solvers\n"
        "from cvxlspi import LSPI, bases, evaluation, fitting, io, lqr, policies, transitions\n"
        f"bad = [m for m in sys.modules if m.split('.')[0] in {APPLICATIONS!r}]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_the_applications_are_packaged():
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert 'include = ["cvxlspi*", "solvers*"]' in text  # the globs take cvxlspi_bench and cvxlspi_reproduction too
    for app in APPLICATIONS:
        assert (ROOT / app / "__init__.py").exists(), app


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


def test_the_old_experiments_name_still_works_and_warns():
    ok = subprocess.run([sys.executable, "-W", "always::DeprecationWarning", "-c",
                         "from cvxlspi.experiments import reproduce, LQRConfig; import cvxlspi_reproduction as r; "
                         "assert reproduce is r.reproduce"], cwd=ROOT, capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert "cvxlspi.experiments is deprecated: import cvxlspi_reproduction instead" in ok.stderr


# -- file sizes and import cycles ---------------------------------------------------------------

#: the packages and scripts whose files are held to the size limit
SOURCES = ("cvxlspi", "solvers", "cvxlspi_bench", "cvxlspi_reproduction", "notebooks", "docs/_scripts")
MAX_LINES = 800
#: files allowed above MAX_LINES, each with its reason
LONG_FILES = {
    "notebooks/_build.py": "the cells of the five example notebooks as plain Python, to review them in a diff; "
                           "the builder itself is the last 50 lines",
    "solvers/_cd_jit.py": "every compiled kernel of cd with every helper it calls: numba's cache keys a kernel "
                          "by the file that defines it, so a helper in another file could go stale in the cache",
}


def test_no_source_file_over_800_lines_without_a_stated_reason():
    long = {}
    for top in SOURCES:
        for path in (ROOT / top).rglob("*.py"):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                long[str(path.relative_to(ROOT))] = n
    assert set(long) <= set(LONG_FILES), {k: v for k, v in long.items() if k not in LONG_FILES}


def _module_name(path: pathlib.Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: pathlib.Path, package: str) -> set[str]:
    """Modules ``path`` imports, at module level or inside functions (a late import hides a
    cycle from the interpreter, not from the reader)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)  # `from pkg import module`
    return out


def test_no_import_cycle_between_library_modules():
    modules = {}
    for top in ("cvxlspi", "solvers"):
        for path in (ROOT / top).rglob("*.py"):
            name = _module_name(path)
            package = name if path.name == "__init__.py" else name.rpartition(".")[0]
            modules[name] = path, package
    graph = {}
    for name, (path, package) in modules.items():
        deps = {m for m in _imports(path, package) if m in modules and m != name}
        # importing a.b.c imports the packages a and a.b first; a package's own submodules are not a cycle
        graph[name] = {d for d in deps if not name.startswith(d + ".")}
    state, cycles = {}, []

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycles.append(stack[stack.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert cycles == []


#: the estimator holds its parameters and the loop; search, selection and persistence live beside it
MAX_ESTIMATOR_LINES = 300


def test_the_lspi_class_stays_an_estimator():
    tree = ast.parse((ROOT / "cvxlspi" / "policy_iteration.py").read_text(encoding="utf-8"))
    (cls,) = [n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "LSPI"]
    assert cls.end_lineno - cls.lineno + 1 <= MAX_ESTIMATOR_LINES
