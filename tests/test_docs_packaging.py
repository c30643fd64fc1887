"""Packaging metadata as the ecosystem expects: SPDX license, LICENSE, CHANGELOG, py.typed, extras."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PROJECT = PYPROJECT["project"]


def test_spdx_license_and_its_file():
    assert PROJECT["license"] == "BSD-3-Clause"  # a string (PEP 639), not the deprecated table
    assert PROJECT["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert text.startswith("BSD 3-Clause License") and "cvxlspi developers" in text
    setuptools = [r for r in PYPROJECT["build-system"]["requires"] if r.startswith("setuptools")]
    assert setuptools and int(re.search(r">=(\d+)", setuptools[0]).group(1)) >= 77  # PEP 639 support


def test_changelog_keeps_an_unreleased_section():
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    assert "Keep a Changelog" in text and "## [Unreleased]" in text


def test_both_packages_are_typed():
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    for package in ("cvxlspi", "solvers"):
        assert (ROOT / package / "py.typed").is_file()
        assert "py.typed" in data[package]


def test_docs_extra_holds_the_documentation_toolchain():
    docs = " ".join(PROJECT["optional-dependencies"]["docs"])
    for requirement in ("sphinx", "numpydoc", "pydata-sphinx-theme", "myst-nb", "ipykernel"):
        assert requirement in docs, requirement


def test_upper_bounds_are_justified():
    """Every upper bound on a runtime dependency carries a comment saying why."""
    lines = (ROOT / "pyproject.toml").read_text(encoding="utf-8").splitlines()
    start = lines.index("dependencies = [")
    end = lines.index("]", start)
    for line in lines[start + 1:end]:
        if "<" in line.split("#")[0]:
            assert "#" in line and "<" in line.split("#", 1)[1], f"upper bound without a reason: {line.strip()}"
