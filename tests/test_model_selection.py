"""Cross-validation of λ (cvxlspi.model_selection): folds by episode, the pick against brute force."""

import json
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

import solvers
from cvxlspi import LSPI, collect
from cvxlspi import model_selection as ms
from cvxlspi.bases import ActionBlocks, Laplace, Quadratic
from cvxlspi.envs.cartpole import CartPoleBalance
from cvxlspi.evaluation import EvaluationData
from cvxlspi.lqr import LQR


def _episodes(lengths):
    """End flags of consecutive episodes of the given lengths (last step terminated)."""
    term = np.zeros(sum(lengths), dtype=bool)
    term[np.cumsum(lengths) - 1] = True
    return term, np.zeros_like(term)


# ----------------------------------------------------------------------------- folds
def test_folds_never_split_an_episode():
    rng = np.random.default_rng(0)
    lengths = rng.integers(1, 30, size=37)
    term, trunc = _episodes(lengths)
    folds, split = ms.fold_ids(term, trunc, n_folds=5, seed=3)
    assert split == "episode"
    ep = np.repeat(np.arange(len(lengths)), lengths)
    for e in range(len(lengths)):
        assert np.unique(folds[ep == e]).size == 1
    # every fold gets episodes, balanced to within one
    per_fold = np.bincount([folds[ep == e][0] for e in range(len(lengths))], minlength=5)
    assert per_fold.max() - per_fold.min() <= 1


def test_truncation_also_ends_an_episode():
    term = np.array([0, 0, 0, 0, 0, 0], dtype=bool)
    trunc = np.array([0, 1, 0, 1, 0, 1], dtype=bool)
    assert ms.episode_ids(term, trunc).tolist() == [0, 0, 1, 1, 2, 2]


def test_folds_deterministic_under_seed():
    term, trunc = _episodes([5] * 20)
    a, _ = ms.fold_ids(term, trunc, 4, seed=7)
    b, _ = ms.fold_ids(term, trunc, 4, seed=7)
    c, _ = ms.fold_ids(term, trunc, 4, seed=8)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    d, _ = ms.fold_ids(term, trunc, 4, seed=None)  # round robin over episodes
    assert d[::5].tolist() == [0, 1, 2, 3] * 5


def test_more_folds_than_episodes_is_a_named_error():
    term, trunc = _episodes([10, 10, 10])
    with pytest.raises(ValueError, match=r"cv=5 folds need at least 5 episodes, got 3"):
        ms.fold_ids(term, trunc, 5)


def test_no_episode_boundaries_falls_back_to_transitions():
    term = np.zeros(50, dtype=bool)
    folds, split = ms.fold_ids(term, term, 5, seed=0)
    assert split == "transition" and np.bincount(folds).tolist() == [10] * 5


@pytest.mark.parametrize("bad, err", [(1, ValueError), (2.5, TypeError), (True, TypeError)])
def test_bad_fold_count(bad, err):
    term, trunc = _episodes([3] * 10)
    with pytest.raises(err, match="cv must be an int >= 2"):
        ms.fold_ids(term, trunc, bad)


# ----------------------------------------------------------------------------- the pick
def _synthetic(n_ep=40, ep_len=10, p=30, sigma=1.0, seed=0):
    """A BRM-style regression r = C w* + noise with many small coefficients (ridge helps)."""
    rng = np.random.default_rng(seed)
    n = n_ep * ep_len
    C = rng.standard_normal((n, p))
    w_star = 0.15 * rng.standard_normal(p)
    r = C @ w_star + sigma * rng.standard_normal(n)
    term, trunc = _episodes([ep_len] * n_ep)
    return C, r, term, trunc


