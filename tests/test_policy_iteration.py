"""LSPI / BRPI estimator: statistical checks against the exact LQR oracle, solver agreement,
CartPole smoke test, convergence/cycle reporting, persistence and named errors.

Expected values come from :class:`cvxlspi.lqr.LQR` (python-control) and docs/errata.md's
reference values, never from the code under test.
"""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

import solvers
from cvxlspi.bases import ActionBlocks, GaussianRBF, Laplace, Polynomial, Quadratic
from cvxlspi.envs.lqr_env import LQREnv
from cvxlspi.greedy import GreedyStepUndefined
from cvxlspi.lqr import LQR
from cvxlspi.policies import GreedyPolicy, LinearPolicy, RandomPolicy
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning, NotFittedError
from cvxlspi.transitions import Transitions, collect

K_STAR = 0.5351587706  # docs/errata.md reference values
BRPI_LIMIT = 0.54710320
N_SETS = 10


@pytest.fixture(scope="module")
def lqr1():
    return LQR.thesis_1d()


@pytest.fixture(scope="module")
def lqr_batches():
    """The thesis' data sets: one 2000-step trajectory each, a ~ N(0, 1), double-sampled."""
    return [collect(LQREnv(), n_steps=2000, seed=100 + i, double_sample=True) for i in range(N_SETS)]


def _gains(batches, **kw):
    out = []
    for t in batches:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", max_iter=8, **kw).fit(t)
        g = [r.gain[0, 0] for r in m.history_]
        out.append(g + [g[-1]] * (8 - len(g)))  # a converged run keeps its gain
    return np.array(out)


# ----------------------------------------------------------------------------- 1-D LQR
def test_lspi_reaches_kstar_like_exact_policy_iteration(lqr1, lqr_batches):
    # oracle: exact (Hewer) policy iteration from K0 = 0
    exact = lqr1.policy_iteration(0.0, n_iter=6).gains[:, 0, 0]
    assert abs(lqr1.optimal_gain()[0, 0] - K_STAR) < 1e-8
    G = _gains(lqr_batches)
    mean = G.mean(axis=0)
    se = G.std(axis=0, ddof=1) / np.sqrt(N_SETS)
    # docs/errata.md item 24: data means 0.7491/0.5511/0.5349/0.5348 track exact PI to within ~1e-3
    for k in range(4):
        assert abs(mean[k] - exact[k + 1]) < 4 * se[k] + 1.5e-3, (k, mean[k], exact[k + 1], se[k])
    # the issue: K* within 5e-3 by iteration 3-4. docs/errata.md item 24 gives a per-data-set sd of ~0.0019-0.0023
    # at iterations 3-8, so a per-set bound of 5e-3 would fail ~1 % of sets by chance: bound the
    # mean over the N_SETS data sets (se ~ 7e-4) at every iteration 3..8 instead.
    for k in range(2, 8):
        assert abs(G[:, k].mean() - K_STAR) < 5e-3, (k + 1, G[:, k].mean())
    assert abs(np.median(G[:, 3]) - K_STAR) < 5e-3


def test_brpi_converges_to_its_biased_limit(lqr_batches):
    G = _gains(lqr_batches, evaluation="brm")[:, -1]
    se = G.std(ddof=1) / np.sqrt(N_SETS)
    assert abs(G.mean() - BRPI_LIMIT) < 4 * se + 2e-3, (G.mean(), se)
    assert G.mean() - K_STAR > 0.008  # the +2.2 % bias of docs/errata.md items 5 / 24 is visible


def test_double_sampled_brm_removes_the_bias(lqr_batches):
    G = _gains(lqr_batches, evaluation="brm-double")[:, -1]
    se = G.std(ddof=1) / np.sqrt(N_SETS)
    assert abs(G.mean() - K_STAR) < 4 * se + 1.5e-3, (G.mean(), se)


def test_history_records_and_fitted_attributes(lqr1, lqr_batches):
    t = lqr_batches[0]
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", tol=1e-8, max_iter=20).fit(t)
    assert m.converged_ and not m.cycle_detected_
    assert m.n_iter_ == len(m.history_) == len(m.solutions_)
    assert m.weights_.shape == (4,) and m.n_features_ == 4
    np.testing.assert_allclose(m.weights_, m.history_[-1].weights)
    r = m.history_[0]
    assert r.iteration == 1 and r.status == "optimal" and r.solver == "closed-form"
    assert r.time_features >= 0 and r.time_solve >= 0 and r.time_greedy >= 0
    assert r.changed == 1.0 and np.isinf(r.weight_change)
    # gain_ is the greedy gain of weights_: a = -K s, K = w4 / (2 w3) (thesis 6.5)
    w = m.weights_
    assert m.gain_[0, 0] == pytest.approx(w[3] / (2 * w[2]), rel=1e-12)
    s = np.linspace(-3, 3, 7)[:, None]
    np.testing.assert_allclose(m.predict(s), -s * m.gain_[0, 0])
    pol = m.policy()
    assert isinstance(pol, GreedyPolicy)
    np.testing.assert_allclose(pol(s), m.predict(s))
    # the learned policy's value is close to optimal (oracle)
    assert lqr1.cost_gap(m.gain_) < 1e-3 * (lqr1.optimal_value().P[0, 0] + lqr1.optimal_value().c)
    # the user's basis is left unfitted/untouched; basis_ is a copy
    assert m.basis_ is not m.basis
    np.testing.assert_allclose(m.q_values(s, -s * 0.5), m.basis_(s, -s * 0.5) @ w)


