"""Greedy improvement: separable grid vs brute force, discrete argmax and ties, the closed form
for the quadratic basis vs the LQR oracle, undefined greedy steps, grids and policies."""

from __future__ import annotations

import numpy as np
import pytest

from cvxlspi.bases import ActionBlocks, GaussianRBF, Laplace, Polynomial, Quadratic
from cvxlspi.greedy import GreedyStep, GreedyStepUndefined, action_grid, greedy_actions
from cvxlspi.lqr import LQR
from cvxlspi.policies import ConstantPolicy, GreedyPolicy, LinearPolicy, RandomPolicy


def _brute_force(basis, w, states, cands):
    """argmax_j phi(s_i, a_j)'w one pair at a time (independent of q_grid / state_factor)."""
    out = []
    for s in states:
        vals = [basis(s[None, :], np.atleast_1d(a)[None, :] if np.ndim(a) else np.array([a]))[0] @ w for a in cands]
        out.append(int(np.argmax(vals)))
    return np.array(out)


@pytest.mark.parametrize(
    "make",
    [
        lambda: GaussianRBF.uniform(40, low=[-8, -4], high=[8, 4], seed=0),
        lambda: Laplace(M=6),
        lambda: Polynomial(3),
    ],
)
def test_grid_greedy_equals_brute_force(make):
    rng = np.random.default_rng(0)
    S = rng.uniform(-3, 3, (25, 1))
    A = rng.uniform(-3, 3, (25, 1))
    basis = make().fit(np.vstack([S, [[4.0]]]), np.vstack([A, [[3.5]]]))
    w = rng.standard_normal(basis.n_features)
    cands = np.linspace(-3, 3, 31)[:, None]
    expected = _brute_force(basis, w, S, cands)
    for method in ("grid", "naive"):
        step = GreedyStep(basis, actions=cands, method=method)
        np.testing.assert_array_equal(step.indices(w, S), expected)
        np.testing.assert_allclose(step(w, S), cands[expected])
    # the LSPI path: cached state factor
    step = GreedyStep(basis, actions=cands)
    np.testing.assert_array_equal(step.indices(w, None, state_factor=basis.state_factor(S)), expected)


def test_default_grid_is_the_thesis_grid():
    basis = Laplace(M=4).fit(np.array([[1.0], [-2.0]]), np.array([[3.2], [-1.0]]))
    step = GreedyStep(basis)
    assert step.method == "grid"
    np.testing.assert_allclose(step.candidates[:, 0], np.linspace(-3, 3, 201))


def test_product_grid_two_dim_actions():
    g = action_grid(-1, 1, n=3, action_dim=2)
    np.testing.assert_allclose(g, [[-1, -1], [-1, 0], [-1, 1], [0, -1], [0, 0], [0, 1], [1, -1], [1, 0], [1, 1]])
    rng = np.random.default_rng(1)
    basis = Laplace(M=3).fit(rng.uniform(-2, 2, (30, 1)), rng.uniform(-2, 2, (30, 2)))
    w = rng.standard_normal(basis.n_features)
    S = rng.uniform(-1, 1, (7, 1))
    cands = action_grid(-1.5, 1.5, n=11, action_dim=2)
    np.testing.assert_array_equal(GreedyStep(basis, cands).indices(w, S), _brute_force(basis, w, S, cands))
    with pytest.warns(UserWarning, match="outside its bounds"):  # default grid [-3, 3] > bounds
        assert GreedyStep(basis).candidates.shape == (201**2, 2)
    with pytest.raises(ValueError, match=r"product action grid would have 8120601 points"):
        action_grid(action_dim=3)


def test_discrete_argmax_and_ties_lowest_index():
    rng = np.random.default_rng(2)
    S = rng.uniform(-1, 1, (40, 2))
    basis = ActionBlocks(Laplace(M=3), 3).fit(S)
    k = basis.n_state_features
    w = rng.standard_normal(3 * k)
    expected = _brute_force(basis, w, S, [0, 1, 2])
    np.testing.assert_array_equal(greedy_actions(basis, w, S), expected)
    np.testing.assert_array_equal(greedy_actions(basis, w, S, method="naive"), expected)
    assert greedy_actions(basis, w, S).dtype == np.int64
    # all-equal Q (w = 0) and a two-way tie between actions 1 and 2: lowest index wins
    np.testing.assert_array_equal(greedy_actions(basis, np.zeros(3 * k), S), 0)
    w_tie = np.zeros(3 * k)
    w_tie[k] = w_tie[2 * k] = 1.0  # constants of blocks 1 and 2
    np.testing.assert_array_equal(greedy_actions(basis, w_tie, S), 1)
    # a subset of candidate actions
    np.testing.assert_array_equal(greedy_actions(basis, w_tie, S, actions=np.array([2, 0])), 2)


def test_closed_form_matches_oracle_greedy_gain():
    """Weights of the exact Q of a = -K s (oracle) give the oracle's improved gain."""
    for lqr, K in [(LQR.thesis_1d(), np.array([[0.2]])), (LQR.dean_3d(), 0.5 * np.eye(3))]:
        n, m = lqr.state_dim, lqr.action_dim
        q = lqr.q_matrix(K)
        basis = Quadratic(n, m)
        w = basis.weights_from_q(-q.H, -q.c)  # Q = -(z'Hz + c) in the oracle's sign
        step = GreedyStep(basis)
        assert step.method == "closed-form"
        np.testing.assert_allclose(step.gain(w), lqr.greedy_gain(K), rtol=1e-10, atol=1e-12)
        S = np.random.default_rng(0).standard_normal((5, n))
        np.testing.assert_allclose(step(w, S), -S @ lqr.greedy_gain(K).T, rtol=1e-10, atol=1e-12)