def _brute_force(C, r, folds, lams, regularizer):
    """Independent route: every (fold, λ) solved from scratch by the Clarabel/closed-form reference."""
    err = np.zeros(len(lams))
    for f in np.unique(folds):
        tr, te = folds != f, folds == f
        n = tr.sum()
        A, b = C[tr] / np.sqrt(n), r[tr] / np.sqrt(n)
        for k, lam in enumerate(lams):
            if regularizer == "ridge":
                w = solvers.solve(solvers.Ridge(A, b, lam=lam), solver="closed-form").w
            else:
                cls = solvers.Lasso if regularizer == "lasso" else solvers.SqrtLasso
                w = solvers.solve(cls(A, b, lam=lam), solver="clarabel").w
            err[k] += np.mean((r[te] - C[te] @ w) ** 2)
    return err / len(np.unique(folds))


@pytest.mark.parametrize("regularizer", ["ridge", "lasso", "sqrt-lasso"])
def test_cv_picks_the_brute_force_lambda(regularizer):
    C, r, term, trunc = _synthetic()
    folds, split = ms.fold_ids(term, trunc, 5, seed=0)
    A, b = C / np.sqrt(len(r)), r / np.sqrt(len(r))
    lams = ms.lambda_path(A, b, regularizer, n_lams=12, ratio=1e-3 if regularizer != "ridge" else 1e-4)
    res = ms.cross_validate(C, C, r, folds, evaluation="brm", regularizer=regularizer, lams=lams,
                            criterion="bellman", solver="cd", solver_options={"tol": 1e-12})
    ref = _brute_force(C, r, folds, lams, regularizer)
    best = int(np.argmin(ref))
    assert 0 < best < len(lams) - 1, "the construction must have an interior optimum"
    assert res.lam == pytest.approx(lams[best], rel=1e-12)
    np.testing.assert_allclose(res.errors, ref, rtol=1e-6)
    assert res.split == "episode" and res.n_folds == 5 and res.criterion == "bellman"