def test_callback_sees_every_iteration_as_it_ends(lqr_batches):
    t = lqr_batches[0]
    seen = []
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", tol=1e-8, callback=seen.append).fit(t)
    assert [r.iteration for r in seen] == [r.iteration for r in m.history_]
    for a, b in zip(seen, m.history_):  # the records themselves (the last may gain its stop reason)
        np.testing.assert_array_equal(a.weights, b.weights)
    # lam="auto": every run of the search reports, told apart by its λ
    seen.clear()
    m = LSPI(Quadratic(1, 1), regularizer="ridge", lam="auto", callback=seen.append).fit(t)
    lams = sorted({r.lam for r in seen})
    assert len(lams) == len(m.lam_search_.lams) and len(seen) == int(m.lam_search_.n_iter.sum())
    # the callback is code: not saved, and the loaded model has none
    assert LSPI.from_dict(json.loads(json.dumps(m.to_dict()))).callback is None
    with pytest.raises(TypeError, match="callback must be a callable"):
        LSPI(Quadratic(1, 1), callback="print").fit(t)


def test_default_greedy_grid_spans_the_data_action_range(lqr_batches):
    t = lqr_batches[0]
    a = t.actions.ravel()
    m = LSPI(Polynomial(2), regularizer="none", solver="closed-form", max_iter=3).fit(t)
    # independent route: 201 evenly spaced points from the smallest to the largest action of the batch
    np.testing.assert_allclose(m.actions_.ravel(), np.linspace(a.min(), a.max(), 201))
    s = np.linspace(-5, 5, 11)[:, None]
    assert np.all(np.isin(m.predict(s), m.actions_.ravel()))
    assert a.min() <= m.predict(s).min() and m.predict(s).max() <= a.max()
    loaded = LSPI.from_dict(json.loads(json.dumps(m.to_dict())))
    np.testing.assert_array_equal(loaded.actions_, m.actions_)
    np.testing.assert_array_equal(loaded.predict(s), m.predict(s))
    with pytest.raises(ValueError, match="actions must be None, 'thesis' or an array"):
        LSPI(Polynomial(2), actions="grid").fit(t)


def _fitted_gain(model, s):
    """Least-squares slope K of the greedy actions a(s) ~ -K s on a state grid."""
    a = model.predict(s)[:, 0]
    return -float(s[:, 0] @ a / (s[:, 0] @ s[:, 0])), a


def test_lspi_with_general_basis_on_lqr_grid_greedy(lqr1, lqr_batches):
    """Polynomial(2) (the exact Q family, but no closed form) with the thesis' 201-point grid:
    the grid route must find K* (oracle) up to the grid step 0.03 and data noise."""
    s = np.linspace(-2, 2, 41)[:, None]
    opt = lqr1.optimal_value()
    for t in lqr_batches[1:4]:
        m = LSPI(Polynomial(2), regularizer="none", solver="closed-form", max_iter=15, actions="thesis").fit(t)
        assert m.converged_ and m.stop_reason_ == "policy-stable"
        K, a = _fitted_gain(m, s)
        assert np.all(np.isin(a, np.linspace(-3, 3, 201)))
        np.testing.assert_array_equal(m.actions_, np.linspace(-3, 3, 201)[:, None])
        # measured: |K - K*| <= 4.7e-3, max |a + K* s| <= 0.027; a 10 % gain error gives 0.107 at |s| = 2
        assert abs(K - K_STAR) < 0.01, K
        assert np.max(np.abs(a + K_STAR * s[:, 0])) < 0.05
        assert lqr1.cost_gap(np.array([[K]])) < 1e-4 * (opt.P[0, 0] + opt.c)


def test_lspi_laplace_grid_smoke(lqr_batches):
    """Laplace(M=5), wsqrt-lasso: a smoke test of the default regularizer with the grid step.

    This basis does not contain the quadratic Q and LSPI does not converge in 15 iterations on
    these data (measured fitted gains 0.42-0.51 vs K* = 0.535), so only a loose bound is asserted;
    the accuracy of the grid route is tested above with Polynomial(2).
    """
    t = lqr_batches[1]
    with pytest.warns(ConvergenceWarning):
        m = LSPI(Laplace(M=5), regularizer="wsqrt-lasso", solver="cd", max_iter=15).fit(t)
    s = np.linspace(-2, 2, 41)[:, None]
    K, a = _fitted_gain(m, s)
    assert a.shape == (41,) and np.all(np.isin(a, m.actions_.ravel()))
    assert 0.35 < K < 0.65, K


# ----------------------------------------------------------------------------- n-D LQR
def test_lspi_dean_3d_small_cost_gap():
    m = LQR.dean_3d()
    rng = np.random.default_rng(7)
    N = 5000
    s = 2 * rng.standard_normal((N, 3))
    a = 2 * rng.standard_normal((N, 3))
    t = Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(N, bool), np.zeros(N, bool))
    K0 = 0.5 * np.eye(3)  # K = 0 has infinite value here (open loop unstable, docs/errata.md item 22)
    assert m.finite_value(K0)
    model = LSPI(Quadratic(3, 3), regularizer="none", solver="closed-form", policy0=LinearPolicy(K0)).fit(t)
    opt = m.optimal_value()
    cost = np.trace(opt.P) + opt.c
    assert model.converged_
    assert model.gain_.shape == (3, 3)
    assert m.cost_gap(model.gain_) < 1e-2 * cost
    assert m.cost_gap(model.gain_) < 0.1 * m.cost_gap(K0)