def test_closed_form_agrees_with_a_fine_grid():
    basis = Quadratic(1, 1)
    w = np.array([1.0, -1.0, -2.0, -1.3])  # K = w4 / (2 w3) = 0.325
    S = np.linspace(-3, 3, 13)[:, None]
    grid = np.linspace(-3, 3, 6001)[:, None]
    a_grid = greedy_actions(basis, w, S, actions=grid)
    a_cf = greedy_actions(basis, w, S)
    np.testing.assert_allclose(a_cf, -0.325 * S)
    assert np.max(np.abs(a_grid - a_cf)) <= 0.5e-3 + 1e-12


@pytest.mark.parametrize("w33", [0.0, 0.5])
def test_closed_form_undefined_is_an_error_not_a_grid_fallback(w33):
    basis = Quadratic(1, 1)
    with pytest.raises(GreedyStepUndefined, match="greedy step undefined"):
        greedy_actions(basis, [0.0, -1.0, w33, 1.0], np.ones((3, 1)))
    assert issubclass(GreedyStepUndefined, ValueError)
    # a grid is only used when asked for explicitly
    a = greedy_actions(basis, [0.0, -1.0, w33, 1.0], np.ones((3, 1)), method="grid")
    assert a.shape == (3, 1)


def test_greedy_bad_input():
    basis = Quadratic(1, 1)
    with pytest.raises(ValueError, match=r"method must be one of .*got 'newton'"):
        GreedyStep(basis, method="newton")
    with pytest.raises(TypeError, match=r"method must be a string.*got int 3"):
        GreedyStep(basis, method=3)
    with pytest.raises(ValueError, match="actions must be None with method='closed-form'"):
        GreedyStep(basis, actions=np.zeros((3, 1)), method="closed-form")
    with pytest.raises(ValueError, match="method='closed-form' needs a basis with a greedy_gain"):
        GreedyStep(Laplace(M=2, bounds=[1, 1], state_dim=1), method="closed-form")
    with pytest.raises(ValueError, match="method='discrete' needs a discrete-action basis"):
        GreedyStep(basis, method="discrete")
    blocks = ActionBlocks(Laplace(M=2, bounds=[1.0]), 2)
    with pytest.raises(ValueError, match=r"actions must be in \[0, 2\)"):
        GreedyStep(blocks, actions=np.array([0, 2]))
    with pytest.raises(ValueError, match=r"actions must have 2 columns"):
        GreedyStep(Laplace(M=2, bounds=[1, 1, 1], state_dim=1), actions=np.zeros((4, 3)))


def test_policies():
    lp = LinearPolicy(0.5)
    np.testing.assert_allclose(lp(np.array([[2.0], [-1.0]])), [[-1.0], [0.5]])
    np.testing.assert_allclose(lp.act(np.array([2.0])), [-1.0])
    with pytest.raises(ValueError, match=r"states must have 1 columns"):
        LinearPolicy(np.zeros((1, 1)))(np.zeros((2, 3)))
    assert ConstantPolicy(1).act(np.zeros(2)) == 1
    r = RandomPolicy(2, seed=0)
    a = r(np.zeros((100, 2)))
    assert set(np.unique(a)) == {0, 1}
    with pytest.raises(ValueError, match="give exactly one of n_actions"):
        RandomPolicy()
    gp = GreedyPolicy(Quadratic(1, 1), [0.0, -1.0, -2.0, -2.0])
    assert gp.gain[0, 0] == pytest.approx(0.5)
    np.testing.assert_allclose(gp.act(np.array([1.0])), [-0.5])


def test_policy_evaluate_on_envs():
    res = ConstantPolicy(0).evaluate("cvxlspi/CartPoleBalance-v0", n_episodes=3, seed=0)
    assert res.n_episodes == 3 and np.all(res.terminated) and np.all(res.lengths < 50)
    res2 = ConstantPolicy(0).evaluate("cvxlspi/CartPoleBalance-v0", n_episodes=3, seed=0)
    np.testing.assert_array_equal(res.lengths, res2.lengths)  # seeded
    # LQR env: discounted return of the optimal policy from a fixed start, Monte Carlo vs V*(s0)
    from cvxlspi.envs.lqr_env import LQREnv

    lqr = LQR.thesis_1d()
    env = LQREnv(init_cov=np.zeros((1, 1)) + 1e-300)
    out = LinearPolicy(lqr.optimal_gain()).evaluate(env, n_episodes=60, seed=0, gamma=0.99, max_steps=400)
    v0 = -(lqr.optimal_value().c)  # s0 ~ 0: V*(0) = -c*
    se = out.discounted_returns.std(ddof=1) / np.sqrt(out.n_episodes)
    assert abs(out.discounted_returns.mean() - v0) < 4 * se + 0.99**400 * 2 * abs(v0)


def test_bench_quick_greedy_ratio_is_marked_unrepresentative():
    from cvxlspi_bench.pi import _greedy_ratio

    g = _greedy_ratio(quick=True)
    assert g["n_states"] == 200 and g["representative"] is False and "NOT representative" in g["note"]
    assert g["same_actions"]
