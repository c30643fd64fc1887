"""The ``cvxlspi`` command line: entry point wiring and honest errors."""

import json
import subprocess
import sys

import pytest

from cvxlspi import cli
from cvxlspi.lqr import LQR


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip().startswith("cvxlspi ")


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 0
    assert "reproduce" in capsys.readouterr().out


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "cvxlspi.cli", "--help"], capture_output=True, text=True, check=True)
    assert "reproduce" in out.stdout and "bench" in out.stdout


def test_run_lqr_exact_basis_reaches_the_oracle_gain(tmp_path, capsys):
    path = tmp_path / "model.json"
    assert cli.main(["run", "--env", "lqr", "--basis", "quadratic", "--regularizer", "none",
                     "--seed", "3", "--save", str(path)]) == 0
    summary = json.loads(capsys.readouterr().out)
    k_star = float(LQR.thesis_1d().optimal_gain()[0, 0])
    # 2000 samples: the sd of the learned gain is ~0.0022 (ERRATA item 24)
    assert abs(summary["gain"] - k_star) < 0.015
    saved = json.loads(path.read_text())
    assert saved["summary"]["gain"] == summary["gain"]
    assert "model" in saved


@pytest.mark.parametrize(
    "argv, message",
    [
        (["run", "--env", "mars"], "env must be"),
        (["run", "--basis", "fourier:3"], "basis must be"),
        (["run", "--regularizer", "ridge"], "lam"),
        (["run", "--gamma", "1.5"], "gamma"),
        (["reproduce", "--n-jobs", "0"], "--n-jobs"),
    ],
)
def test_bad_input_exits_with_a_named_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_bench_forwards_options(monkeypatch):
    seen = {}

    def fake_main(argv):
        seen["argv"] = argv
        return 0

    import solvers.bench

    monkeypatch.setattr(solvers.bench, "main", fake_main)
    assert cli.main(["bench", "solvers", "--quick", "--out", "x.json"]) == 0
    assert seen["argv"] == ["--quick", "--out", "x.json"]


# ------------------------------------------------------ hostile input (issue 12, item 7)
def _usage_error(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_seed_must_be_non_negative(capsys):
    assert "--seed: must be a non-negative int, got -1" in _usage_error(["reproduce", "--seed", "-1"], capsys)
    assert "--seed: must be a non-negative int, got -1" in _usage_error(["run", "--seed", "-1"], capsys)


def test_n_jobs_is_bounded_by_the_cpu_count(capsys):
    from cvxlspi.experiments.reproduce import _cpu_count

    err = _usage_error(["reproduce", "lqr", "--quick", "--n-jobs", "100000"], capsys)
    assert f"--n-jobs must be <= the number of CPUs ({_cpu_count()}) or -1 (all of them), got 100000" in err


def test_scheduler_needs_dask(monkeypatch, capsys):
    err = _usage_error(["reproduce", "--scheduler", "tcp://127.0.0.1:1"], capsys)
    assert "--scheduler is only used with backend='dask'" in err

    import cvxlspi.experiments.sweep as sweep

    def no_dask():
        raise ImportError("backend='dask' needs dask.distributed; install the optional extra: pip install 'cvxlspi[dask]'")

    monkeypatch.setattr(sweep, "_import_dask", no_dask)
    err = _usage_error(["reproduce", "--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"], capsys)
    assert "cvxlspi[dask]" in err


def test_out_must_be_a_directory(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    assert f"--out must be a directory, got '{f}', which is a file" in _usage_error(
        ["reproduce", "--out", str(f)], capsys)
    under = f / "sub" / "dir"
    assert f"which is under the file '{f}'" in _usage_error(["reproduce", "--out", str(under)], capsys)
    assert not under.exists() and f.read_text() == "x"


def test_run_save_is_checked_before_fitting(tmp_path, monkeypatch, capsys):
    import cvxlspi.experiments.lqr as lqr_mod

    def no_fit(*args, **kwargs):  # pragma: no cover - the point is that it is not reached
        raise AssertionError("the fit ran before --save was checked")

    monkeypatch.setattr(lqr_mod, "lqr_fit", no_fit)
    target = tmp_path / "missing" / "m.json"
    err = _usage_error(["run", "--save", str(target)], capsys)
    assert f"--save must be in an existing directory, got '{target}'" in err and "does not exist" in err
    assert "--save must be a file path, got the directory" in _usage_error(["run", "--save", str(tmp_path)], capsys)


@pytest.mark.parametrize("argv", [["run", "--basis", "laplace:100000"],
                                  ["run", "--env", "cartpole", "--basis", "laplace:5000", "--evaluation", "brm"]])
def test_run_refuses_a_basis_too_large_for_memory_up_front(argv, capsys):
    err = _usage_error(argv, capsys)
    assert "features for about" in err and "GiB" in err and "choose a smaller basis" in err


def test_interrupted_rerun_leaves_the_finished_run_untouched(tmp_path, monkeypatch):
    """A re-run interrupted over a finished run leaves the finished run, and nothing else."""
    import importlib

    import cvxlspi.experiments.lqr as lqr_mod

    rep = importlib.import_module("cvxlspi.experiments.reproduce")  # the package re-exports the function

    def fake_run_lqr(od, budget, seed=0, **kw):
        for k in range(3):
            od.write_markdown(f"part{k}.md", f"seed {seed}", "a part", "lqr")
            if seed == 1 and k == 1:
                raise KeyboardInterrupt  # Ctrl-C half-way through the re-run
        od.stage("lqr", wall_time_s=0.0)
        return {"wall_time_s": 0.0}

    monkeypatch.setattr(lqr_mod, "run_lqr", fake_run_lqr)
    monkeypatch.setattr(rep, "_lqr_comparison", lambda s: "table\n")
    out = tmp_path / "R"
    info = rep.reproduce("lqr", quick=True, out=out, seed=0, progress=False)
    assert info["out"] == str(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"manifest.json", "summary.json", "comparison.md", "part0.md", "part2.md"} <= set(before)
    assert json.loads(before["manifest.json"])["run"]["seed"] == 0

    with pytest.raises(KeyboardInterrupt):
        rep.reproduce("lqr", quick=True, out=out, seed=1, progress=False)
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    assert after == before  # every file byte for byte, no seed-1 file among them
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]  # no partial directory left behind

    # a re-run that finishes replaces the run whole
    monkeypatch.setattr(lqr_mod, "run_lqr", lambda od, budget, seed=0, **kw: fake_run_lqr(od, budget, seed=2))
    rep.reproduce("lqr", quick=True, out=out, seed=2, progress=False)
    assert json.loads((out / "manifest.json").read_text())["run"]["seed"] == 2
    assert (out / "part1.md").read_text().startswith("seed 2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]
