"""Tests of the Fourier basis (Konidaris, Osentoski & Thomas 2011) against a direct evaluation."""

import itertools
import math

import numpy as np
import pytest

from cvxlspi.bases import ActionBlocks, Fourier


def direct(z, box, order, ds, max_nonzero=None, constant=True):
    """One feature at a time, straight from the definition (scalar loops, no numpy broadcasting)."""
    d = len(z)
    zbar = [(z[j] - box[j][0]) / (box[j][1] - box[j][0]) for j in range(d)]
    out = []
    for c in itertools.product(range(order + 1), repeat=d):
        if max_nonzero is not None and sum(v != 0 for v in c) > max_nonzero:
            continue
        if not constant and not any(c):
            continue
        us = sum(c[j] * zbar[j] for j in range(ds))
        ua = sum(c[j] * zbar[j] for j in range(ds, d))
        out.append(math.cos(math.pi * us) * math.cos(math.pi * ua))
    return np.array(out)


@pytest.mark.parametrize("ds, da, order, max_nonzero, constant",
                         [(1, 0, 3, None, True), (2, 0, 2, None, False), (4, 0, 3, 2, True),
                          (1, 1, 4, None, True), (2, 1, 2, 1, True), (3, 2, 1, None, False)])
def test_features_match_the_definition(ds, da, order, max_nonzero, constant):
    rng = np.random.default_rng(ds * 10 + da)
    box = np.sort(rng.uniform(-3, 3, size=(ds + da, 2)), axis=1)
    n = 7
    Z = box[:, 0] + rng.random((n, ds + da)) * (box[:, 1] - box[:, 0])
    S, A = Z[:, :ds], (Z[:, ds:] if da else None)
    basis = Fourier(order, bounds=box, max_nonzero=max_nonzero, constant=constant, state_dim=ds, action_dim=da)
    Phi = basis(S, A)
    ref = np.array([direct(z, box, order, ds, max_nonzero, constant) for z in Z])
    np.testing.assert_allclose(Phi, ref, rtol=0, atol=1e-13)
    assert basis.n_features == ref.shape[1] == len(basis.feature_names) == basis.frequencies.shape[0]
    # separable: every feature is (state function) * (action function)
    if da:
        np.testing.assert_allclose(basis.state_factor(S) * basis.action_factor(A), Phi, atol=1e-13)
        cand = rng.random((5, da))
        naive = np.array([[basis(S[i:i + 1], cand[j:j + 1])[0] @ np.arange(basis.n_features)
                           for j in range(5)] for i in range(n)])
        np.testing.assert_allclose(basis.q_grid(np.arange(basis.n_features), S, cand), naive, rtol=1e-12)
    if constant:
        np.testing.assert_array_equal(Phi[:, 0], 1.0)


def test_one_dimensional_closed_form_and_counts():
    x = np.linspace(-1, 3, 9)[:, None]
    basis = Fourier(3, bounds=[[-1, 3]], state_dim=1)
    Phi = basis(x)
    xbar = (x[:, 0] + 1) / 4
    np.testing.assert_allclose(Phi, np.stack([np.cos(np.pi * k * xbar) for k in range(4)], axis=1), atol=1e-14)
    # the (n+1)^d full basis; with at most k non-zero frequencies: sum_j C(d, j) n^j
    assert Fourier(3, state_dim=4, action_dim=0, bounds=np.tile([0, 1], (4, 1))).n_features == 4**4
    assert Fourier(3, bounds=np.tile([0, 1], (6, 1)), max_nonzero=2, state_dim=6, action_dim=0).n_features == \
        1 + 6 * 3 + 15 * 9


def test_fit_sets_the_box_from_the_data_and_reflects_outside():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(50, 2)) * [1.0, 5.0]
    basis = Fourier(2).fit(S)
    np.testing.assert_allclose(basis.bounds_, np.stack([S.min(0), S.max(0)], axis=1))
    Phi = basis(S)
    assert np.all(np.abs(Phi) <= 1 + 1e-15)
    # a point just beyond the box gets the features of its mirror image inside
    lo, hi = basis.bounds_[:, 0], basis.bounds_[:, 1]
    eps = 0.05 * (hi - lo)
    np.testing.assert_allclose(basis((hi + eps)[None]), basis((hi - eps)[None]), atol=1e-12)