# ----------------------------------------------------------------------------- solvers agree
@pytest.mark.parametrize(
    "evaluation, regularizer, lam",
    [(e, r, lam) for e in ("lstdq", "brm") for r, lam in
     [("none", None), ("ridge", 1e-2), ("lasso", 1e-2), ("sqrt-lasso", 1e-2), ("wsqrt-lasso", None)]],
)
def test_every_solver_gives_clarabels_policy_quadratic(lqr_batches, regularizer, lam, evaluation):
    t = lqr_batches[2]
    kw = dict(evaluation=evaluation, regularizer=regularizer, lam=lam, max_iter=6)
    kind_problem = {"none": solvers.LeastSquares, "ridge": solvers.Ridge, "lasso": solvers.Lasso,
                    "sqrt-lasso": solvers.SqrtLasso, "wsqrt-lasso": solvers.WeightedSqrtLasso}[regularizer]
    able = [s for s in solvers.available_solvers() if s != "clarabel"
            and solvers.get_solver(s).supports(kind_problem(np.eye(2), np.ones(2), **({} if lam is None else {"lam": lam})))]
    assert able, "at least one other solver supports every kind"
    if evaluation == "lstdq" and regularizer == "wsqrt-lasso":
        # SPICE weights on the 4 x 4 LSTD-Q system shrink the a^2 weight to 0: every solver must
        # agree that the greedy step is undefined (and say what to do instead)
        for name in ["clarabel", *able]:
            with pytest.raises(GreedyStepUndefined, match="weighted square-root LASSO"):
                LSPI(Quadratic(1, 1), solver=name, **kw).fit(t)
        return
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        ref = LSPI(Quadratic(1, 1), solver="clarabel", **kw).fit(t)
        probe = ref.solutions_[0]
        for name in able:
            other = LSPI(Quadratic(1, 1), solver=name, **kw).fit(t)
            assert other.n_iter_ == ref.n_iter_, name
            for r_ref, r_o in zip(ref.history_, other.history_):
                np.testing.assert_allclose(r_o.gain, r_ref.gain, rtol=0, atol=1e-6, err_msg=name)
    assert probe.status == "optimal"


def test_cd_matches_clarabel_policy_on_grid_basis(lqr_batches):
    """A general basis (RBF, 51 features), wsqrt-lasso: identical greedy actions up to ties."""
    t = lqr_batches[3]
    basis = GaussianRBF.uniform(50, low=[-8, -4], high=[8, 4], seed=0)
    kw = dict(evaluation="brm", regularizer="wsqrt-lasso", max_iter=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        ref = LSPI(basis, solver="clarabel", **kw).fit(t)
        cd = LSPI(basis, solver="cd", **kw).fit(t)
    np.testing.assert_allclose(cd.weights_, ref.weights_, atol=1e-5 * max(1, np.abs(ref.weights_).max()))
    s = np.linspace(-4, 4, 81)[:, None]
    grid = ref.actions_
    np.testing.assert_array_equal(cd.actions_, grid)
    Q = ref.basis_.q_grid(ref.weights_, s, grid)
    a_cd = cd.predict(s)
    j_cd = np.argmin(np.abs(a_cd[:, 0][:, None] - grid[:, 0][None, :]), axis=1)  # the grid index of each action
    np.testing.assert_array_equal(grid[j_cd, 0], a_cd[:, 0])
    # the action chosen with CD's weights is optimal for Clarabel's Q up to a tie tolerance
    assert np.all(Q[np.arange(len(s)), j_cd] >= Q.max(axis=1) - 1e-6 * np.abs(Q).max())


# ----------------------------------------------------------------------------- CartPole
@pytest.fixture(scope="module")
def cartpole_batch():
    return collect("cvxlspi/CartPoleBalance-v0", n_episodes=200, seed=0)


def test_cartpole_lspi_beats_random(cartpole_batch):
    env = "cvxlspi/CartPoleBalance-v0"
    rnd = RandomPolicy(2, seed=0).evaluate(env, n_episodes=20, seed=1000)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = LSPI(ActionBlocks(Laplace(M=10), 2), gamma=0.95, regularizer="none", solver="closed-form",
                     max_iter=20).fit(cartpole_batch)
    assert model.n_features_ == 202
    res = model.evaluate(env, n_episodes=20, seed=1000)
    # measured (seed 0): random ~ 22-26 steps; LSPI ~ 100-160 steps
    assert rnd.mean_length < 35
    assert res.mean_length > 3 * rnd.mean_length
    a = model.predict(cartpole_batch.next_states[:5])
    assert a.dtype == np.int64 and set(np.unique(a)) <= {0, 1}


# ----------------------------------------------------------------------------- convergence & cycles
class _FlipSolver:
    """Returns two fixed weight vectors alternately: the greedy policy chatters with period 2."""

    name = "flip-test"

    def __init__(self, w_a, w_b, status="optimal"):
        self.ws = [np.asarray(w_a, float), np.asarray(w_b, float)]
        self.status = status
        self.calls = 0

    def supports(self, problem):
        return True

    def solve(self, problem, *, warm_start=None, **options):
        # pattern a, b, a, b, ... (the policy after b equals the policy after the first a)
        w = self.ws[self.calls % 2]
        self.calls += 1
        return solvers.Solution(w=w.copy(), objective=0.0, status=self.status, solver=self.name, iterations=1,
                                gap=0.0, solve_time=0.0)


def _toy_discrete_batch(n=50, seed=0):
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (n, 1))
    return Transitions(s, rng.integers(0, 2, n), -s[:, 0] ** 2, np.clip(s + 0.1, -1, 1), np.zeros(n, bool),
                       np.zeros(n, bool))


