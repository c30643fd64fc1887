"""Tree-based fitted Q-iteration (cvxlspi_bench.fqi): exact on a tiny batch, deterministic under a seed."""

import os
import sys

import numpy as np
import pytest

if not os.environ.get("CVXLSPI_REQUIRE_FQI"):  # .ci/run's step after installing the fqi extra: no skip
    pytest.importorskip("sklearn.ensemble")

from cvxlspi.transitions import Transitions  # noqa: E402
from cvxlspi_bench import control as bc  # noqa: E402
from cvxlspi_bench.fqi import FQI  # noqa: E402


def _chain():
    # s=0 --a=0, r=1--> s=1 (not terminal); from s=1 both actions end the episode with r = 0 or 2
    return Transitions(states=np.array([[0.0], [1.0], [1.0]]), actions=np.array([0, 0, 1]), rewards=np.array([1.0, 0.0, 2.0]),
                       next_states=np.array([[1.0], [9.0], [9.0]]), terminated=np.array([False, True, True]),
                       truncated=np.array([True, False, False]))


@pytest.mark.parametrize("gamma", [0.5, 0.9])
def test_two_iterations_match_the_hand_computed_backup(gamma):
    # fully grown trees (n_min = 2, no bootstrap) interpolate their distinct training inputs, so
    # Q2(0, 0) = 1 + γ max(Q1(1, 0), Q1(1, 1)) = 1 + 2γ and the terminated rows keep their rewards
    model = FQI(gamma, n_iter=2, n_estimators=5, seed=3).fit(_chain())
    q = model.q_values(np.array([[0.0], [1.0]]))
    assert q[0, 0] == pytest.approx(1 + 2 * gamma, abs=1e-12)
    assert q[1] == pytest.approx([0.0, 2.0], abs=1e-12)
    assert model.predict(np.array([[1.0]])).tolist() == [1]


def test_same_seed_same_predictions_other_seed_other_forest():
    data = bc.control_dataset(20, 90001)
    grid = np.random.default_rng(0).uniform(-0.5, 0.5, size=(200, 2))
    a = FQI(0.95, n_iter=3, n_estimators=5, seed=7).fit(data).q_values(grid)
    b = FQI(0.95, n_iter=3, n_estimators=5, seed=7).fit(data).q_values(grid)
    c = FQI(0.95, n_iter=3, n_estimators=5, seed=8).fit(data).q_values(grid)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


@pytest.mark.parametrize("kwargs, match", [({"gamma": 1.0}, "gamma must be a float in \\[0, 1\\), got 1.0"),
                                           ({"gamma": 0.9, "n_iter": 0}, "n_iter must be an int >= 1, got 0"),
                                           ({"gamma": 0.9, "min_samples_split": 1}, "min_samples_split must be an int >= 2, got 1")])
def test_bad_settings_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FQI(**kwargs).fit(_chain())


def test_row_is_skipped_with_a_reason_without_scikit_learn(monkeypatch):
    monkeypatch.setitem(sys.modules, "sklearn.ensemble", None)  # import fails as if not installed
    row = bc.run_fqi(bc.ControlProtocol.quick())
    assert row["setting"] == "fqi-extra-trees" and "scikit-learn is not installed" in row["skipped"]
    assert "not requested" in bc.run_fqi(bc.ControlProtocol.quick(), requested=False)["skipped"]


def test_control_row_counts_successes_like_the_other_rows():
    protocol = bc.ControlProtocol(n_datasets=1, n_episodes=20, n_test=2, test_steps=30)
    import cvxlspi_bench.fqi as fqi

    class Small(fqi.FQI):  # a small forest: the row's bookkeeping is under test, not the learning
        def __init__(self, gamma, seed=0):
            super().__init__(gamma, n_iter=2, n_estimators=3, seed=seed)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(fqi, "FQI", Small)
        row = bc.run_fqi(protocol)
    steps = np.array(row["runs"][0]["steps"])
    assert row["datasets_at_limit"] == int(np.median(steps) >= 30) and row["runs"][0]["fit_time"] > 0
    assert row["share_episodes_at_limit"] == pytest.approx(np.mean(steps >= 30))
