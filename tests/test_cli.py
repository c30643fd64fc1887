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