def test_cycle_is_detected_and_reported():
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)  # 2 x 3 features
    # w_a prefers action 1 everywhere (constant of block 1), w_b action 0 (constant of block 0)
    w_a = [0, 0, 0, 1, 0, 0]
    w_b = [1, 0, 0, 0, 0, 0]
    flip = _FlipSolver(w_a, w_b)
    with pytest.warns(ConvergenceWarning, match="cycle"):
        m = LSPI(basis, regularizer="none", solver=flip, max_iter=10).fit(_toy_discrete_batch())
    assert m.cycle_detected_ and not m.converged_
    assert m.history_[-1].cycle == 2
    assert m.n_iter_ < 10
    # on_cycle="continue" runs to max_iter and warns that it did not converge
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        m2 = LSPI(basis, regularizer="none", solver=_FlipSolver(w_a, w_b), max_iter=6, on_cycle="continue").fit(
            _toy_discrete_batch())
    assert m2.n_iter_ == 6 and m2.cycle_detected_


def test_max_iter_warns(lqr_batches):
    with pytest.warns(ConvergenceWarning, match="max_iter=1"):
        m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", max_iter=1).fit(lqr_batches[0])
    assert not m.converged_ and m.n_iter_ == 1


def test_undefined_greedy_step_is_an_error(lqr_batches):
    class Bad(_FlipSolver):
        name = "bad-test"

    bad = Bad([0.0, -1.0, 0.5, 1.0], [0.0, -1.0, 0.5, 1.0])  # a^2 weight > 0
    with pytest.raises(GreedyStepUndefined, match="iteration 1: greedy step undefined"):
        LSPI(Quadratic(1, 1), regularizer="none", solver=bad).fit(lqr_batches[0])