def test_action_blocks_of_fourier_greedy_table():
    rng = np.random.default_rng(1)
    S = rng.uniform(-1, 1, size=(20, 4))
    blocks = ActionBlocks(Fourier(2, max_nonzero=2), n_actions=3).fit(S)
    w = rng.normal(size=blocks.n_features)
    Q = blocks.q_values(w, S)
    for a in range(3):
        np.testing.assert_allclose(Q[:, a], blocks(S, np.full(20, a)) @ w, rtol=1e-12)


def test_errors_name_the_argument():
    with pytest.raises(ValueError, match=r"order must be an int >= 0, got -1"):
        Fourier(-1)
    with pytest.raises(TypeError, match="order must be an int"):
        Fourier(2.5)
    with pytest.raises(ValueError, match=r"bounds must hold rows \[low, high\] with low < high, got \[1.0, 1.0\]"):
        Fourier(2, bounds=[[0, 1], [1, 1]])
    np.testing.assert_array_equal(Fourier(2, bounds=[0, 1]).bounds, [[0.0, 1.0]])
    with pytest.raises(ValueError, match=r"bounds must have shape \(n, 2\)"):
        Fourier(2, bounds=[0, 1, 2])
    with pytest.raises(ValueError, match="max_nonzero must be an int >= 1, got 0"):
        Fourier(2, max_nonzero=0)
    with pytest.raises(ValueError, match="input column 1 of \\[states, actions\\] is constant"):
        Fourier(2).fit(np.c_[np.arange(5.0), np.ones(5)])
    with pytest.raises(ValueError, match="is not fitted: bounds=None are set from the data range"):
        Fourier(2, state_dim=1, action_dim=0)(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="order must be >= 1 when constant=False"):
        Fourier(0, constant=False)


def test_to_dict_round_trip_keeps_the_fitted_box():
    import json

    rng = np.random.default_rng(2)
    S, A = rng.normal(size=(30, 2)), rng.normal(size=(30, 1))
    basis = Fourier(3, max_nonzero=2).fit(S, A)
    again = Fourier.from_dict(json.loads(json.dumps(basis.to_dict())))
    np.testing.assert_array_equal(again(S, A), basis(S, A))
    assert again.max_nonzero == 2 and again.n_features == basis.n_features


def test_lspi_with_fourier_blocks_balances_the_thesis_cartpole():
    import warnings

    from cvxlspi import LSPI, collect

    batch = collect("cvxlspi/CartPoleBalance-v0", n_episodes=200, seed=0)
    model = LSPI(ActionBlocks(Fourier(3), 2), gamma=0.95, evaluation="lstdq", regularizer="ridge", lam=1e-3,
                 solver="closed-form", max_iter=10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # PI may chatter between near-equal policies: not the point here
        model.fit(batch)
    result = model.evaluate("cvxlspi/CartPoleBalance-v0", n_episodes=10, seed=1)
    assert np.all(result.lengths == 200) and not result.terminated.any()  # random actions last ~23 steps


def test_lspi_with_fourier_saves_and_loads(tmp_path):
    import warnings

    from cvxlspi import LSPI, collect

    batch = collect("cvxlspi/CartPoleBalance-v0", n_episodes=30, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = LSPI(ActionBlocks(Fourier(2, max_nonzero=1), 2), gamma=0.95, regularizer="ridge", lam=1e-3,
                     solver="closed-form", max_iter=3).fit(batch)
    model.save(tmp_path / "m.json")
    again = LSPI.load(tmp_path / "m.json")
    np.testing.assert_array_equal(again.predict(batch.states), model.predict(batch.states))
    assert isinstance(again.basis_.state_basis, Fourier) and again.basis_.state_basis.max_nonzero == 1