def test_ridge_cv_matches_the_ridge_oracle_by_construction():
    """Orthogonal design, equal coefficients: the prediction-optimal ridge is λ* = σ²p/‖w*‖² (per sample)."""
    rng = np.random.default_rng(1)
    n, p, sigma = 4000, 8, 1.0
    C = rng.standard_normal((n, p))
    w_star = np.full(p, 0.1)
    r = C @ w_star + sigma * rng.standard_normal(n)
    term, trunc = _episodes([20] * (n // 20))
    folds, _ = ms.fold_ids(term, trunc, 10, seed=0)
    lam_star = sigma**2 * p / (w_star @ w_star) / (0.9 * n)  # in the per-sample scale of a training fold
    lams = lam_star * np.logspace(2, -2, 41)
    res = ms.cross_validate(C, C, r, folds, evaluation="brm", regularizer="ridge", lams=lams)
    assert res.lam == pytest.approx(lam_star, rel=1.6)  # within a factor ~2.5 of the oracle (noisy CV)
    np.testing.assert_allclose(res.errors, _brute_force(C, r, folds, lams, "ridge"), rtol=1e-8)


def test_sum_scale_converts_lambda():
    C, r, term, trunc = _synthetic(seed=2)
    folds, _ = ms.fold_ids(term, trunc, 5)
    mean = ms.cross_validate(C, C, r, folds, evaluation="brm", regularizer="ridge")
    summ = ms.cross_validate(C, C, r, folds, evaluation="brm", regularizer="ridge", scale="sum")
    assert summ.lam == pytest.approx(mean.lam * len(r))
    np.testing.assert_allclose(summ.errors, mean.errors)


def test_named_errors():
    C, r, term, trunc = _synthetic()
    folds, _ = ms.fold_ids(term, trunc, 5)
    with pytest.raises(ValueError, match=r"lam='cv' needs a regularizer with a λ.*got 'wsqrt-lasso'"):
        ms.cross_validate(C, C, r, folds, regularizer="wsqrt-lasso")
    with pytest.raises(ValueError, match=r"criterion must be one of"):
        ms.cross_validate(C, C, r, folds, regularizer="ridge", criterion="aic")
    with pytest.raises(ValueError, match="brm-double"):
        ms.cross_validate(C, C, r, folds, evaluation="brm-double", regularizer="ridge")
    with pytest.raises(ValueError, match="at least 2 values"):
        ms.check_lams([0.1])
    with pytest.raises(ValueError, match="'cv'"):
        ms.check_lams("auto")


# ----------------------------------------------------------------------------- through LSPI


@pytest.fixture(scope="module")
def cartpole():
    return collect(CartPoleBalance(), n_episodes=40, seed=31337)


@pytest.mark.parametrize("seed", [4, 11])
def test_defaults_reach_the_optimal_gain_on_the_lqr(seed):
    """LSPI(basis, gamma) with nothing else (ridge, lam="auto", closed form) reaches K* (python-control DARE)."""
    t = collect("cvxlspi/LQR-v0", n_steps=2000, seed=seed)
    m = LSPI(Quadratic(1, 1), gamma=0.99).fit(t)
    K_star = LQR.thesis_1d().optimal_gain()
    assert abs(m.gain_[0, 0] - K_star[0, 0]) < 5e-3
    assert m.converged_ and m.solutions_[0].solver == "closed-form"
    assert m.lam_search_.lam in m.lam_search_.lams
    assert all(r.lam == m.lam_search_.lam for r in m.history_)
    fixed = LSPI(Quadratic(1, 1), gamma=0.99, lam=None).fit(t)  # the former default: λ = 1e-6 per sample
    assert abs(fixed.gain_[0, 0] - K_star[0, 0]) < 5e-3
    assert all(r.lam == ms.DEFAULT_RIDGE_LAM for r in fixed.history_)


@pytest.mark.parametrize("seed", [4, 11])
def test_cv_reaches_the_optimal_gain_on_the_lqr(seed):
    """lam="cv" on one trajectory (no episode boundaries): the folds split transitions and say so.

    Seed 4 is where the held-out squared TD error over-regularizes (|ΔK| = 0.015); the
    default criterion of LSTD-Q (projected Bellman error of the fold) does not.
    """
    t = collect("cvxlspi/LQR-v0", n_steps=2000, seed=seed)
    with pytest.warns(UserWarning, match="no episode boundaries"):
        m = LSPI(Quadratic(1, 1), gamma=0.99, lam="cv").fit(t)
    assert m.cv_split_ == "transition"
    assert abs(m.gain_[0, 0] - LQR.thesis_1d().optimal_gain()[0, 0]) < 5e-3


def test_cv_in_lspi_is_by_episode_recorded_and_deterministic(cartpole):
    kw = dict(gamma=0.95, max_iter=4, seed=3, lam="cv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        a = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), **kw).fit(cartpole)
        b = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), **kw).fit(cartpole)
        c = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), regularizer="ridge", **kw).fit(cartpole)
    assert a.cv_split_ == "episode" and len(a.cv_results_) == len(a.history_)
    lams = [r.lam for r in a.history_]
    assert lams == [r.lam for r in b.history_] == [r.lam for r in c.history_]
    np.testing.assert_array_equal(a.weights_, b.weights_)
    for r, res in zip(a.history_, a.cv_results_):
        assert r.lam == res.lam == res.lams[res.index]


def test_explicit_lambda_path_in_lspi(cartpole):
    path = [1e-2, 1e-4, 1e-6]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        m = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), gamma=0.95, lam=path, max_iter=3, cv=3).fit(cartpole)
    assert all(r.lam in path for r in m.history_)
    assert LSPI.from_dict(m.to_dict()).get_params()["lam"] == path


def test_more_folds_than_episodes_in_lspi(cartpole):
    few = cartpole[: int(np.flatnonzero(cartpole.terminated | cartpole.truncated)[2]) + 1]  # 3 episodes
    with pytest.raises(ValueError, match=r"cv=5 folds need at least 5 episodes, got 3"):
        LSPI(ActionBlocks(Laplace(3, action_dim=0), 2), gamma=0.95, lam="cv").fit(few)