def test_warm_start_is_passed():
    seen = []

    class Spy(_FlipSolver):
        name = "spy-test"

        def solve(self, problem, *, warm_start=None, **options):
            seen.append(None if warm_start is None else warm_start.copy())
            return super().solve(problem)

    spy = Spy([0, 0, 0, 1, 0, 0], [0, -1, 0, 0, 0, 0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        LSPI(ActionBlocks(Laplace(M=2, bounds=[1.1]), 2), regularizer="none", solver=spy, max_iter=3).fit(
            _toy_discrete_batch())
    assert seen[0] is None
    np.testing.assert_allclose(seen[1], [0, 0, 0, 1, 0, 0])


# ----------------------------------------------------------------------------- API
def test_not_fitted_and_params(lqr_batches, tmp_path):
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form")
    with pytest.raises(NotFittedError, match="not fitted"):
        m.predict(np.zeros((1, 1)))
    p = m.get_params()
    assert p["gamma"] == 0.99 and p["evaluation"] == "lstdq" and p["solver"] == "closed-form"
    assert m.set_params(gamma=0.9) is m and m.gamma == 0.9
    with pytest.raises(ValueError, match="invalid parameter 'gama'"):
        m.set_params(gama=0.9)
    clone = LSPI(**m.get_params())
    assert clone.get_params() == m.get_params()
    assert "gamma=0.9" in repr(m)


@pytest.mark.parametrize("basis", [Quadratic(1, 1), Laplace(M=4), GaussianRBF.uniform(10, [-8, -4], [8, 4], seed=1)])
def test_save_load_round_trip(lqr_batches, tmp_path, basis):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m = LSPI(basis, evaluation="brm", regularizer="wsqrt-lasso", solver="cd", max_iter=4).fit(lqr_batches[0])
    path = tmp_path / "model.json"
    m.save(path)
    json.loads(path.read_text())  # plain JSON
    m2 = LSPI.load(path)
    s = np.linspace(-3, 3, 13)[:, None]
    np.testing.assert_array_equal(m2.predict(s), m.predict(s))
    np.testing.assert_allclose(m2.q_values(s, s * 0.1), m.q_values(s, s * 0.1), rtol=1e-12)
    assert m2.n_iter_ == m.n_iter_ and m2.converged_ == m.converged_
    assert len(m2.history_) == len(m.history_)


def test_save_load_discrete(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m = LSPI(ActionBlocks(Laplace(M=3), 2), regularizer="ridge", lam=1e-3, solver="closed-form", gamma=0.9).fit(
            _toy_discrete_batch(200))
    m.save(tmp_path / "m.json")
    m2 = LSPI.load(tmp_path / "m.json")
    s = np.linspace(-1, 1, 21)[:, None]
    np.testing.assert_array_equal(m2.predict(s), m.predict(s))
    np.testing.assert_allclose(m2.q_values(s), m.q_values(s))


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(regularizer="l1"), ValueError, r"regularizer must be one of .* got 'l1'"),
        (dict(solver="nope"), ValueError, r"solver.*'nope'"),
        (dict(evaluation="td"), ValueError, r"evaluation must be one of .* got 'td'"),
        # λ omitted: 1e-6 for ridge, cross-validated for lasso/sqrt-lasso (tests/test_model_selection.py)
        (dict(regularizer="wsqrt-lasso", lam="cv"), ValueError, r"lam='cv' needs a regularizer with a λ"),
        (dict(regularizer="none", lam="cv"), ValueError, r"got regularizer='none' \(it is unregularized\)"),
        (dict(evaluation="brm-double", lam="cv"), ValueError, r"lam='cv' supports evaluation in"),
        (dict(cv=1), ValueError, r"cv must be an int >= 2"),
        (dict(lam=[0.1]), ValueError, r"at least 2 values"),
        (dict(select="best"), ValueError, r"select must be one of"),
        (dict(regularizer="wsqrt-lasso", lam=0.1), ValueError, r"lam must be None for regularizer='wsqrt-lasso'"),
        (dict(regularizer="none", lam=0.1, solver="closed-form"), ValueError, r"lam must be None for regularizer='none'"),
        (dict(gamma=1.0), ValueError, r"gamma must be in \[0, 1\), got 1.0"),
        (dict(gamma=-0.1), ValueError, r"gamma must be in \[0, 1\), got -0.1"),
        (dict(gamma="0.9"), TypeError, r"gamma must be a real number"),
        (dict(regularizer="none", solver="cd"), ValueError, r"solver 'cd' does not support regularizer='none'"),
        (dict(max_iter=0), ValueError, r"max_iter must be an int >= 1, got 0"),
        (dict(terminal="absorb"), ValueError, r"terminal must be one of .* got 'absorb'"),
        (dict(policy0=3), ValueError, r"policy0 must be None, 'random'"),
    ],
)
def test_bad_parameters_are_named(lqr_batches, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        LSPI(Quadratic(1, 1), **kwargs).fit(lqr_batches[0])


def test_basis_transitions_mismatch(lqr_batches, cartpole_batch):
    with pytest.raises(ValueError, match=r"basis state_dim=2 does not match the transitions' state dimension 1"):
        LSPI(Quadratic(2, 1), regularizer="none", solver="closed-form").fit(lqr_batches[0])
    with pytest.raises(ValueError, match=r"basis action_dim=2 does not match the transitions' action dimension 1"):
        LSPI(Quadratic(1, 2), regularizer="none", solver="closed-form").fit(lqr_batches[0])
    with pytest.raises(ValueError, match="is for discrete actions"):
        LSPI(ActionBlocks(Laplace(M=3), 2)).fit(lqr_batches[0])
    with pytest.raises(ValueError, match="is for continuous actions"):
        LSPI(Laplace(M=3)).fit(cartpole_batch)
    with pytest.raises(ValueError, match=r"actions must be in \[0, 1\)"):
        LSPI(ActionBlocks(Laplace(M=3), 1)).fit(cartpole_batch)


def test_brm_double_needs_second_next_state(cartpole_batch):
    with pytest.raises(ValueError, match="brm-double' needs transitions.next_states2"):
        LSPI(ActionBlocks(Laplace(M=3), 2), evaluation="brm-double", regularizer="wsqrt-lasso").fit(cartpole_batch)


def test_transitions_type_error():
    with pytest.raises(TypeError, match="transitions must be a cvxlspi.Transitions"):
        LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(np.zeros((3, 3)))


# ----------------------------------------------------------------------------- review fixes
def test_default_configuration_works_with_brm_double(lqr_batches):
    """The former defaults (wsqrt-lasso + cd) with the unbiased evaluation reach K* (oracle)."""
    gains = []
    for t in lqr_batches[:3]:
        m = LSPI(Quadratic(1, 1), evaluation="brm-double", regularizer="wsqrt-lasso").fit(t)
        assert m.converged_ and m.stop_reason_ == "policy-stable"
        gains.append(m.gain_[0, 0])
    # measured: 0.5349, 0.5346, 0.5379 (WL1 shrinkage is small with SPICE weights)
    assert abs(np.mean(gains) - K_STAR) < 5e-3, gains


def test_default_lstdq_wsqrt_lasso_error_is_actionable(lqr_batches):
    m = LSPI(Quadratic(1, 1), regularizer="wsqrt-lasso")  # the former default
    with pytest.raises(GreedyStepUndefined, match=r"weighted square-root LASSO.*LSTD-Q.*regularizer='none'.*"
                                                  r"evaluation='brm'.*ridge") as info:
        m.fit(lqr_batches[0])
    assert isinstance(info.value, ValueError)
    assert len(info.value.history) == 1 and info.value.history[0].iteration == 1
    assert not hasattr(m, "weights_")  # a failed fit does not look fitted
    with pytest.raises(NotFittedError):
        m.predict(np.zeros((1, 1)))


def test_failed_refit_clears_earlier_fit(lqr_batches):
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(lqr_batches[0])
    assert hasattr(m, "weights_")
    m.set_params(solver=_FlipSolver([0.0, -1.0, 0.5, 1.0], [0.0, -1.0, 0.5, 1.0]))  # a^2 weight > 0
    with pytest.raises(GreedyStepUndefined):
        m.fit(lqr_batches[0])
    for name in ("weights_", "history_", "converged_", "n_iter_", "gain_"):
        assert not hasattr(m, name), name


def test_greedy_step_undefined_is_raised_by_the_basis():
    """Defined in bases (where it originates), re-exported by greedy; GreedyPolicy.gain raises it too."""
    from cvxlspi import bases, greedy

    assert greedy.GreedyStepUndefined is bases.GreedyStepUndefined
    b = Quadratic(1, 1).fit(np.zeros((1, 1)), np.zeros((1, 1)))
    with pytest.raises(bases.GreedyStepUndefined, match="greedy step undefined"):
        b.greedy_gain([0.0, -1.0, 0.5, 1.0])
    with pytest.raises(GreedyStepUndefined):
        _ = GreedyPolicy(b, [0.0, -1.0, 0.5, 1.0]).gain


def test_chattering_at_a_near_tie_is_not_convergence():
    """Weights that change by 1e-9 but flip every action: a cycle, never 'converged' (weights-stable
    is not a criterion for discrete steps unless weight_tol is given)."""
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)
    w_a = [1, 0, 0, 1 + 1e-9, 0, 0.0]
    w_b = [1 + 1e-9, 0, 0, 1, 0, 0.0]
    with pytest.warns(ConvergenceWarning, match="cycle"):
        m = LSPI(basis, regularizer="none", solver=_FlipSolver(w_a, w_b), max_iter=10).fit(_toy_discrete_batch())
    assert not m.converged_ and m.cycle_detected_ and m.stop_reason_ == "cycle"
    assert all(r.changed == 1.0 for r in m.history_[1:])
    assert m.history_[-1].stop_reason == "cycle" and all(r.stop_reason is None for r in m.history_[:-1])
    # explicitly requested weight criterion: stops at iteration 2, recorded as such
    m2 = LSPI(basis, regularizer="none", solver=_FlipSolver(w_a, w_b), max_iter=10, weight_tol=1e-6).fit(
        _toy_discrete_batch())
    assert m2.stop_reason_ == "weights-stable" and m2.n_iter_ == 2 and m2.converged_


