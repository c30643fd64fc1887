"""The command line's error matrix: usage errors exit 2 with one line, Ctrl-C exits 130 with one
line, and an unwritable output fails before the work (issue 22 item 3, issue 25 item 7)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cvxlspi import cli

#: a path no file can be created under, even by root (the kernel's process filesystem)
UNWRITABLE = "/proc/cvxlspi-out.json"

ROOT = Path(__file__).resolve().parents[1]


def _usage_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2, argv
    out = capsys.readouterr()
    lines = out.err.splitlines()
    assert len(lines) == 1, out.err  # one line, no usage block, no traceback
    assert "Traceback" not in out.err and out.out == ""
    return lines[0]


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    from cvxlspi import collect

    return collect("CartPole-v1", n_episodes=30, seed=0).save(tmp_path_factory.mktemp("data") / "batch.npz")


@pytest.fixture(scope="module")
def model(batch, tmp_path_factory):
    from cvxlspi import LSPI
    from cvxlspi.bases import ActionBlocks, Fourier
    from cvxlspi.transitions import Transitions

    path = tmp_path_factory.mktemp("model") / "m.json"
    with pytest.warns(Warning):
        LSPI(ActionBlocks(Fourier(1), 2), gamma=0.95, regularizer="ridge", lam=1e-3, max_iter=1).fit(
            Transitions.load(batch)).save(path)
    return str(path)


@pytest.mark.parametrize(
    "argv, message",
    [
        # typo'd names, with the close match
        (["fit", "--data", "{batch}", "--regularizer", "rigde"], "did you mean 'ridge'?"),
        (["fit", "--data", "{batch}", "--evaluation", "lstd"], "did you mean 'lstdq'?"),
        (["run", "--regularizer", "lass"], "did you mean 'lasso'?"),
        (["run", "--terminal", "bogus"], "argument --terminal: must be one of zero, bootstrap, got 'bogus'"),
        (["bench", "solvrs"], "did you mean 'solvers'?"),
        (["fit", "--data", "{batch}", "--solver", "clarabl"], "did you mean 'clarabel'?"),
        # missing files and directories given for files
        (["fit", "--data", "{tmp}/missing.npz"], "--data must be an existing .npz batch file"),
        (["fit", "--data", "{tmp}"], "(a directory)"),
        (["evaluate", "{tmp}", "--env", "CartPole-v1"], "error: model must be an existing JSON file"),
        (["evaluate", "{tmp}/nowhere.json", "--env", "CartPole-v1"], "(no such file)"),
        (["fit", "--data", "{batch}", "--out", "{tmp}"], "--out must be a file path, got the directory"),
        (["evaluate", "{model}", "--env", "CartPole-v1", "--json", "{tmp}"], "--json must be a file path"),
        (["run", "--save", "{tmp}"], "--save must be a file path, got the directory"),
        (["collect", "--env", "CartPole-v1", "--steps", "5", "--out", "{tmp}/no/such/dir/b.npz"],
         "--out must be in an existing directory"),
        (["reproduce", "--out", "{batch}"], "--out must be a directory"),
        (["bench", "solvers", "--sequence", "{tmp}/missing.npz"], "--sequence must be an existing .npz file"),
        (["bench", "solvers", "--sequence", "{batch}"], "is not a captured sequence"),
        (["bench", "pi", "--max-n", "0"], "--max-n must be >= 10000"),
        (["bench", "pi", "--out", "{tmp}"], "--out must be a file path, got the directory"),
        (["bench", "tasks", "--tasks", "Pong-v5"], "--tasks must be some of"),
        (["bench", "tasks", "--seed", "-1"], "--seed: must be a non-negative int"),
        # environments and collection options
        (["collect", "--env", "NoSuchEnv-v0", "--steps", "5"], "--env must be a registered gymnasium id"),
        (["collect", "--env", "CartPole-v1"], "one of the arguments --episodes --steps is required"),
        (["collect", "--env", "cvxlspi/CartPoleBalance-v0", "--steps", "5", "--exploring-starts"],
         "exploring starts are not supported for env 'cvxlspi/CartPoleBalance-v0'"),
        (["collect", "--env", "CartPole-v1", "--steps", "5", "--horizon", "3"], "it needs --exploring-starts"),
        (["collect", "--env", "CartPole-v1", "--episodes", "0"], "--episodes: must be an int >= 1, got 0"),
        (["fit", "--data", "{batch}", "--env", "CartPole-v1"], "not allowed with argument"),
        (["fit", "--data", "{batch}", "--steps", "10"], "--steps is a collection option"),
        (["run", "--env", "lqr", "--steps", "10"], "--steps applies to a gymnasium --env id"),
        (["run", "--env", "CartPole-v1", "--scale", "sum"], "--scale is an option of the thesis' experiments"),
        (["evaluate", "{model}", "--env", "Acrobot-v1"], "the model's basis takes states of dimension 4"),
        (["evaluate", "{deep}", "--env", "CartPole-v1"], "nested too deeply"),
    ],
)
def test_usage_errors_exit_2_with_one_line(argv, message, batch, model, tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    argv = [a.format(batch=batch, model=model, tmp=tmp_path, deep=deep) for a in argv]
    line = _usage_error(argv, capsys)
    assert message in line, line
    assert "--model" not in line  # evaluate's model is positional


def test_fit_batch_names_a_typo_before_any_work(batch):
    from cvxlspi.fitting import fit_batch

    with pytest.raises(ValueError, match=r"regularizer must be one of none, ridge, lasso, sqrt-lasso, wsqrt-lasso, "
                                         r"got 'rigde'; did you mean 'ridge'\?"):
        fit_batch(batch, regularizer="rigde")
    with pytest.raises(ValueError, match=r"terminal must be one of zero, bootstrap, got 'Zero'; did you mean 'zero'"):
        fit_batch(batch, terminal="Zero")


def test_run_accepts_lam_auto(capsys):
    assert cli.main(["run", "--env", "lqr", "--regularizer", "ridge", "--lam", "auto", "--max-iter", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["config"]["lam"] == "auto"


def test_unreachable_scheduler_is_a_usage_error(monkeypatch, capsys):
    pytest.importorskip("distributed")
    monkeypatch.setattr(cli, "SCHEDULER_TIMEOUT", 1.0)
    line = _usage_error(["reproduce", "lqr", "--quick", "--backend", "dask", "--scheduler", "tcp://127.0.0.1:9"],
                        capsys)
    assert "--scheduler 'tcp://127.0.0.1:9' did not answer within 1 s" in line


# ------------------------------------------------------------ unwritable outputs, before the work
def _forbid(monkeypatch, module, name):
    def ran(*args, **kwargs):  # pragma: no cover - the point is that it is not reached
        raise AssertionError(f"{name} ran before the output path was checked")

    monkeypatch.setattr(module, name, ran)


@pytest.mark.parametrize("argv", [
    ["fit", "--data", "{batch}", "--out", UNWRITABLE],
    ["fit", "--env", "CartPole-v1", "--steps", "50", "--out", UNWRITABLE],
    ["evaluate", "{model}", "--env", "CartPole-v1", "--json", UNWRITABLE],
    ["run", "--save", UNWRITABLE],
    ["run", "--env", "CartPole-v1", "--steps", "50", "--save", UNWRITABLE],
    ["collect", "--env", "CartPole-v1", "--steps", "50", "--out", UNWRITABLE.replace(".json", ".npz")],
    ["reproduce", "lqr", "--quick", "--out", "/proc/cvxlspi-results"],
    ["bench", "tasks", "--quick", "--out", UNWRITABLE],
    ["bench", "pi", "--quick", "--out", UNWRITABLE],
    ["bench", "solvers", "--quick", "--out", UNWRITABLE],
    ["bench", "control", "--quick", "--out", UNWRITABLE],
])
def test_unwritable_output_fails_before_the_work(argv, batch, model, monkeypatch, capsys):
    import cvxlspi.fitting
    import cvxlspi.transitions
    import cvxlspi_bench.control
    import cvxlspi_bench.pi
    import cvxlspi_bench.solve
    import cvxlspi_bench.tasks
    import cvxlspi_reproduction.lqr

    for module, name in ((cvxlspi.fitting, "fit_batch"), (cvxlspi.fitting, "evaluate_model"),
                         (cvxlspi.transitions, "collect"), (cvxlspi_reproduction.lqr, "lqr_fit"),
                         (cvxlspi_reproduction.lqr, "run_lqr"), (cvxlspi_bench.tasks, "run_task"),
                         (cvxlspi_bench.pi, "run_pi_bench"), (cvxlspi_bench.solve, "run"),
                         (cvxlspi_bench.control, "run")):
        _forbid(monkeypatch, module, name)
    argv = [a.format(batch=batch, model=model) for a in argv]
    line = _usage_error(argv, capsys)
    assert "cannot be written: no file can be created in '/proc'" in line, line


def test_the_probe_tries_a_file_rather_than_permission_bits(tmp_path, monkeypatch):
    """``os.access`` says yes to root everywhere: the check must not rely on it."""
    from cvxlspi.fitting import check_output_path

    monkeypatch.setattr(os, "access", lambda *a, **k: True)
    with pytest.raises(ValueError, match="cannot be written"):
        check_output_path(UNWRITABLE, "out")
    assert check_output_path(tmp_path / "ok.json", "out") == tmp_path / "ok.json"
    assert list(tmp_path.iterdir()) == []  # the probe is removed
    assert check_output_path(tmp_path / "new" / "dir", "out", directory=True) == tmp_path / "new" / "dir"
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------ Ctrl-C
def test_ctrl_c_exits_130_with_one_line_and_writes_nothing(batch, tmp_path, monkeypatch, capsys):
    import cvxlspi.fitting

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cvxlspi.fitting, "fit_batch", interrupted)
    out = tmp_path / "model.json"
    assert cli.main(["fit", "--data", batch, "--out", str(out), "--no-progress"]) == 130
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "interrupted" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_an_interrupted_save_leaves_no_file(tmp_path, monkeypatch):
    from cvxlspi import collect

    t = collect("CartPole-v1", n_steps=20, seed=0)
    real = np.savez

    def half_then_interrupt(fh, **arrays):
        real(fh, **{k: arrays[k] for k in list(arrays)[:2]})
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        t.save(tmp_path / "b.npz")
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(np, "savez", real)
    t.save(tmp_path / "b.npz")
    assert [p.name for p in tmp_path.iterdir()] == ["b.npz"]
    assert oct((tmp_path / "b.npz").stat().st_mode & 0o777) != oct(0o600)  # the usual mode, not mkstemp's


def test_sigint_in_a_real_process_exits_130_without_traceback(tmp_path):
    out = tmp_path / "b.npz"
    code = ("import sys, cvxlspi.cli as c; print('ready', flush=True); "
            f"sys.exit(c.main(['collect', '--env', 'CartPole-v1', '--steps', '100000000', '--out', {str(out)!r}]))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # SIGINT at its default disposition in the child, as in a terminal: a job started in the
    # background of a non-interactive shell inherits it ignored, and Python then never raises
    # KeyboardInterrupt (the user meant that: nohup, &)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, env=env,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(1.0)  # inside main, collecting
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines() == ["cvxlspi: interrupted (Ctrl-C); unfinished outputs were not written"]
    assert list(tmp_path.iterdir()) == []


def test_python_m_cvxlspi(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run([sys.executable, "-m", "cvxlspi", "fit", "--data", "x.npz", "--regularizer", "rigde"],
                         capture_output=True, text=True, cwd=tmp_path, env=env)
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.splitlines() == [
        "cvxlspi fit: error: argument --regularizer: must be one of none, ridge, lasso, sqrt-lasso, wsqrt-lasso, "
        "got 'rigde'; did you mean 'ridge'? (see 'cvxlspi fit --help')"]


# -------------------------------------------------------------------------------------- help texts
@pytest.mark.parametrize("name", ["solvers", "pi", "tasks", "control"])
def test_bench_help_is_plain_text_under_the_cvxlspi_prog(name, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", name, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: cvxlspi bench {name}")
    assert "``" not in text and ":class:" not in text and "**" not in text and "python -m" not in text


def test_plain_text_strips_markup():
    assert cli.plain_text("Gram, ``cd``, :class:`~cvxlspi.LSPI` and **bold** `x`") == "Gram, cd, LSPI and bold x"


# -------------------------------------------------------------------------------- action mismatch
def test_action_blocks_with_an_action_the_batch_never_takes_is_a_named_error_at_fit(batch):
    from cvxlspi import LSPI
    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.transitions import Transitions

    t = Transitions.load(batch)
    assert set(np.unique(t.actions)) == {0, 1}
    with pytest.raises(ValueError, match=r"ActionBlocks has n_actions=3, but the actions take only the values "
                                         r"\[0, 1\] \(2 action\(s\)\); action\(s\) \[2\] never appear"):
        LSPI(ActionBlocks(Laplace(M=4), n_actions=3), regularizer="ridge", lam=1e-3).fit(t)
    # the same data with the right action count fits
    LSPI(ActionBlocks(Laplace(M=2), n_actions=2), regularizer="ridge", lam=1e-3, max_iter=2).fit(t)
