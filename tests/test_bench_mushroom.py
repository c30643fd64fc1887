"""MushroomRL's LSPI as an anchor (cvxlspi_bench.mushroom): the feature check, the skip reasons, the worker's features.

The test that really builds MushroomRL's venv (torch included, about 1 GB) runs only with
``CVXLSPI_TEST_MUSHROOM=1`` and ``-m slow``.
"""

import os

import numpy as np
import pytest

from cvxlspi_bench import _mushroom_worker as worker
from cvxlspi_bench import control as bc
from cvxlspi_bench import mushroom as mr


def _phi():
    data = bc.control_dataset(20, 90001)
    basis = bc._fitted_basis(data, 4)
    return data, basis, basis(data.states, data.actions)


def test_same_features_pass_and_perturbed_ones_are_refused():
    _, _, phi = _phi()
    assert mr.check_same_features(phi, phi.copy()) == 0.0
    assert mr.check_same_features(phi, phi * (1 + 1e-14)) <= 1e-12  # rounding passes
    bad = phi.copy()
    bad[3, 5] += 1e-9 * np.abs(phi).max()
    with pytest.raises(mr.FeatureMismatchError, match=r"differ from ours by 1e-09 relative \(expected <= 1e-12\); largest at row 3, "
                                                      r"feature 5"):
        mr.check_same_features(phi, bad)
    with pytest.raises(mr.FeatureMismatchError, match=r"shape \(20, 8\), ours \(20, 9\)"):
        mr.check_same_features(np.zeros((20, 9)), np.zeros((20, 8)))
    with pytest.raises(mr.FeatureMismatchError):
        mr.check_same_features(phi, np.where(np.arange(phi.size).reshape(phi.shape) == 0, np.nan, phi))


def test_worker_laplace_features_equal_the_basis():
    # the worker's one-state-at-a-time Laplace (written again there) against the vectorised basis
    data, basis, phi = _phi()
    spec = mr.feature_spec(basis)
    assert spec["features"] == "laplace" and spec["M"] == 4
    psi, k = worker._laplace_features(spec["M"], spec["bounds"], spec["constant"])
    assert k == basis.n_state_features == 17
    theirs = np.array([psi(s) for s in data.states])
    mr.check_same_features(basis.state_features(data.states), theirs)
    # MushroomRL's get_action_features puts ψ(s) in block a of n_actions blocks: ActionBlocks' order
    blocks = np.zeros_like(phi)
    for i, a in enumerate(data.actions):
        blocks[i, a * k:(a + 1) * k] = theirs[i]
    mr.check_same_features(phi, blocks)


def test_feature_spec_rejects_continuous_bases():
    from cvxlspi.bases import Fourier

    with pytest.raises(TypeError, match="basis must be an ActionBlocks basis .* got Fourier"):
        mr.feature_spec(Fourier(2))


def test_rows_are_skipped_with_the_reason_when_the_venv_cannot_be_made(tmp_path, monkeypatch):
    monkeypatch.setenv("CVXLSPI_MUSHROOM_VENV", str(tmp_path / "venv"))
    monkeypatch.setenv("CVXLSPI_MUSHROOM_BASE_PYTHON", str(tmp_path / "no-such-python"))
    with pytest.raises(mr.MushroomUnavailable, match="no such interpreter: CVXLSPI_MUSHROOM_BASE_PYTHON="):
        mr.ensure_venv(progress=None)
    rows = bc.run_mushroom(bc.ControlProtocol.quick(), progress=None)
    assert [r["setting"] for r in rows] == ["mushroomrl-lspi", "mushroomrl-lspi-zeroed-terminal"]
    assert all("no such interpreter" in r["skipped"] for r in rows)
    # an interpreter that fails: the step and the log are named, and no venv is taken as ready
    fake = tmp_path / "python3.11"
    fake.write_text("#!/bin/sh\nexit 3\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CVXLSPI_MUSHROOM_BASE_PYTHON", str(fake))
    with pytest.raises(mr.MushroomUnavailable, match=r"exited with 3; see .*venv-install.log"):
        mr.ensure_venv(progress=None)
    with pytest.raises(mr.MushroomUnavailable, match="no MushroomRL venv at"):
        mr.ensure_venv(create=False)


def test_worker_refuses_bad_arguments():
    with pytest.raises(SystemExit, match="got 1 arguments"):
        worker.main(["only-one.npz"])


def test_venv_dir_defaults_under_the_user_cache(monkeypatch):
    monkeypatch.delenv("CVXLSPI_MUSHROOM_VENV", raising=False)
    path = mr.venv_dir()
    assert path.name == f"mushroom-{mr.MUSHROOM_VERSION}" and path.parent.name == "cvxlspi"


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("CVXLSPI_TEST_MUSHROOM"), reason="set CVXLSPI_TEST_MUSHROOM=1: builds a ~1 GB venv")
def test_mushroom_lspi_with_zeroed_terminal_features_is_our_unregularized_lstdq():
    import warnings

    from cvxlspi import LSPI

    data = bc.control_dataset(50, 90001)
    basis = bc._fitted_basis(data, 4)
    python = mr.ensure_venv(progress=None)
    (res,) = mr.run_lspi([(data, basis, 0.95, 5)], python=python, zero_terminal_features=True)
    assert res.feature_error <= 1e-12 and res.n_iter <= 5 and res.versions["numpy"] == "1.24.4"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ours = LSPI(bc.make_basis(4), gamma=0.95, max_iter=5, regularizer="none").fit(data)
    W = np.array([h.weights for h in ours.history_])[: res.n_iter]
    rel = np.linalg.norm(W - res.weights[: len(W)], axis=1) / np.linalg.norm(W, axis=1)
    assert rel.max() < 1e-5