def test_stop_reasons(lqr_batches):
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", tol=1e-8, max_iter=20).fit(lqr_batches[0])
    assert m.stop_reason_ in ("policy-stable", "weights-stable") and m.converged_
    assert m.history_[-1].stop_reason == m.stop_reason_
    with pytest.warns(ConvergenceWarning):
        m1 = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", max_iter=1).fit(lqr_batches[0])
    assert m1.stop_reason_ == "max_iter" and m1.history_[-1].stop_reason == "max_iter"


def test_solver_failure_is_not_convergence():
    class Err(_FlipSolver):
        name = "err-test"

        def solve(self, problem, *, warm_start=None, **options):
            return solvers.Solution(w=np.zeros(problem.p), objective=np.nan, status="error", solver=self.name,
                                    iterations=0, gap=np.inf, solve_time=0.0)

    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)
    with pytest.warns(ConvergenceWarning, match="failed"):
        m = LSPI(basis, regularizer="none", solver=Err([0], [0]), max_iter=10).fit(_toy_discrete_batch())
    assert not m.converged_ and m.stop_reason_ == "solver-failure" and m.n_iter_ == 1
    # a policy-stable stop whose last solve hit the solver's iteration limit is not converged either
    w = [0, 0, 0, 1, 0, 0.0]
    with pytest.warns(ConvergenceWarning, match="converged_=False"):
        m2 = LSPI(basis, regularizer="none", solver=_FlipSolver(w, w, status="max_iter"), max_iter=10).fit(
            _toy_discrete_batch())
    assert m2.stop_reason_ == "policy-stable" and not m2.converged_


def test_random_policy0_draws_independent_actions_for_both_next_states():
    """brm-double with policy0='random': a'1 and a'2 come from one RandomPolicy stream (independent)."""
    n = 400
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (n, 1))
    t = Transitions(s, rng.integers(0, 2, n), -s[:, 0] ** 2, np.clip(s + 0.1, -1, 1), np.zeros(n, bool),
                    np.zeros(n, bool), next_states2=np.clip(s - 0.1, -1, 1))
    seen = []

    class Spy(_FlipSolver):
        name = "spy2-test"

        def solve(self, problem, *, warm_start=None, **options):
            seen.append(problem)
            return super().solve(problem)

    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m = LSPI(basis, evaluation="brm-double", regularizer="none", solver=Spy([0] * 6, [0] * 6),
                 policy0="random", seed=3, max_iter=1).fit(t)
    # rebuild the first evaluation with identical vs independent random actions: it must be the latter
    from cvxlspi.evaluation import build_problem

    pol = RandomPolicy(2, seed=3)
    a1, a2 = pol(t.next_states), pol(t.next_states2)
    assert np.mean(a1 != a2) > 0.3
    p_indep = build_problem(t, m.basis_, (a1, a2), 0.99, "brm-double")
    a_same = RandomPolicy(2, seed=3)(t.next_states)
    p_same = build_problem(t, m.basis_, (a_same, a_same), 0.99, "brm-double")
    np.testing.assert_allclose(seen[0].A.T @ seen[0].A, p_indep.A.T @ p_indep.A, atol=1e-12)
    assert not np.allclose(seen[0].A.T @ seen[0].A, p_same.A.T @ p_same.A, atol=1e-6)


def test_tol_type_errors_and_weight_tol_values(lqr_batches):
    for kw, exc in [(dict(tol="1e-6"), TypeError), (dict(tol=-1.0), ValueError), (dict(weight_tol="x"), TypeError),
                    (dict(weight_tol=-1.0), ValueError), (dict(evaluation=3), TypeError)]:
        with pytest.raises(exc, match=list(kw)[0]):
            LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form", **kw).fit(lqr_batches[0])