# ----------------------------------------------------------------------------- iterate selection
def test_select_rules_on_a_cycle():
    W = [np.full(2, float(k)) for k in range(1, 7)]
    res = [5.0, 4.0, 1.0, 3.0, 2.0, 6.0]
    w, it, _ = ms.select_iterate("last", W, res, "cycle", 2)
    assert it == 6 and np.array_equal(w, W[-1])
    w, it, note = ms.select_iterate("average", W, res, "cycle", 2)
    assert it is None and np.allclose(w, 5.5) and "5..6" in note
    w, it, _ = ms.select_iterate("average", W, res, "max_iter", None)  # last half
    assert np.allclose(w, 5.0)
    w, it, _ = ms.select_iterate("best-residual", W, res, "max_iter", None)
    assert it == 3 and np.array_equal(w, W[2])
    w, it, _ = ms.select_iterate("best-residual", W, res, "policy-stable", None)  # converged: the last
    assert it == 6


def test_bellman_optimality_residual_is_zero_at_a_fixed_point(cartpole):
    """At an unregularized LSTD-Q fixed point whose greedy policy is the evaluated one, ρ = 0."""
    from cvxlspi.evaluation import EvaluationData

    basis = ActionBlocks(Laplace(3, action_dim=0), 2).fit(cartpole.states, cartpole.actions)
    data = EvaluationData(cartpole, basis, 0.95)
    rho = ms.BellmanOptimalityResidual(data)
    acts = np.zeros(len(cartpole), dtype=np.int64)
    A = data.Phi.T @ (data.Phi - 0.95 * data.next_features(acts)) / len(cartpole)
    w = np.linalg.solve(A, data.Phi.T @ data.rewards / len(cartpole))
    assert rho(w, acts) < 1e-10 * np.linalg.norm(data.rewards)
    assert rho(w, 1 - acts) > 1e-6  # another policy's residual is not


def test_select_best_residual_through_lspi(cartpole):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        m = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), gamma=0.95, lam=1e-6, max_iter=3,
                 select="best-residual").fit(cartpole)
        last = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), gamma=0.95, lam=1e-6, max_iter=3).fit(cartpole)
    assert m.stop_reason_ == "max_iter" and 1 <= m.selected_iteration_ <= 3
    np.testing.assert_array_equal(m.weights_, m.history_[m.selected_iteration_ - 1].weights)
    assert last.selected_iteration_ == 3


