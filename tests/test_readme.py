"""The README stays accurate: its set-up commands match CI, and its examples run, twice.

Every Python block runs in its own namespace (no block may need state from another) and twice
in the same directory (each must be idempotent: files are overwritten, nothing is registered
twice). The shell block of the own-data section runs in a new shell, twice (a slow test).
"""

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_readme_starts_with_the_two_setup_commands():
    first = _blocks("bash")[0].strip().splitlines()
    assert len(first) == 2
    assert first[0].startswith("pip install -e .") and "cvxlspi reproduce" in first[0]
    assert first[1].startswith('pip install -e ".[test]"') and "pytest" in first[1]
    # the README block is the first thing after the title
    assert README.index("```bash") < README.index("\n## ")


def test_readme_is_a_front_page():
    lines = README.splitlines()
    assert len(lines) <= 150, f"README has {len(lines)} lines; the reports belong in docs/"
    for heading in ("## Requirements and install", "## A tour", "## Citing", "## Documentation"):
        assert heading in lines, heading
    for cited in ("Ruoqi Zhang", "Regularized Least-squares Policy Iteration", "Lagoudakis", "Belloni", "Stoica"):
        assert cited in README, cited


def _results_row(prefix: str) -> str:
    rows = [line for line in README.splitlines() if line.startswith("| " + prefix)]
    assert len(rows) == 1, f"the README's results table needs one row starting with {prefix!r}"
    return rows[0]


def test_readme_results_are_the_figures_the_runs_wrote():
    """Each figure of the results table is read from the file its run wrote (the benchmark's JSON,
    the reproduction's comparison page): a rerun that changes a figure fails here until the
    README says the same (figures live in one place)."""
    control = json.loads((ROOT / "docs" / "bench_control.json").read_text(encoding="utf-8"))
    rows = {r["setting"]: r for r in control["settings"] if "skipped" not in r}
    row = _results_row("Cart-Pole balance")
    seeds = rows["defaults"]["data_seeds"]
    assert f"seeds {seeds[0]}–{seeds[-1]}" in row
    for name in ("defaults", "mushroomrl-lspi", "fqi-extra-trees"):
        r = rows[name]
        assert r["data_seeds"] == seeds, name
        assert re.search(rf"(?<!\d){r['datasets_at_limit']}/{r['n_datasets']}(?!\d)", row), name
    tasks = json.loads((ROOT / "docs" / "bench_tasks.json").read_text(encoding="utf-8"))
    row = _results_row("gymnasium")
    for task in tasks["tasks"]:
        ours, n = task["results"][0], task["protocol"]["test_episodes"]
        assert ours["method"].startswith("cvxlspi")
        assert re.search(rf"{task['task']} {round(ours['success_rate'] * n)}/{n}(?!\d)", row), task["task"]
    comparison = (ROOT / "docs" / "comparison.md").read_text(encoding="utf-8")
    for prefix in ("LQR optimal gain", "LSPI, exact basis", "BRPI, exact basis"):
        figures = re.findall(r"\d\.\d{4,}", _results_row(prefix).split("|")[3])
        assert figures and all(f in comparison for f in figures), (prefix, figures)


def test_readme_links_resolve():
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README)
    local = [t for t in targets if "://" not in t]
    assert local, "no local links found"
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"README links to missing files: {missing}"


def test_ci_runs_the_readme_test_command_in_a_fresh_venv():
    test_command = _blocks("bash")[0].strip().splitlines()[1]
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    assert test_command in lines, "the README's test command must stand in .ci/run as one line"
    venv = next(i for i, line in enumerate(lines) if "-m venv" in line)
    activate = next(i for i, line in enumerate(lines) if "/bin/activate" in line)
    assert venv < activate < lines.index(test_command), "CI must create and enter a fresh venv first"


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_python_blocks_run_twice_each_on_its_own(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    # a reader's Minari datasets stay untouched: any dataset a block writes goes to tmp_path
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari-datasets"))
    blocks = _blocks("python")
    assert blocks, "README has no python block"
    for i, code in enumerate(blocks):
        for run in (1, 2):
            try:
                exec(compile(code, f"README.md python block {i + 1}", "exec"), {"__name__": "__readme__"})
            except Exception as exc:  # pragma: no cover - the message names the block and the run
                raise AssertionError(f"README python block {i + 1} failed on run {run}: {exc!r}") from exc
    assert "Solution(" in capsys.readouterr().out


def _shell_block() -> str:
    (block,) = [b for b in _blocks("bash") if "cvxlspi fit" in b]
    return block


@pytest.mark.slow  # six fresh processes; .ci/run runs the slow tests as their own step
@pytest.mark.skipif(shutil.which("cvxlspi") is None, reason="the cvxlspi command is not installed")
def test_shell_block_runs_twice_in_a_new_shell(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MINARI")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MPLBACKEND="Agg")
    # `python` in the block is the interpreter running the tests
    env["PATH"] = os.pathsep.join([str(pathlib.Path(sys.executable).parent), env.get("PATH", "")])
    for run in (1, 2):
        proc = subprocess.run(["bash", "-euo", "pipefail", "-c", _shell_block()], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, f"run {run}:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        assert "Traceback" not in proc.stderr
    assert (tmp_path / "model.json").is_file()