def test_save_is_strict_json_with_non_finite_values(lqr_batches, tmp_path):
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(lqr_batches[0])
    m.history_[0] = dataclasses.replace(m.history_[0], gap=float("nan"))  # weight_change is inf already
    path = tmp_path / "nan.json"
    m.save(path)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    m2 = LSPI.load(path)
    assert np.isinf(m2.history_[0].weight_change) and np.isnan(m2.history_[0].gap)
    assert m2.stop_reason_ == m.stop_reason_
    # non-finite weights are refused at load, naming the key, unless a solver failure stopped the fit
    m.weights_ = m.weights_ * np.nan
    m.save(path)
    with pytest.raises(ValueError, match=r"fitted: weights_ must be finite"):
        LSPI.load(path)


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["params"].update(evil=1), r"unknown parameter\(s\) \['evil'\]"),
    (lambda d: d["params"].pop("basis"), r"params lacks the required key 'basis'"),
    (lambda d: d["params"].update(basis={"type": "Laplace", "M": 3}), r"params.basis \(type 'Laplace'\) lacks the key 'bounds'"),
    (lambda d: d["params"].update(basis={"type": "__import__"}), r"unknown basis type"),
    (lambda d: d["fitted"].update(weights_=[1.0, 2.0]), r"weights_ must have length n_features=4"),
    (lambda d: d["fitted"].update(weights_=["x", 1, 2, 3]), r"weights_.*'x'"),
    (lambda d: d["fitted"].pop("history_"), r"fitted lacks the key\(s\) \['history_'\]"),
    (lambda d: d["fitted"]["history_"][0].pop("status"), r"fitted.history_\[0\] lacks the key\(s\) \['status'\]"),
    (lambda d: d["fitted"].update(stop_reason_="bored"), r"stop_reason_ must be one of"),
    (lambda d: d.update(params=[1]), r"'params' must be a dict"),
    (lambda d: d["fitted"]["history_"][0].update(iteration="x"), r"fitted.history_\[0\].iteration must be an int >= 1, got 'x'"),
    (lambda d: d["fitted"]["history_"][0].update(status=5), r"status must be a string, got 5"),
    (lambda d: d["fitted"]["history_"][0].update(status="bogus"), r"status must be one of \['optimal'"),
    (lambda d: d.update(fitted={}), r"fitted lacks the key"),
    (lambda d: d.update(fitted=0), r"'fitted' must be a dict or null, got int"),
    (lambda d: d.update(fitted=[]), r"'fitted' must be a dict or null, got list"),
    (lambda d: d["fitted"].update(history_=[], n_iter_=0), r"history_ must hold at least one record"),
    (lambda d: d["fitted"].update(weights_=["nan"] * 4), r"fitted: weights_ must be finite"),
    (lambda d: d["fitted"].update(basis_={"type": "Polynomial", "degree": 2, "state_dim": 1, "action_dim": 1,
                                          "constant": True}), r"fitted.basis_ is a Polynomial, but params.basis is a Quadratic"),
    (lambda d: d["fitted"]["history_"][0].update(stop_reason="bogus"), r"history_\[0\].stop_reason must be one of"),
    (lambda d: d["fitted"]["history_"][0].update(cycle="two"), r"cycle must be an int >= 1, got 'two'"),
    (lambda d: d["fitted"]["history_"][0].update(rows_updated="x"), r"rows_updated: expected a number"),
    (lambda d: d["fitted"]["history_"][0].update(rows_updated=2.0), r"rows_updated must be a number in \[0, 1\]"),
    (lambda d: d["fitted"]["history_"][0].update(gap=[1]), r"gap: expected a number"),
    (lambda d: d["fitted"]["history_"][0].update(weights=[1.0]), r"history_\[0\].weights must have length n_features=4"),
    (lambda d: d["fitted"]["history_"][0].update(iteration=7), r"history_\[0\].iteration must be 1"),
    (lambda d: d["fitted"].update(n_iter_=d["fitted"]["n_iter_"] + 1), r"n_iter_ must equal the number of history"),
    (lambda d: d["fitted"].update(stop_reason_="max_iter"), r"does not match the last history record"),
    (lambda d: (d["fitted"].update(stop_reason_="max_iter", converged_=True),
                d["fitted"]["history_"][-1].update(stop_reason="max_iter")), r"converged_ is true but"),
    (lambda d: d["params"].update(actions=[[1.0, 2.0], [3.0]]), r"saved model: params.actions"),
    (lambda d: d["fitted"].update(extra=1), r"fitted has unknown key\(s\) \['extra'\]"),
    (lambda d: d["fitted"]["history_"][0].update(note="x"), r"fitted.history_\[0\] has unknown key\(s\) \['note'\]"),
    (lambda d: d["fitted"].update(lam_search_={"lam": 1.0, "lams": [2.0], "scores": [0.0], "std_errors": [0.0],
                                               "n_iter": [1]}), r"lam_search_: lam=1.0 is not on the saved grid"),
    (lambda d: d["fitted"].update(lam_search_={"lam": 1.0, "lams": [1.0, 2.0], "scores": [0.0], "std_errors": [0.0],
                                               "n_iter": [1]}), r"lam_search_: lams, scores, std_errors and n_iter"),
])
def test_malformed_saved_models_raise_named_errors(lqr_batches, edit, match):
    m = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(lqr_batches[0])
    d = json.loads(json.dumps(m.to_dict()))
    assert LSPI.from_dict(d).n_iter_ == m.n_iter_
    edit(d)
    with pytest.raises(ValueError, match=match):
        LSPI.from_dict(d)


def test_loading_a_file_that_is_not_a_model_names_the_file(tmp_path):
    with pytest.raises(ValueError, match="must be a file, got the directory"):
        LSPI.load(tmp_path)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(ValueError, match=r"deep.json is not a saved cvxlspi.LSPI model"):
        LSPI.load(deep)
    digits = tmp_path / "digits.json"
    digits.write_text('{"format": "cvxlspi.LSPI", "version": ' + "9" * 5000 + "}")
    with pytest.raises(ValueError, match=r"digits.json is not a saved cvxlspi.LSPI model"):
        LSPI.load(digits)
    nested = tmp_path / "nested.json"
    x = 1
    for _ in range(40):
        x = [x]
    nested.write_text(json.dumps({"format": "cvxlspi.LSPI", "version": 1, "params": {"x": x}}))
    with pytest.raises(ValueError, match="nested deeper than 32 levels"):
        LSPI.load(nested)


def test_policy_evaluate_gamma_type_error():
    pol = RandomPolicy(2, seed=0)
    with pytest.raises(TypeError, match="gamma must be a real number, got str"):
        pol.evaluate("cvxlspi/CartPoleBalance-v0", n_episodes=1, gamma="0.9")
    with pytest.raises(ValueError, match="gamma must be a finite number in \\[0, 1\\], got 1.5"):
        pol.evaluate("cvxlspi/CartPoleBalance-v0", n_episodes=1, gamma=1.5)


@pytest.mark.parametrize("chunk_size", [None, 10])
def test_policy0_out_of_range_is_a_named_error(chunk_size):
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)
    with pytest.raises(ValueError, match=r"policy0 must be in \[0, 2\) \(n_actions=2\), got 7"):
        LSPI(basis, regularizer="none", solver="closed-form", chunk_size=chunk_size,
             policy0=lambda s: np.full(len(s), 7), max_iter=2).fit(_toy_discrete_batch())