def test_default_ridge_lambda_is_per_sample_under_both_scales(cartpole):
    """scale='sum' multiplies A, b by N (LSTD-Q): the default λ is converted so the solution is the same."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        mean = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), gamma=0.95, max_iter=2, lam=None).fit(cartpole)
        summ = LSPI(ActionBlocks(Laplace(4, action_dim=0), 2), gamma=0.95, max_iter=2, lam=None,
                    scale="sum").fit(cartpole)
    n = len(cartpole)
    assert mean.history_[0].lam == ms.DEFAULT_RIDGE_LAM
    assert summ.history_[0].lam == pytest.approx(ms.DEFAULT_RIDGE_LAM * n * n)
    np.testing.assert_allclose(summ.weights_, mean.weights_, rtol=1e-6, atol=1e-9)


# ----------------------------------------------------------------------------- lam="auto"
def _lqr_batch(n, seed):
    m, rng = LQR.thesis_1d(), np.random.default_rng(seed)
    s = rng.standard_normal((n, 1)) * 2
    a = rng.standard_normal((n, 1))
    return m, SimpleNamespace(states=s, actions=a, rewards=m.reward(s, a), next_states=m.sample(s, a, rng))


def test_batch_model_scores_lqr_policies_by_their_exact_value():
    """Linear dynamics: the model return of a = -Ks matches the exact value (discounted Lyapunov equation of
    the LQR oracle) averaged over the start states, and ranks the gains as the exact values do."""
    m, t = _lqr_batch(4000, 0)
    data = EvaluationData(t, Quadratic(1, 1).fit(t.states, t.actions), m.gamma)
    model = ms.BatchModel(data, max_starts=2000, horizon=1500)
    gains = (0.3, float(m.optimal_gain()[0, 0]), 0.8)
    scores = [model.score(lambda S, K=K: -K * S) for K in gains]
    exact = [float(np.mean(m.policy_value(np.array([[K]]))(model.starts))) for K in gains]
    np.testing.assert_allclose(scores, exact, rtol=0.02)
    assert int(np.argmax(scores)) == 1 == int(np.argmax(exact))


def test_batch_model_learns_termination_and_counts_the_terminal_reward():
    """s' = s + 1, reward 1, episodes 0 → 6 terminated on leaving [0, 5]: from s = 0 the model collects
    exactly 6 rewards, Σ_{t<6} γ^t (no noise: the dynamics are exact)."""
    n_ep, gamma = 30, 0.9
    s = np.tile(np.arange(6.0), n_ep)[:, None]
    term = np.tile(np.arange(6) == 5, n_ep)
    t = SimpleNamespace(states=s, actions=np.zeros((s.shape[0], 1)), rewards=np.ones(s.shape[0]),
                        next_states=s + 1.0, terminated=term, truncated=np.zeros_like(term))
    data = EvaluationData(t, Quadratic(1, 1).fit(s, np.zeros_like(s)), gamma)
    model = ms.BatchModel(data)
    np.testing.assert_allclose(model.starts, 0.0)
    assert model.score(lambda S: np.zeros_like(S)) == pytest.approx(sum(gamma**k for k in range(6)), rel=1e-10)


def test_batch_model_chunked_equals_in_memory():
    m, t = _lqr_batch(1000, 1)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    a = ms.BatchModel(EvaluationData(t, basis, m.gamma), seed=3)
    b = ms.BatchModel(EvaluationData(t, basis, m.gamma, chunk_size=77), seed=3)
    np.testing.assert_allclose(b.B, a.B, rtol=1e-9, atol=1e-12)
    assert b.score(lambda S: -0.5 * S) == pytest.approx(a.score(lambda S: -0.5 * S), rel=1e-9)


def test_auto_keeps_the_run_whose_policy_scores_best(cartpole):
    """lam="auto": each score is the BatchModel return of a separate fixed-λ fit's policy; the kept run is
    the best one, identical to fitting that λ directly; deterministic. (select="last": each run's
    policy is its last iterate, as the search scores it.)"""
    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    kw = dict(gamma=0.95, max_iter=4, select="last")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = LSPI(basis, **kw).fit(cartpole)
        again = LSPI(basis, **kw).fit(cartpole)
        search = m.lam_search_
        np.testing.assert_allclose(search.lams, np.array(ms.AUTO_RIDGE_LAMS[::-1]))
        for lam, score in zip(search.lams, search.scores):
            fixed = LSPI(basis, lam=float(lam), **kw).fit(cartpole)
            data = EvaluationData(cartpole, fixed.basis_, 0.95)
            assert ms.BatchModel(data).score(fixed.predict) == pytest.approx(score, rel=1e-12, abs=1e-15)
            if lam == search.lam:
                np.testing.assert_array_equal(m.weights_, fixed.weights_)
    # the kept run is statistically tied with the best (one paired standard error) and, of the tied runs,
    # the one nearest the default λ = 1e-6 on the grid
    tied = np.flatnonzero(search.scores.max() - search.scores <= search.std_errors)
    ref = list(search.lams).index(ms.DEFAULT_RIDGE_LAM)
    assert search.index in tied and search.index == min(tied, key=lambda j: (abs(j - ref), j))
    np.testing.assert_array_equal(again.weights_, m.weights_)
    assert again.lam_search_.lam == search.lam


def test_auto_under_scale_sum_chooses_the_same_per_sample_lambda(cartpole):
    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mean = LSPI(basis, gamma=0.95, max_iter=3).fit(cartpole)
        summ = LSPI(basis, gamma=0.95, max_iter=3, scale="sum").fit(cartpole)
    n = len(cartpole)
    np.testing.assert_allclose(summ.lam_search_.lams, mean.lam_search_.lams * n * n)
    assert summ.lam_search_.index == mean.lam_search_.index
    np.testing.assert_allclose(summ.weights_, mean.weights_, rtol=1e-6, atol=1e-9)


def test_auto_does_nothing_without_a_lambda_and_names_bad_values(cartpole):
    basis = ActionBlocks(Laplace(3, action_dim=0), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = LSPI(basis, gamma=0.95, regularizer="none", max_iter=2).fit(cartpole)  # lam="auto" by default
    assert m.lam_search_ is None and all(r.lam is None for r in m.history_)
    with pytest.raises(ValueError, match="'auto'"):
        LSPI(basis, lam="automatic").fit(cartpole)
    with pytest.raises(ValueError, match="regularizer"):
        LSPI(basis, regularizer="ridge2").fit(cartpole)


def test_auto_search_is_saved_and_checked_on_load(cartpole, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = LSPI(ActionBlocks(Laplace(3, action_dim=0), 2), gamma=0.95, max_iter=2).fit(cartpole)
    path = tmp_path / "m.json"
    m.save(path)
    back = LSPI.load(path)
    assert back.lam_search_.lam == m.lam_search_.lam
    np.testing.assert_array_equal(back.lam_search_.scores, m.lam_search_.scores)
    d = json.loads(path.read_text())
    d["fitted"]["lam_search_"]["lam"] = 0.5
    with pytest.raises(ValueError, match="lam_search_: lam=0.5 is not on the saved grid"):
        LSPI.from_dict(d)
    del d["fitted"]["lam_search_"]  # a model saved before lam="auto" loads without it
    assert LSPI.from_dict(d).lam_search_ is None


def test_choose_lambda_keeps_the_tied_run_nearest_the_reference():
    """Hand-made returns over 4 starts. Run 3 has the best mean; run 1 differs from it by 0.01 ± 0.1 per
    start (tied: standard error √(0.04/3)/2 ≈ 0.0577), run 2 by exactly 0.01 everywhere (not tied: zero
    error), run 0 by 5 (not tied), run 4 failed."""
    base = np.array([1.0, 2.0, 3.0, 4.0])
    noise = np.array([0.1, -0.1, 0.1, -0.1])
    returns = [base - 5.0, base - noise, base, base + 0.01, None]
    se = ms.paired_std_errors(returns)
    np.testing.assert_allclose(se[:4], [0.0, np.sqrt(0.04 / 3) / 2, 0.0, 0.0], atol=1e-12)
    assert se[4] == np.inf
    assert ms.choose_lambda(returns, reference=0) == 1  # tied: 1 and 3; nearest position 0 is 1
    assert ms.choose_lambda(returns, reference=4) == 3
    assert ms.choose_lambda(returns, reference=2) == 1  # equally near: the earlier position
    assert ms.choose_lambda([base - 5.0, base], reference=0) == 1  # a clear winner wins whatever the reference


def test_select_model_return_keeps_the_iterate_the_batch_model_prefers(cartpole):
    """A run stopped by max_iter: the returned weights are those of the iterate chosen from each iterate's
    BatchModel returns, recomputed here from history_ (ties: the latest iterate)."""
    from cvxlspi.greedy import GreedyStep

    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = LSPI(basis, gamma=0.95, lam=1e-6, max_iter=6, select="model-return").fit(cartpole)
    assert m.stop_reason_ == "max_iter" and m.selected_iteration_ < m.n_iter_  # not simply the last one
    model = ms.BatchModel(EvaluationData(cartpole, m.basis_, 0.95))
    step = GreedyStep(m.basis_)
    returns = [model.returns(lambda S, w=r.weights: step(w, S)) for r in m.history_]
    j = ms.choose_lambda(returns, reference=len(returns) - 1)
    assert m.selected_iteration_ == j + 1
    np.testing.assert_array_equal(m.weights_, m.history_[j].weights)


def test_select_auto_is_model_return_for_a_batch_in_memory(cartpole):
    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    kw = dict(gamma=0.95, lam=1e-6, max_iter=6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        auto = LSPI(basis, **kw).fit(cartpole)
        mr = LSPI(basis, select="model-return", **kw).fit(cartpole)
        last = LSPI(basis, select="last", **kw).fit(cartpole)
    assert auto.select == "auto" and auto.selected_iteration_ == mr.selected_iteration_ < auto.n_iter_
    np.testing.assert_array_equal(auto.weights_, mr.weights_)
    assert not np.array_equal(auto.weights_, last.weights_)  # the rule matters on this run


def test_cross_validation_cache_gives_the_same_result(cartpole):
    """The per-fit cache of held-out projections changes nothing: two steps with and without it agree exactly."""
    basis = ActionBlocks(Laplace(4, action_dim=0), 2).fit(cartpole.states, cartpole.actions)
    data = EvaluationData(cartpole, basis, 0.95)
    folds, _ = ms.fold_ids(cartpole.terminated, cartpole.truncated, 5, seed=0)
    cache = {}
    for acts in (np.zeros(len(cartpole), dtype=np.int64), np.ones(len(cartpole), dtype=np.int64)):
        C = data.Phi - 0.95 * data.next_features(acts)
        kw = dict(evaluation="lstdq", regularizer="ridge", criterion="projected-bellman")
        a = ms.cross_validate(data.Phi, C, data.rewards, folds, **kw)
        b = ms.cross_validate(data.Phi, C, data.rewards, folds, cache=cache, **kw)
        np.testing.assert_array_equal(a.errors, b.errors)
        assert a.lam == b.lam
    assert sorted(cache) == [0, 1, 2, 3, 4]


def test_auto_raises_the_greedy_error_when_every_lambda_fails():
    """Reward +a²: Q is convex in the action for every λ of the grid, so no run has a greedy step; lam="auto"
    raises GreedyStepUndefined as a fixed λ does (not an error of its own search)."""
    from cvxlspi.greedy import GreedyStepUndefined

    rng = np.random.default_rng(0)
    s, a = rng.standard_normal((500, 1)), rng.standard_normal((500, 1))
    t = SimpleNamespace(states=s, actions=a, rewards=(a**2).ravel(), next_states=0.9 * s + a)
    with pytest.raises(GreedyStepUndefined, match="greedy step undefined"):
        LSPI(Quadratic(1, 1), lam=1e-6).fit(t)
    with pytest.raises(GreedyStepUndefined, match="greedy step undefined"):
        LSPI(Quadratic(1, 1)).fit(t)


def test_batch_model_chunked_equals_in_memory_on_a_rank_deficient_design(cartpole):
    """More features than the design's rank (Laplace M=12 on both actions): the chunked model is the
    same minimum-norm least-squares fit as the in-memory one (a Gram pseudo-inverse would truncate at
    the square root of the tolerance and fit another model), so both score every policy alike."""
    basis = ActionBlocks(Laplace(12), 2).fit(np.vstack([cartpole.states, cartpole.next_states]))
    a = ms.BatchModel(EvaluationData(cartpole, basis, 0.95), seed=3)
    b = ms.BatchModel(EvaluationData(cartpole, basis, 0.95, chunk_size=97), seed=3)
    psi = a._design(cartpole.states, cartpole.actions)
    assert np.linalg.matrix_rank(psi) < psi.shape[1]
    np.testing.assert_allclose(psi @ b.B, psi @ a.B, rtol=0, atol=1e-8 * np.abs(psi @ a.B).max())
    np.testing.assert_allclose(b.B, a.B, rtol=0, atol=1e-6 * np.abs(a.B).max())
    policy = lambda S: (S[:, 0] + 0.3 * S[:, 1] > 0).astype(np.int64)  # noqa: E731
    assert b.score(policy) == pytest.approx(a.score(policy), rel=1e-9)


def test_rollouts_side_by_side_equal_each_policy_rolled_out_alone(cartpole):
    """returns_many runs K policies in lock step (some of them ending early): each row is that policy's
    own returns; greedy_returns, which shares the state factor, gives the same numbers."""
    from cvxlspi.greedy import GreedyStep

    basis = ActionBlocks(Laplace(4), 2).fit(np.vstack([cartpole.states, cartpole.next_states]))
    model = ms.BatchModel(EvaluationData(cartpole, basis, 0.95), seed=5)
    rng = np.random.default_rng(0)
    weights = [rng.standard_normal(basis.n_features) for _ in range(3)]
    step = GreedyStep(basis)
    policies = [lambda S, w=w: step(w, S) for w in weights] + [lambda S: np.zeros(len(S), dtype=np.int64)]
    alone = np.array([model.returns(p) for p in policies])
    assert len({float(r.mean()) for r in alone}) == 4  # four different policies
    np.testing.assert_allclose(model.returns_many(policies), alone, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.greedy_returns(step, weights), alone[:3], rtol=1e-12, atol=1e-12)


def test_greedy_returns_of_a_continuous_grid_step_match_the_policies():
    """A grid step on a separable continuous basis: greedy_returns (state factor × action factor) equals
    the rollouts of the policies themselves (the basis' own features) to round-off."""
    from cvxlspi.bases import GaussianRBF
    from cvxlspi.greedy import GreedyStep

    m, t = _lqr_batch(1000, 2)
    basis = GaussianRBF.uniform(30, low=[-6, -3], high=[6, 3], seed=0)
    basis.fit(t.states, t.actions)
    model = ms.BatchModel(EvaluationData(t, basis, m.gamma), seed=1)
    step = GreedyStep(basis, actions=np.linspace(-3, 3, 41)[:, None])
    assert step.method == "grid" and step.reads_state_factor
    rng = np.random.default_rng(1)
    weights = [rng.standard_normal(basis.n_features) for _ in range(2)]
    alone = np.array([model.returns(lambda S, w=w: step(w, S)) for w in weights])
    np.testing.assert_allclose(model.greedy_returns(step, weights), alone, rtol=1e-9)


def test_select_joint_keeps_the_best_lambda_and_iterate_pair(cartpole):
    """select="joint": every iterate of every λ run is scored (recomputed here from separate fixed-λ fits,
    one policy rolled out at a time); of the pairs within one paired standard error of the best, the
    λ nearest the default λ, then its latest iterate, is returned."""
    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    kw = dict(gamma=0.95, max_iter=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = LSPI(basis, select="joint", **kw).fit(cartpole)
        lams = m.lam_search_.lams
        fits = [LSPI(basis, lam=float(lam), select="last", **kw).fit(cartpole) for lam in lams]
    model = ms.BatchModel(EvaluationData(cartpole, fits[0].basis_, 0.95))
    pairs = [(j, k) for j, f in enumerate(fits) for k in range(f.n_iter_)]
    step = fits[0]._step_
    returns = [model.returns(lambda S, w=fits[j].history_[k].weights: step(w, S)) for j, k in pairs]
    means, se = np.array([r.mean() for r in returns]), ms.paired_std_errors(returns)
    ref = list(lams).index(ms.DEFAULT_RIDGE_LAM)
    tied = [i for i in range(len(pairs)) if means.max() - means[i] <= se[i]]
    j, k = pairs[min(tied, key=lambda i: (abs(pairs[i][0] - ref), -pairs[i][1], i))]
    assert (m.lam_search_.lam, m.selected_iteration_) == (lams[j], k + 1)
    np.testing.assert_array_equal(m.weights_, fits[j].history_[k].weights)
    assert len({f.n_iter_ for f in fits}) >= 1 and len(pairs) > len(fits)  # more than one iterate per run


def test_select_joint_without_a_search_is_model_return(cartpole):
    basis = ActionBlocks(Laplace(4, action_dim=0), 2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = LSPI(basis, gamma=0.95, lam=1e-6, max_iter=6, select="joint").fit(cartpole)
        b = LSPI(basis, gamma=0.95, lam=1e-6, max_iter=6, select="model-return").fit(cartpole)
    assert a.selected_iteration_ == b.selected_iteration_
    np.testing.assert_array_equal(a.weights_, b.weights_)
