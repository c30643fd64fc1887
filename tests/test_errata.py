"""Checks of docs/errata.md items that no other test covers.

Each test is named after its item. Expected values come from an independent route:
a dense model-based computation, ``numpy.linalg.lstsq``, or the printed formula itself
(to show that it fails).
"""

from __future__ import annotations

import numpy as np
import pytest

from cvxlspi.bases import Laplace, Quadratic
from cvxlspi.evaluation import build_linear_system
from cvxlspi.lqr import LQR
from cvxlspi.policies import LinearPolicy
from cvxlspi.transitions import Transitions

GAMMA = 0.9


def _small_mdp(seed=0, n_states=5, n_actions=2):
    rng = np.random.default_rng(seed)
    P = rng.uniform(size=(n_states, n_actions, n_states))
    P /= P.sum(axis=2, keepdims=True)
    R = rng.standard_normal((n_states, n_actions))
    pi = rng.uniform(size=(n_states, n_actions))
    pi /= pi.sum(axis=1, keepdims=True)
    return P, R, pi


def test_item_1_p_acts_on_phi():
    """P[(s,a),(s',a')] = P(s,a,s') π(a'|s') gives Q^π = (I − γP)⁻¹R, the Bellman fixed point."""
    P, R, pi = _small_mdp()
    nS, nA = R.shape
    Pbig = (P[:, :, :, None] * pi[None, None, :, :]).reshape(nS * nA, nS * nA)
    Q = np.linalg.solve(np.eye(nS * nA) - GAMMA * Pbig, R.ravel()).reshape(nS, nA)
    # independent route: iterate the Bellman operator to its fixed point
    Qit = np.zeros_like(R)
    for _ in range(2000):
        Qit = R + GAMMA * np.einsum("sat,t->sa", P, np.sum(pi * Qit, axis=1))
    np.testing.assert_allclose(Q, Qit, rtol=1e-10, atol=1e-10)


def test_item_2_transpose_and_rank():
    """w = (CᵀC)⁻¹CᵀR equals lstsq; the printed (CᵀC)⁻¹CR has no matching dimensions; rank C = rank Φ."""
    P, R, pi = _small_mdp(1)
    nS, nA = R.shape
    Pbig = (P[:, :, :, None] * pi[None, None, :, :]).reshape(nS * nA, nS * nA)
    rng = np.random.default_rng(2)
    k = 4
    Phi = rng.standard_normal((nS * nA, k))
    C = Phi - GAMMA * Pbig @ Phi
    w = np.linalg.solve(C.T @ C, C.T @ R.ravel())
    np.testing.assert_allclose(w, np.linalg.lstsq(C, R.ravel(), rcond=None)[0], rtol=1e-10)
    with pytest.raises(ValueError):
        np.linalg.solve(C.T @ C, C @ R.ravel())
    assert np.linalg.matrix_rank(C) == np.linalg.matrix_rank(Phi) == k


def test_item_4_sums_grow_with_n_not_the_solution():
    """A and b of the sums grow like N; A/N, b/N and w do not depend on the scaling."""
    m = LQR.thesis_1d()
    rng = np.random.default_rng(3)
    ratios = []
    for n in (2000, 8000):
        s = 2 * rng.standard_normal((n, 1))
        a = rng.standard_normal((n, 1))
        t = Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(n, bool), np.zeros(n, bool))
        basis = Quadratic(1, 1).fit(t.states, t.actions)
        mean = build_linear_system(t, basis, LinearPolicy(0.3), 0.99, "lstdq")
        total = build_linear_system(t, basis, LinearPolicy(0.3), 0.99, "lstdq", scale="sum")
        np.testing.assert_allclose(total.A / n, mean.A, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.linalg.solve(total.A, total.b), np.linalg.solve(mean.A, mean.b), rtol=1e-8)
        ratios.append(np.linalg.norm(total.A) / np.linalg.norm(mean.A))
    assert ratios == pytest.approx([2000, 8000], rel=1e-12)


def test_item_16_laplace_product_runs_over_all_inputs():
    """M^d functions per block (+1 constant), and the features depend on the last input."""
    basis = Laplace(3, bounds=[2.0, 3.0], state_dim=1)
    assert basis.n_features == 3**2 + 1
    x = np.array([[0.3]])
    f1 = basis(x, np.array([[-1.1]]))
    f2 = basis(x, np.array([[0.4]]))
    assert np.max(np.abs(f1 - f2)) > 0.1