def test_model_fitted_with_an_unregistered_solver_loads_and_predicts():
    """The solver is saved by name: loading must not need it registered (prediction needs no solver)."""
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2)

    class Fixed(_FlipSolver):
        name = "fixed-unregistered-test"

    w = [0, 0, 0, 1, 0, 0]
    t = _toy_discrete_batch()
    m = LSPI(basis, regularizer="none", solver=Fixed(w, w), max_iter=3).fit(t)
    assert "fixed-unregistered-test" not in solvers.available_solvers()
    loaded = LSPI.from_dict(json.loads(json.dumps(m.to_dict())))
    assert loaded.get_params()["solver"] == "fixed-unregistered-test"
    np.testing.assert_array_equal(loaded.predict(t.states), m.predict(t.states))
    with pytest.raises(ValueError, match="solver: solver must be one of"):  # refitting resolves the name
        loaded.fit(t)


def test_policy_accepts_a_single_gymnasium_observation():
    """policy()(obs) with obs of shape (state_dim,), state_dim > 1, gives one action (as env.step wants)."""
    rng = np.random.default_rng(3)
    n = 60
    s = rng.uniform(-1, 1, (n, 2))
    t = Transitions(s, rng.integers(0, 2, n), -s[:, 0] ** 2, np.clip(s + 0.1, -1, 1), np.zeros(n, bool),
                    np.zeros(n, bool))
    m = LSPI(ActionBlocks(Laplace(M=2), 2), regularizer="ridge", solver="closed-form", max_iter=3).fit(t)
    pol = m.policy()
    a = pol(s[0])
    assert isinstance(a, int) and a == int(m.predict(s[:1])[0])
    np.testing.assert_array_equal(pol(s), m.predict(s))  # a batch stays a batch


def test_stop_rule_keeps_signatures_not_the_batch_policies():
    """Cycle detection memory is O(max_iter), not O(max_iter · N): no BatchPolicy is retained."""
    import gc
    import weakref

    from cvxlspi.policy_iteration import BatchPolicy, StopRule

    n = 1000
    stop = StopRule(1e-6, None, "stop", True)
    a, b = np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)
    refs, old = [], BatchPolicy([a], indices=[a])
    for k, acts in enumerate([b, a, b], start=1):  # π1 = b, π2 = a, π3 = b: a 2-cycle at iteration 3
        new = BatchPolicy([acts.copy()], indices=[acts.copy()])
        change = stop(k, new, old, float("inf"))
        refs.append(weakref.ref(new))
        old = new
    del new, old
    gc.collect()
    assert all(r() is None for r in refs)
    assert change.cycle == 2 and change.reason == "cycle"


def test_chunk_size_auto_stays_in_memory_for_small_batches_and_chunks_beyond_the_limit(lqr_batches):
    t = lqr_batches[0]
    kw = dict(basis=Laplace(M=4), regularizer="ridge", lam=1e-6, solver="closed-form", max_iter=4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        mem = LSPI(**kw).fit(t)
        assert mem.chunk_size_ is None  # the default on a small batch
        # a limit below the in-memory estimate 5 · 8 · N · p: chunks of CHUNK_BYTES / (5 · 8 · p) rows
        import cvxlspi.policy_iteration as pi

        p = mem.n_features_
        tight = LSPI(**kw, memory_limit=5 * 8 * len(t) * p - 1).fit(t)
        assert tight.chunk_size_ == min(len(t), pi.CHUNK_BYTES // (5 * 8 * p))
        roomy = LSPI(**kw, memory_limit=5 * 8 * len(t) * p).fit(t)
        assert roomy.chunk_size_ is None
        small = LSPI(**kw, memory_limit=1.0).fit(t)
        explicit = LSPI(**kw, chunk_size=small.chunk_size_).fit(t)
    assert small.chunk_size_ == explicit.chunk_size_ >= 1
    np.testing.assert_array_equal(small.weights_, explicit.weights_)  # the same route
    np.testing.assert_allclose(small.weights_, mem.weights_, rtol=1e-6, atol=1e-9 * np.abs(mem.weights_).max())
    with pytest.raises(ValueError, match=r"lam='cv' needs the in-memory features.*memory_limit"):
        LSPI(**{**kw, "lam": "cv"}, memory_limit=1.0).fit(t)
    with pytest.raises(ValueError, match="memory_limit must be"):
        LSPI(**kw, memory_limit=0).fit(t)
    with pytest.raises(TypeError, match="chunk_size must be an int"):
        LSPI(**kw, chunk_size="big").fit(t)


def test_bad_lam_paths_and_option_names_are_named(lqr_batches):
    t = lqr_batches[0]
    with pytest.raises(ValueError, match=r"λ path \(lam\) must hold finite values >= 0, got lam\[0\] = nan"):
        LSPI(Laplace(M=3), regularizer="ridge", lam=[np.nan, 1.0]).fit(t)
    with pytest.raises(ValueError, match=r"got lam\[1\] = -1.0"):
        LSPI(Laplace(M=3), regularizer="ridge", lam=[1.0, -1.0]).fit(t)
    with pytest.raises(TypeError, match=r"solver_options must be a dict of option names \(str\)"):
        LSPI(Quadratic(1, 1), regularizer="none", solver_options={1: 2}).fit(t)


@pytest.mark.parametrize("basis", [ActionBlocks(Laplace(M=2), 2), ActionBlocks(GaussianRBF.uniform(4, [-1], [1], seed=0), 2)])
def test_predict_on_no_states_returns_no_actions(basis):
    m = LSPI(basis, regularizer="ridge", lam=1e-6, solver="closed-form", max_iter=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m.fit(_toy_discrete_batch())
    assert m.predict(np.zeros((0, 1))).shape == (0,)
