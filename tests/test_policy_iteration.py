"""LSPI / BRPI estimator: statistical checks against the exact LQR oracle, solver agreement,
CartPole smoke test, convergence/cycle reporting, persistence and named errors.

Expected values come from :class:`cvxlspi.lqr.LQR` (python-control) and the ERRATA's
reference values, never from the code under test.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

import solvers
from cvxlspi.bases import ActionBlocks, GaussianRBF, Laplace, Quadratic
from cvxlspi.envs.lqr_env import LQREnv
from cvxlspi.greedy import GreedyStepUndefined
from cvxlspi.lqr import LQR
from cvxlspi.policies import GreedyPolicy, LinearPolicy, RandomPolicy
from cvxlspi.policy_iteration import LSPI, ConvergenceWarning, NotFittedError
from cvxlspi.transitions import Transitions, collect

K_STAR = 0.5351587706  # ERRATA reference values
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
    # ERRATA 24: data means 0.7491/0.5511/0.5349/0.5348 track exact PI to within ~1e-3
    for k in range(4):
        assert abs(mean[k] - exact[k + 1]) < 4 * se[k] + 1.5e-3, (k, mean[k], exact[k + 1], se[k])
    # by iteration 3-4 every data set is within 5e-3 of K* (sd ~ 0.002)
    assert np.all(np.abs(G[:, 3] - K_STAR) < 5e-3 + 2e-3), G[:, 3]
    assert abs(np.median(G[:, 3]) - K_STAR) < 5e-3


def test_brpi_converges_to_its_biased_limit(lqr_batches):
    G = _gains(lqr_batches, evaluation="brm")[:, -1]
    se = G.std(ddof=1) / np.sqrt(N_SETS)
    assert abs(G.mean() - BRPI_LIMIT) < 4 * se + 2e-3, (G.mean(), se)
    assert G.mean() - K_STAR > 0.008  # the +2.2 % bias of ERRATA 5 / 24 is visible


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


def test_lspi_with_general_basis_on_lqr_grid_greedy(lqr1, lqr_batches):
    """Laplace basis (M=5, 26 features) with the thesis' 201-point action grid."""
    t = lqr_batches[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        m = LSPI(Laplace(M=5), regularizer="wsqrt-lasso", solver="cd", max_iter=15).fit(t)
    s = np.linspace(-2, 2, 41)[:, None]
    a = m.predict(s)
    assert a.shape == (41, 1)
    assert np.all(np.isin(a, np.linspace(-3, 3, 201)))
    # the learned policy is near a = -K* s on the well-sampled range (grid step 0.03)
    assert np.max(np.abs(a[:, 0] + K_STAR * s[:, 0])) < 0.3


# ----------------------------------------------------------------------------- n-D LQR
def test_lspi_dean_3d_small_cost_gap():
    m = LQR.dean_3d()
    rng = np.random.default_rng(7)
    N = 5000
    s = 2 * rng.standard_normal((N, 3))
    a = 2 * rng.standard_normal((N, 3))
    t = Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(N, bool), np.zeros(N, bool))
    K0 = 0.5 * np.eye(3)  # K = 0 has infinite value here (open loop unstable, ERRATA 22)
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
     [("none", None), ("ridge", 1e-2), ("lasso", 1e-2), ("sqrt-lasso", 1e-2), ("wsqrt-lasso", None)]
     # LSTD-Q + SPICE weights on the 4 x 4 system shrinks the a^2 weight to 0 (greedy undefined)
     if not (e == "lstdq" and r == "wsqrt-lasso")],
)
def test_every_solver_gives_clarabels_policy_quadratic(lqr_batches, regularizer, lam, evaluation):
    t = lqr_batches[2]
    kw = dict(evaluation=evaluation, regularizer=regularizer, lam=lam, max_iter=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        ref = LSPI(Quadratic(1, 1), solver="clarabel", **kw).fit(t)
        probe = ref.solutions_[0]
        from cvxlspi.evaluation import make_problem  # noqa: F401  (kind of the problems)
        kind_problem = {"none": solvers.LeastSquares, "ridge": solvers.Ridge, "lasso": solvers.Lasso,
                        "sqrt-lasso": solvers.SqrtLasso, "wsqrt-lasso": solvers.WeightedSqrtLasso}[regularizer]
        able = [s for s in solvers.available_solvers() if s != "clarabel"
                and solvers.get_solver(s).supports(kind_problem(np.eye(2), np.ones(2), **({} if lam is None else {"lam": lam})))]
        assert able, "at least one other solver supports every kind"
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
    grid = np.linspace(-3, 3, 201)[:, None]
    Q = ref.basis_.q_grid(ref.weights_, s, grid)
    a_cd = cd.predict(s)
    j_cd = np.rint((a_cd[:, 0] + 3) / 0.03).astype(int)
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

    def __init__(self, w_a, w_b):
        self.ws = [np.asarray(w_a, float), np.asarray(w_b, float), np.asarray(w_b, float) * 1.0]
        self.calls = 0

    def supports(self, problem):
        return True

    def solve(self, problem, *, warm_start=None, **options):
        # pattern a, b, a, b, ... (the policy after b equals the policy after the first a)
        w = self.ws[self.calls % 2]
        self.calls += 1
        return solvers.Solution(w=w.copy(), objective=0.0, status="optimal", solver=self.name, iterations=1,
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
        (dict(regularizer="ridge", solver="closed-form"), ValueError, r"lam is required for regularizer='ridge'"),
        (dict(regularizer="lasso"), ValueError, r"lam is required for regularizer='lasso'"),
        (dict(regularizer="sqrt-lasso"), ValueError, r"lam is required for regularizer='sqrt-lasso'"),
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
        LSPI(ActionBlocks(Laplace(M=3), 2), evaluation="brm-double").fit(cartpole_batch)


def test_transitions_type_error():
    with pytest.raises(TypeError, match="transitions must be a cvxlspi.Transitions"):
        LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(np.zeros((3, 3)))
