"""The documentation's own pages stay runnable and complete.

Every Python block of the hand-written pages (``docs/*.md``, ``docs/user_guide/*.md``) runs in its
own namespace, twice in the same directory, as the README's do; the benchmark pages are
generated from the JSON files that exist; the API reference covers every module that
``tests/test_docstrings.py`` validates. The Sphinx build itself is a step of ``.ci/run``.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
PAGES = sorted([*DOCS.glob("*.md"), *(DOCS / "user_guide").glob("*.md")])
BLOCKS = [(page, i, code) for page in PAGES
          for i, code in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S))]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_guide_has_examples():
    pages = {page.name for page, _, _ in BLOCKS}
    assert {"getting_started.md", "lstdq_brm.md", "solvers.md", "your_data.md", "continuous_actions.md"} <= pages


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("page,index,code", BLOCKS, ids=[f"{p.relative_to(DOCS)}:{i + 1}" for p, i, _ in BLOCKS])
def test_python_block_runs_twice(page, index, code, tmp_path, monkeypatch):
    if "import minari" in code:
        pytest.importorskip("minari")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari-datasets"))
    for run in (1, 2):
        try:
            exec(compile(code, f"{page.relative_to(ROOT)} block {index + 1}", "exec"), {"__name__": "__docs__"})
        except Exception as exc:
            raise AssertionError(f"{page.relative_to(ROOT)} python block {index + 1} failed on run {run}: {exc!r}") from exc


def test_benchmark_pages_are_generated_from_every_json(tmp_path):
    pages = _load("bench_pages", DOCS / "_scripts" / "bench_pages.py")
    written = pages.main(tmp_path)
    stems = sorted(p.stem for p in DOCS.glob("bench_*.json"))
    assert sorted(p.stem for p in written) == stems and stems
    control = (tmp_path / "bench_control.md").read_text(encoding="utf-8")
    assert "| defaults |" in control  # a setting of the JSON is a row of the page
    benchmarks = (DOCS / "benchmarks.md").read_text(encoding="utf-8")
    assert all(f"results/{s}" in benchmarks for s in stems), "benchmarks.md must link every generated page"


def test_number_format_of_the_generated_pages():
    pages = _load("bench_pages", DOCS / "_scripts" / "bench_pages.py")
    assert [pages.fmt(v) for v in (3.0, 0.123456, 1e-9, True, None, [1, 2.5], "a|b")] == \
        ["3", "0.1235", "1e-09", "True", "None", "1 2.5", "a\\|b"]


def test_api_reference_covers_the_validated_modules():
    api = _load("api_pages", DOCS / "_scripts" / "api_pages.py")
    validated = _load("test_docstrings_modules", ROOT / "tests" / "test_docstrings.py").PUBLIC_MODULES
    assert set(validated) <= set(api.MODULES)
    documented = api.documented_objects()
    assert "solve" in documented["solvers"] and "LSPI" in documented["cvxlspi.policy_iteration"]
    objects = [getattr(importlib.import_module(module), name) for module, objs in documented.items() for name in objs]
    assert len({id(o) for o in objects}) == len(objects), "an object is documented on two pages"


def test_ci_builds_the_docs_with_warnings_as_errors_after_the_other_steps():
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    build = "python -m sphinx -W --keep-going -E -b html docs docs/_build/html"
    assert build in lines
    install = next(i for i, line in enumerate(lines) if line.startswith("pip install") and ".[docs]" in line)
    tests = next(i for i, line in enumerate(lines) if line.startswith('pip install -e ".[test]"'))
    assert tests < install < lines.index(build), "the docs extra goes into the same venv, after the test steps"
    assert "docs/_build/" in (ROOT / ".gitignore").read_text(encoding="utf-8").split()
