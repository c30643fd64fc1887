"""The README stays accurate: its set-up commands match CI and its Python blocks run."""

import pathlib
import re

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


def test_ci_runs_the_readme_test_command_in_a_fresh_venv():
    test_command = _blocks("bash")[0].strip().splitlines()[1]
    lines = [line.strip() for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()]
    assert test_command in lines, "the README's test command must stand in .ci/run as one line"
    venv = next(i for i, line in enumerate(lines) if "-m venv" in line)
    activate = next(i for i, line in enumerate(lines) if "/bin/activate" in line)
    assert venv < activate < lines.index(test_command), "CI must create and enter a fresh venv first"


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_python_blocks_run(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blocks = _blocks("python")
    assert blocks, "README has no python block"
    for code in blocks:
        exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})
    assert "Solution(" in capsys.readouterr().out
