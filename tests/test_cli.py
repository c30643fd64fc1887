"""The ``cvxlspi`` command line: entry point wiring and honest errors."""

import json
import subprocess
import sys

import numpy as np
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
    # 2000 samples: the sd of the learned gain is ~0.0022 (docs/errata.md item 24)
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
        (["reproduce", "--scale", "half"], "argument --scale: invalid choice: 'half' (choose from 'both', 'mean', 'sum')"),
        (["reproduce", "lqr", "--scale", "sum"], "--scale applies to the Cart-Pole part (Table 6.1, Fig 6.6) and the "
                                                 "LQR part runs at 'mean': expected scale='mean' or no scale with "
                                                 "which='lqr', got scale='sum'"),
        (["run", "--scale", "both"], "argument --scale: must be one of mean, sum, got 'both'"),
        (["run", "--select", "best"], "argument --select: must be one of auto, last, average, best-residual, model-return, joint, "
                                      "got 'best'"),
        (["run", "--regularizer", "ridge", "--lam", "soon"],
         "argument --lam: must be a finite number >= 0, 'auto' or 'cv', got 'soon'"),
    ],
)
def test_bad_input_exits_with_a_named_error(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_reproduce_scale_reaches_the_run(monkeypatch, tmp_path, capsys):
    import importlib

    rep = importlib.import_module("cvxlspi_reproduction.reproduce")
    seen = []

    def fake(**options):
        seen.append(options["scale"])
        return {"files": [], "out": str(tmp_path)}

    monkeypatch.setattr(rep, "reproduce", fake)
    for argv, expected in ((["reproduce"], None), (["reproduce", "--scale", "sum"], "sum"),
                           (["reproduce", "cartpole", "--scale", "both"], "both"),
                           (["reproduce", "lqr", "--scale", "mean"], "mean")):
        assert cli.main(argv + ["--out", str(tmp_path / "r")]) == 0
        assert seen[-1] == expected
    assert rep._scales(None) == rep._scales("both") == ("mean", "sum") and rep._scales("sum") == ("sum",)


def test_run_passes_scale_and_select_to_lspi(capsys):
    argv = ["run", "--env", "lqr", "--basis", "quadratic", "--regularizer", "ridge", "--lam", "0.5", "--max-iter", "3"]
    assert cli.main(argv + ["--scale", "sum", "--select", "best-residual"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["config"]["scale"], out["config"]["select"]) == ("sum", "best-residual")
    assert cli.main(argv) == 0  # λ = 0.5 per sample is a far stronger penalty than 0.5 on the sums
    assert abs(json.loads(capsys.readouterr().out)["gain"] - out["gain"]) > 1e-3


def test_bench_forwards_options(monkeypatch):
    seen = {}

    def fake_main(argv):
        seen["argv"] = argv
        return 0

    import cvxlspi_bench.solve

    monkeypatch.setattr(cvxlspi_bench.solve, "main", fake_main)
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
    from cvxlspi_reproduction.reproduce import _cpu_count

    err = _usage_error(["reproduce", "lqr", "--quick", "--n-jobs", "100000"], capsys)
    assert f"--n-jobs must be <= the number of CPUs ({_cpu_count()}) or -1 (all of them), got 100000" in err


def test_scheduler_needs_dask(monkeypatch, capsys):
    err = _usage_error(["reproduce", "--scheduler", "tcp://127.0.0.1:1"], capsys)
    assert "--scheduler is only used with backend='dask'" in err

    import cvxlspi_reproduction.sweep as sweep

    def no_dask():
        raise ImportError("backend='dask' needs dask.distributed; install the optional extra: pip install 'cvxlspi[dask]'")

    monkeypatch.setattr(sweep, "import_dask", no_dask)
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
    import cvxlspi_reproduction.lqr as lqr_mod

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

    import cvxlspi_reproduction.lqr as lqr_mod

    rep = importlib.import_module("cvxlspi_reproduction.reproduce")  # the package re-exports the function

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

    # a cartpole run into the same directory keeps the lqr part in comparison.md and summary.json
    import cvxlspi_reproduction.cartpole as cp_mod

    monkeypatch.setattr(cp_mod, "run_cartpole", lambda od, budget, **kw: {"wall_time_s": 0.0})
    monkeypatch.setattr(rep, "_cartpole_comparison", lambda s: "cartpole table\n")
    rep.reproduce("cartpole", quick=True, out=out, seed=0, progress=False)
    text = (out / "comparison.md").read_text()
    assert "§6.1" in text and "§6.2" in text
    assert set(json.loads((out / "summary.json").read_text())["data"]["parts"]) == {"lqr", "cartpole"}
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    # a re-run that finishes replaces the run whole
    monkeypatch.setattr(lqr_mod, "run_lqr", lambda od, budget, seed=0, **kw: fake_run_lqr(od, budget, seed=2))
    rep.reproduce("lqr", quick=True, out=out, seed=2, progress=False)
    assert json.loads((out / "manifest.json").read_text())["run"]["seed"] == 2
    assert (out / "part1.md").read_text().startswith("seed 2")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["R"]


# ----------------------------------------------------------------------- fit and evaluate
@pytest.fixture(scope="module")
def cartpole_batch(tmp_path_factory):
    from cvxlspi import collect

    path = tmp_path_factory.mktemp("data") / "batch.npz"
    return collect("cvxlspi/CartPoleBalance-v0", n_episodes=200, seed=0).save(path)


def test_fit_then_evaluate_balances_the_pole(cartpole_batch, tmp_path, capsys):
    out = tmp_path / "model.json"
    assert cli.main(["fit", "--data", cartpole_batch, "--basis", "fourier:3", "--regularizer", "ridge",
                     "--lam", "1e-3", "--gamma", "0.95", "--max-iter", "10", "--out", str(out),
                     "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "cvxlspi fit: " in text and "iterations" in text and "solve" in text
    saved = json.loads(out.read_text())
    assert saved["fit_summary"]["n_features"] == 2 * 4**2 and saved["fit_summary"]["iterations"] >= 1
    png = out.with_suffix(".png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    result_path = tmp_path / "eval.json"
    assert cli.main(["evaluate", str(out), "--env", "cvxlspi/CartPoleBalance-v0", "--episodes", "5",
                     "--seed", "1", "--json", str(result_path)]) == 0
    first, *table = capsys.readouterr().out.splitlines()
    result = json.loads(first)
    assert result["mean_steps"] == 200 and result["median_steps"] == 200 and result["terminated"] == 0
    assert any(line.startswith("steps") for line in table)
    assert json.loads(result_path.read_text())["lengths"] == [200] * 5


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fit", "--data", "nowhere.npz"], "--data must be an existing .npz batch file or 'minari:DATASET_ID'"),
        (["fit", "--data", "{batch}", "--basis", "quadratic"], "basis 'quadratic' is for continuous actions"),
        (["fit", "--data", "{batch}", "--basis", "tiles:4"], "basis must be one of laplace:M, rbf:N"),
        (["fit", "--data", "{batch}", "--basis", "laplace:100000"], "choose a smaller basis"),
        (["fit", "--data", "{batch}", "--out", "missing/m.json"], "--out must be in an existing directory"),
        (["fit", "--data", "{batch}", "--lam", "-1"], "--lam: must be a finite number >= 0, 'auto' or 'cv'"),
        (["fit", "--data", "{batch}", "--gamma", "1.5"], "gamma"),
        (["fit", "--data", "{notbatch}"], "notbatch"),
        (["evaluate", "{model}", "--env", "NoSuchEnv-v9"], "--env must be a registered gymnasium id"),
        (["evaluate", "{model}", "--env", "CartPole-v1"], "the model's basis takes states of dimension 2"),
        (["evaluate", "{model}", "--env", "Acrobot-v1"], "the model's basis takes states of dimension 2"),
        (["evaluate", "{notbatch}", "--env", "CartPole-v1"], "is not valid JSON"),
        (["evaluate", "nowhere.json", "--env", "CartPole-v1"], "error: model must be an existing JSON file"),
    ],
)
def test_fit_and_evaluate_usage_errors(argv, message, cartpole_batch, tmp_path, capsys):
    from cvxlspi import LSPI
    from cvxlspi.bases import ActionBlocks, Fourier
    from cvxlspi.transitions import Transitions

    model = tmp_path / "m.json"
    if "{model}" in argv:
        LSPI(ActionBlocks(Fourier(1), 2), gamma=0.95, regularizer="ridge", lam=1e-3, solver="closed-form",
             max_iter=1).fit(Transitions.load(cartpole_batch)).save(model)
    notbatch = tmp_path / "notbatch"
    notbatch.write_text("not a batch")
    argv = [a.format(batch=cartpole_batch, model=model, notbatch=notbatch) for a in argv]
    err = _usage_error(argv, capsys)
    assert message in err, err


def test_fit_lam_defaults_to_auto_and_passes_cv_through(cartpole_batch, tmp_path, capsys):
    base = ["fit", "--data", cartpole_batch, "--basis", "fourier:2", "--max-iter", "2", "--no-progress"]
    assert cli.main(base + ["--out", str(tmp_path / "a.json")]) == 0
    auto = json.loads((tmp_path / "a.json").read_text())
    assert auto["params"]["lam"] == "auto" and auto["fitted"]["lam_search_"]["lam"] in auto["fitted"]["lam_search_"]["lams"]
    assert cli.main(base + ["--lam", "cv", "--out", str(tmp_path / "c.json")]) == 0
    assert json.loads((tmp_path / "c.json").read_text())["params"]["lam"] == "cv"
    err = _usage_error(base + ["--lam", "often", "--out", str(tmp_path / "x.json")], capsys)
    assert "--lam: must be a finite number >= 0, 'auto' or 'cv', got 'often'" in err

def test_fit_and_evaluate_a_continuous_action_batch(tmp_path, capsys):
    """The LQR: exact basis, a gain near K*, and an env without a time limit needs --max-steps."""
    from cvxlspi import LSPI, collect

    data = collect("cvxlspi/LQR-v0", n_steps=2000, seed=0).save(tmp_path / "lqr.npz")
    out = tmp_path / "lqr.json"
    assert cli.main(["fit", "--data", data, "--basis", "quadratic", "--regularizer", "none", "--out", str(out),
                     "--no-progress"]) == 0
    capsys.readouterr()
    model = LSPI.load(out)
    k_star = float(LQR.thesis_1d().optimal_gain()[0, 0])
    assert abs(float(model.gain_[0, 0]) - k_star) < 0.015
    assert "has no time limit" in _usage_error(["evaluate", str(out), "--env", "cvxlspi/LQR-v0"], capsys)
    assert cli.main(["evaluate", str(out), "--env", "cvxlspi/LQR-v0", "--episodes", "3", "--max-steps", "50"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["mean_steps"] == 50


# ----------------------------------------------------------------------- any gymnasium task
def test_collect_fit_evaluate_on_cartpole_v1(tmp_path, capsys):
    """The new user's path on a standard task, at small budgets: collect -> fit -> evaluate."""
    from cvxlspi.transitions import Transitions

    data = tmp_path / "batch.npz"
    assert cli.main(["collect", "--env", "CartPole-v1", "--steps", "3000", "--exploring-starts", "--horizon", "1",
                     "--seed", "0", "--out", str(data)]) == 0
    assert "3000 transitions of CartPole-v1" in capsys.readouterr().out
    batch = Transitions.load(data)
    assert len(batch) == 3000 and batch.truncated.sum() + batch.terminated.sum() == 3000  # one-step samples
    assert batch.states[:, 0].min() < -2.0 < 2.0 < batch.states[:, 0].max()  # starts over the whole track
    model = tmp_path / "model.json"
    assert cli.main(["fit", "--data", str(data), "--regularizer", "none", "--gamma", "0.95", "--out", str(model),
                     "--no-progress"]) == 0
    assert "fourier:2 (auto)" in capsys.readouterr().out  # the basis chosen from the 4-D observation
    saved = json.loads(model.read_text())
    assert saved["fit_summary"]["n_features"] == 2 * 3**4 and saved["params"]["terminal"] == "zero"
    assert cli.main(["evaluate", str(model), "--env", "CartPole-v1", "--episodes", "3", "--seed", "1000"]) == 0
    result = json.loads(capsys.readouterr().out.splitlines()[0])
    assert result["episodes"] == 3 and result["env"] == "CartPole-v1"
    assert result["mean_steps"] > 100  # random actions last about 22 steps


def test_collect_matches_the_library_call(tmp_path, capsys):
    from cvxlspi import collect
    from cvxlspi.transitions import Transitions

    out = tmp_path / "b"
    assert cli.main(["collect", "--env", "MountainCar-v0", "--episodes", "2", "--seed", "3", "--out", str(out)]) == 0
    capsys.readouterr()
    direct = collect("MountainCar-v0", n_episodes=2, seed=3)
    np.testing.assert_array_equal(Transitions.load(tmp_path / "b.npz").states, direct.states)


def test_fit_env_uses_the_box_bounds_as_greedy_candidates(tmp_path, capsys):
    """Continuous actions from the CLI: the greedy grid spans the env's Box, not the thesis' [-3, 3]."""
    model = tmp_path / "p.json"
    assert cli.main(["fit", "--env", "Pendulum-v1", "--steps", "300", "--max-iter", "2", "--regularizer", "ridge",
                     "--lam", "1e-3", "--out", str(model), "--no-progress"]) == 0
    capsys.readouterr()
    actions = np.asarray(json.loads(model.read_text())["params"]["actions"])
    assert actions.shape == (201, 1) and actions.min() == -2.0 and actions.max() == 2.0
    saved = json.loads(model.read_text())["fit_summary"]["data"]["collected"]
    assert saved["exploring_starts"] is True and saved["horizon"] == 1 and saved["n_transitions"] == 300


def test_run_any_gymnasium_id(tmp_path, capsys):
    save = tmp_path / "run.json"
    assert cli.main(["run", "--env", "MountainCar-v0", "--steps", "2000", "--regularizer", "none", "--max-iter", "3",
                     "--test-episodes", "2", "--save", str(save)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["data"]["n_transitions"] == 2000 and out["data"]["exploring_starts"] is True
    assert out["fit"]["basis"] == "fourier:7 (auto)" and out["test"]["episodes"] == 2
    assert json.loads(save.read_text())["fit_summary"]["test"]["episodes"] == 2


def test_run_terminal_default_is_zero_for_every_env(capsys):
    """One terminal default: run passes terminal='zero' unless told (the reproduction's configs keep theirs)."""
    from cvxlspi_reproduction.cartpole import CartPoleBudget

    argv = ["run", "--env", "cartpole", "--basis", "laplace:2", "--max-iter", "1"]
    assert cli.main(argv) == 0
    assert json.loads(capsys.readouterr().out)["config"]["terminal"] == "zero"
    assert cli.main(argv + ["--terminal", "bootstrap"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["terminal"] == "bootstrap"
    assert CartPoleBudget.quick(("mean",)).terminal == "bootstrap"  # the thesis' reproduction is unchanged


def test_fit_defaults_follow_the_source_of_the_batch():
    """--data: LSPI's ridge with lam='auto'; --env: no penalty on the batch collected here (as bench tasks).
    The terminal default is 'zero' either way."""
    import gymnasium as gym

    parser = cli._parser()
    given = cli._fit_options(parser.parse_args(["fit", "--data", "x.npz"]))
    assert (given["regularizer"], given["lam"], given["terminal"], given["basis"]) == ("ridge", "auto", "zero", "auto")
    assert given["actions"] is None  # LSPI's own default on a batch
    env = cli._fit_options(parser.parse_args(["fit", "--env", "Pendulum-v1"]), gym.make("Pendulum-v1"))
    assert (env["regularizer"], env["terminal"]) == ("none", "zero")
    np.testing.assert_allclose(env["actions"][[0, 100, 200], 0], [-2.0, 0.0, 2.0])
    assert parser.parse_args(["run"]).terminal == "zero"
