"""Policy-evaluation builders: formulas by hand, population limits vs the LQR oracle,
the exact double-sampling identity, terminal handling, scaling and named errors."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import solvers
from cvxlspi.bases import ActionBlocks, Laplace, Polynomial, Quadratic
from cvxlspi.evaluation import EvaluationData, build_linear_system, build_problem, make_problem
from cvxlspi.lqr import LQR
from cvxlspi.policies import LinearPolicy
from cvxlspi.transitions import Transitions

GAMMA = 0.99


def _iid_lqr_batch(n, seed, double=False, model=None):
    """i.i.d. (s, a) with s ~ N(0, 2^2), a ~ N(0, 1) and s' from the model (optionally twice)."""
    m = LQR.thesis_1d() if model is None else model
    rng = np.random.default_rng(seed)
    s = 2.0 * rng.standard_normal((n, m.state_dim))
    a = rng.standard_normal((n, m.action_dim))
    s2 = m.sample(s, a, rng) if double else None
    return Transitions(s, a, m.reward(s, a), m.sample(s, a, rng), np.zeros(n, bool), np.zeros(n, bool),
                       next_states2=s2)


def _phi_by_hand(s, a):
    s, a = np.ravel(s), np.ravel(a)
    return np.column_stack([np.ones_like(s), s**2, a**2, s * a])  # thesis eq. 6.3


@pytest.fixture(scope="module")
def small():
    t = _iid_lqr_batch(300, seed=1, double=True)
    return t, Quadratic(1, 1).fit(t.states, t.actions)


def test_lstdq_and_brm_formulas_by_hand(small):
    t, basis = small
    K = 0.4
    Phi = _phi_by_hand(t.states, t.actions)
    Phin = _phi_by_hand(t.next_states, -K * t.next_states)
    C = Phi - GAMMA * Phin
    N = len(t.rewards)
    ls = build_linear_system(t, basis, LinearPolicy(K), GAMMA, "lstdq")
    np.testing.assert_allclose(ls.A, Phi.T @ C / N, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ls.b, Phi.T @ t.rewards / N, rtol=1e-12)
    ls_sum = build_linear_system(t, basis, LinearPolicy(K), GAMMA, "lstdq", scale="sum")
    np.testing.assert_allclose(ls_sum.A, Phi.T @ C, rtol=1e-12, atol=1e-10)  # thesis (3.23)-(3.24)
    br = build_linear_system(t, basis, -K * t.next_states, GAMMA, "brm", scale="sum")
    np.testing.assert_allclose(br.A, C, rtol=1e-12, atol=1e-12)  # thesis (3.21)
    np.testing.assert_allclose(br.b, t.rewards)
    # thesis WL1 weights: ||c_i|| / sqrt(N), n = samples (docs/errata.md item 8)
    np.testing.assert_allclose(br.spice_weights, np.linalg.norm(C, axis=0) / np.sqrt(N), rtol=1e-12)
    # docs/errata.md item 2: w = (C'C)^-1 C' r, and docs/errata.md item 3: w = A^-1 b; the problems give the same
    p = build_problem(t, basis, LinearPolicy(K), GAMMA, "brm", "none")
    w = solvers.solve(p, solver="closed-form").w
    np.testing.assert_allclose(w, np.linalg.solve(C.T @ C, C.T @ t.rewards), rtol=1e-9)
    p = build_problem(t, basis, LinearPolicy(K), GAMMA, "lstdq", "none")
    assert p.kind == "least-squares" and p.A.shape == (4, 4)
    w = solvers.solve(p, solver="closed-form").w
    np.testing.assert_allclose(w, np.linalg.solve(Phi.T @ C, Phi.T @ t.rewards), rtol=1e-9)


def test_double_sampled_objective_identity(small):
    """||b - A w||^2 equals the double-sampled residual f(w) exactly (when nothing is clipped)."""
    t, basis = small
    K = 0.3
    Phi = _phi_by_hand(t.states, t.actions)
    C1 = Phi - GAMMA * _phi_by_hand(t.next_states, -K * t.next_states)
    C2 = Phi - GAMMA * _phi_by_hand(t.next_states2, -K * t.next_states2)
    N = len(t.rewards)
    ds = build_linear_system(t, basis, LinearPolicy(K), GAMMA, "brm-double")
    assert ds.A.shape == (5, 4)
    rng = np.random.default_rng(0)
    M = 0.5 * (C1.T @ C2 + C2.T @ C1) / N
    assert np.linalg.eigvalsh(M).min() > 0  # this batch: M positive definite
    for _ in range(5):
        w = rng.standard_normal(4) * 3
        f = np.mean((t.rewards - C1 @ w) * (t.rewards - C2 @ w))
        loss = np.sum((ds.b - ds.A @ w) ** 2)
        assert ds.n_clipped == 0  # this fixture: M positive definite and delta >= 0
        assert loss == pytest.approx(f, rel=1e-9, abs=1e-9)
    # SPICE analogue: sqrt(M_ii / N)
    np.testing.assert_allclose(ds.spice_weights, np.sqrt(np.diag(M) / N), rtol=1e-9)


def test_double_sampled_indefinite_gram_clip_or_raise():
    # tiny, very noisy batch: the unbiased Gram M is indefinite
    m = LQR(0.9, 1.0, 1.0, 1.0, gamma=0.99, noise_cov=25.0)
    t = _iid_lqr_batch(6, seed=3, double=True, model=m)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    ds = build_linear_system(t, basis, LinearPolicy(0.5), GAMMA, "brm-double")
    assert ds.min_eigenvalue < 0 and ds.n_clipped >= 1
    assert np.all(np.isfinite(ds.A)) and np.all(np.isfinite(ds.b))
    with pytest.raises(ValueError, match="double-sampled Gram matrix M is indefinite"):
        build_linear_system(t, basis, LinearPolicy(0.5), GAMMA, "brm-double", psd="raise")


@pytest.mark.parametrize("K", [0.0, 0.5351587706])
def test_population_lstdq_weights_match_oracle(K):
    """N = 2e5: LSTD-Q weights w2..w4 approach the oracle's Q weights of a = -K s (docs/errata.md item 24)."""
    lqr = LQR.thesis_1d()
    t = _iid_lqr_batch(200_000, seed=11)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    w = solvers.solve(build_problem(t, basis, LinearPolicy(K), GAMMA, "lstdq", "none"), solver="closed-form").w
    q = lqr.q_matrix(K)  # Q = -(z'Hz + c)
    expected = np.array([-q.H[0, 0], -q.H[1, 1], -2 * q.H[0, 1]])
    if K == 0.0:  # docs/errata.md reference values
        np.testing.assert_allclose(expected, [-5.0479555780, -5.9974760222, -8.9954568400], atol=1e-9)
    np.testing.assert_allclose(w[1:], expected, rtol=5e-3)


def test_population_brm_is_biased_and_double_sampling_is_not():
    lqr = LQR.thesis_1d()
    t = _iid_lqr_batch(200_000, seed=12, double=True)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    q = lqr.q_matrix(0.0)
    expected = np.array([-q.H[0, 0], -q.H[1, 1], -2 * q.H[0, 1]])
    w_brm = solvers.solve(build_problem(t, basis, LinearPolicy(0.0), GAMMA, "brm", "none"), solver="closed-form").w
    w_dbl = solvers.solve(build_problem(t, basis, LinearPolicy(0.0), GAMMA, "brm-double", "none"),
                          solver="closed-form").w
    np.testing.assert_allclose(w_dbl[1:], expected, rtol=1e-2)  # measured: ~0.2 %
    assert np.min(np.abs(w_brm[1:] / expected - 1)) > 5e-2  # docs/errata.md item 5; measured: 10-12 % too small


def _terminal_batch():
    s = np.array([[0.1, 0.0], [0.2, 0.1], [-0.1, 0.3], [0.05, -0.2]])
    s2 = s + 0.05
    return Transitions(s, np.array([0, 1, 1, 0]), np.array([-1.0, -2.0, -3.0, -4.0]), s2,
                       np.array([False, True, False, False]), np.array([False, False, True, False]))


def test_terminal_zero_and_bootstrap():
    t = _terminal_batch()
    basis = ActionBlocks(Laplace(M=2, bounds=[1.0, 1.0]), 2)
    Phi = basis(t.states, t.actions)
    Phin = basis(t.next_states, np.zeros(4, dtype=int))
    z = build_linear_system(t, basis, np.zeros(4, dtype=int), 0.9, "brm", terminal="zero", scale="sum")
    np.testing.assert_allclose(z.A[1], Phi[1])  # terminated: no bootstrap
    np.testing.assert_allclose(z.A[2], Phi[2] - 0.9 * Phin[2])  # truncated: bootstraps
    np.testing.assert_allclose(z.A[[0, 3]], Phi[[0, 3]] - 0.9 * Phin[[0, 3]])
    b = build_linear_system(t, basis, np.zeros(4, dtype=int), 0.9, "brm", terminal="bootstrap", scale="sum")
    np.testing.assert_allclose(b.A, Phi - 0.9 * Phin)
    data = EvaluationData(t, basis, 0.9)
    np.testing.assert_allclose(data.mask, [1, 0, 1, 1])
    np.testing.assert_allclose(data.next_features(lambda S: np.ones(len(S), dtype=int))[1], 0)


def test_problem_kinds_scaling_and_cvxpy(small):
    t, basis = small
    pol = LinearPolicy(0.5)
    kinds = {"none": "least-squares", "ridge": "ridge", "lasso": "lasso", "sqrt-lasso": "sqrt-lasso",
             "wsqrt-lasso": "wsqrt-lasso"}
    for reg, kind in kinds.items():
        lam = 0.1 if reg in ("ridge", "lasso", "sqrt-lasso") else None
        p = build_problem(t, basis, pol, GAMMA, "brm", reg, lam)
        assert p.kind == kind
        prob, w = p.to_cvxpy()
        w.value = np.ones(p.p)
        assert prob.objective.value == pytest.approx(p.objective(np.ones(p.p)), rel=1e-10)
    # the weighted sqrt-lasso solution does not depend on the scaling (docs/errata.md item 8)
    w_mean = solvers.solve(build_problem(t, basis, pol, GAMMA, "brm", "wsqrt-lasso"), solver="clarabel").w
    w_sum = solvers.solve(build_problem(t, basis, pol, GAMMA, "brm", "wsqrt-lasso", scale="sum"), solver="clarabel").w
    np.testing.assert_allclose(w_mean, w_sum, rtol=1e-5, atol=1e-7)
    # the LSTD pair's SPICE weights are those of solvers (n = rows of the p x p system)
    ls = build_linear_system(t, basis, pol, GAMMA, "lstdq")
    np.testing.assert_allclose(make_problem(ls, "wsqrt-lasso").weights, solvers.spice_weights(ls.A))


def test_make_problem_copy_false_keeps_the_systems_arrays(small):
    t, basis = small
    pol = LinearPolicy(0.1)
    for reg, lam in (("none", None), ("ridge", 0.1), ("wsqrt-lasso", None)):
        ls = build_linear_system(t, basis, pol, GAMMA, "brm")
        copied = make_problem(ls, reg, lam)
        assert copied.A is not ls.A and ls.A.flags.writeable
        kept = make_problem(ls, reg, lam, copy=False)
        assert kept.A is ls.A and kept.b is ls.b and not ls.A.flags.writeable
        assert kept.objective(np.ones(kept.p)) == copied.objective(np.ones(kept.p))


def test_phi_is_cached_only_next_features_change(small):
    t, basis = small
    data = EvaluationData(t, basis, GAMMA)
    Phi = data.Phi
    data.linear_system(LinearPolicy(0.1))
    data.linear_system(LinearPolicy(0.2))
    assert data.Phi is Phi
    discrete = _terminal_batch()
    db = ActionBlocks(Laplace(M=2, bounds=[1.0, 1.0]), 2)
    d2 = EvaluationData(discrete, db, 0.9)
    sf = d2.next_state_factor()
    assert d2.next_state_factor() is sf
    np.testing.assert_allclose(d2.next_features(np.array([1, 0, 1, 1])),
                               db(discrete.next_states, np.array([1, 0, 1, 1])) * d2.mask[:, None])
    # the array returned is new, whichever route formed it: the evaluator writes Φ − γΦ' into it
    for route in (dict(), dict(rows=np.array([0, 2]))):
        acts = np.array([1, 0, 1, 1]) if not route else np.array([1, 1])
        F = d2.next_features(acts, **route)
        expected = F.copy()
        F[:] = -7.0
        np.testing.assert_array_equal(d2.next_features(acts, **route), expected)
    assert np.all(d2.next_state_factor() == sf) and not np.any(Phi == -7.0)


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(evaluation="td0"), ValueError, r"evaluation must be one of \['lstdq', 'brm', 'brm-double'\], got 'td0'"),
        (dict(regularizer="l2"), ValueError, r"regularizer must be one of .*, got 'l2'"),
        (dict(regularizer="ridge"), ValueError, r"lam is required for regularizer='ridge'"),
        (dict(regularizer="lasso", lam=-1.0), ValueError, r"lam must be a finite number >= 0, got -1.0"),
        (dict(regularizer="sqrt-lasso", lam="big"), TypeError, r"lam must be a real number"),
        (dict(regularizer="wsqrt-lasso", lam=0.1), ValueError, r"lam must be None for regularizer='wsqrt-lasso'"),
        (dict(terminal="absorbing"), ValueError, r"terminal must be one of \['zero', 'bootstrap'\]"),
        (dict(gamma=1.0), ValueError, r"gamma must be in \[0, 1\), got 1.0"),
        (dict(evaluation="brm-double"), ValueError, r"next_states2 is None"),
    ],
)
def test_bad_input_named_errors(kwargs, exc, match):
    t = _iid_lqr_batch(20, seed=0)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    args = dict(gamma=GAMMA, evaluation="lstdq", regularizer="none", lam=None, terminal="zero")
    args.update(kwargs)
    with pytest.raises(exc, match=match):
        build_problem(t, basis, LinearPolicy(0.5), **args)


def test_shape_errors():
    t = _iid_lqr_batch(20, seed=0)
    with pytest.raises(ValueError, match=r"basis state_dim=2 does not match the transitions' state dimension 1"):
        build_problem(t, Quadratic(2, 1), LinearPolicy(0.5), GAMMA)
    basis = Quadratic(1, 1).fit(t.states, t.actions)
    with pytest.raises(ValueError, match=r"next actions must have 20 rows"):
        build_problem(t, basis, np.zeros((19, 1)), GAMMA)
    with pytest.raises(TypeError, match="transitions must be a cvxlspi.Transitions"):
        build_problem(SimpleNamespace(states=t.states), basis, LinearPolicy(0.5), GAMMA)


def _absorbing_batch(N, q, seed, second=True, s_dependent_reward=True):
    """One state, one action; s' terminal with probability q, reward -1 iff s' terminal (pendulum-like).

    Exact value: Q = -q / (1 - gamma (1 - q)). Terminations of the two samples are independent.
    """
    rng = np.random.default_rng(seed)
    S = np.zeros((N, 1))
    term1, term2 = rng.random(N) < q, rng.random(N) < q
    r1 = -term1.astype(float) if s_dependent_reward else -np.ones(N)
    r2 = -term2.astype(float) if s_dependent_reward else -np.ones(N)
    extra = dict(rewards2=r2, terminated2=term2) if second else {}
    return Transitions(S, np.zeros(N, int), r1, S.copy(), term1, np.zeros(N, bool), next_states2=S.copy(), **extra)


def test_double_sampled_with_terminations_and_s_prime_dependent_rewards():
    """r = -1 iff s' terminal: brm-double with rewards2/terminated2 is unbiased (vs the closed form),
    plain BRM is biased; without terminated2 the batch is refused."""
    g, q, N = 0.9, 0.5, 200_000
    exact = -q / (1 - g * (1 - q))
    t = _absorbing_batch(N, q, seed=0)
    basis = ActionBlocks(Polynomial(1, action_dim=0), 1).fit(t.states)  # features (1, s); s = 0 here
    a0 = np.zeros(N, int)

    def q_hat(ev):
        pol = (a0, a0) if ev == "brm-double" else a0
        w = solvers.solve(build_problem(t, basis, pol, g, ev), solver="closed-form").w
        return float((basis(np.zeros((1, 1)), np.zeros(1, int)) @ w)[0])

    # standard error of the estimates is ~ 3e-3 (N = 2e5); BRM's bias here is ~ -0.08
    assert q_hat("lstdq") == pytest.approx(exact, abs=0.01)
    assert q_hat("brm-double") == pytest.approx(exact, abs=0.01)
    assert abs(q_hat("brm") - exact) > 0.05
    t_no2 = _absorbing_batch(1000, q, seed=1, second=False)
    with pytest.raises(ValueError, match="brm-double' needs transitions.terminated2"):
        build_problem(t_no2, basis, (a0[:1000], a0[:1000]), g, "brm-double")


def test_double_sampled_uses_second_reward_and_mask_by_hand():
    """M, m, kappa with r_2 and the mask of the second sample, against the formulas."""
    rng = np.random.default_rng(5)
    n = 40
    s = rng.uniform(-1, 1, (n, 1))
    s1, s2 = np.clip(s + 0.1, -1, 1), np.clip(s - 0.2, -1, 1)
    te1, te2 = rng.random(n) < 0.3, rng.random(n) < 0.3
    r1, r2 = rng.standard_normal(n), rng.standard_normal(n)
    t = Transitions(s, rng.integers(0, 2, n), r1, s1, te1, np.zeros(n, bool), next_states2=s2, rewards2=r2,
                    terminated2=te2)
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2).fit(s)
    a1, a2 = rng.integers(0, 2, n), rng.integers(0, 2, n)
    ds = build_linear_system(t, basis, (a1, a2), GAMMA, "brm-double")
    Phi = basis(s, t.actions)
    C1 = Phi - GAMMA * (~te1)[:, None] * basis(s1, a1)
    C2 = Phi - GAMMA * (~te2)[:, None] * basis(s2, a2)
    for w in rng.standard_normal((3, Phi.shape[1])):
        f = np.mean((r1 - C1 @ w) * (r2 - C2 @ w))
        if ds.n_clipped == 0:
            assert np.sum((ds.b - ds.A @ w) ** 2) == pytest.approx(f, rel=1e-9, abs=1e-9)
    # the quadratic part and the linear term separately (valid whatever is clipped)
    M = 0.5 * (C1.T @ C2 + C2.T @ C1) / n
    m = 0.5 * (C1.T @ r2 + C2.T @ r1) / n
    AtA = ds.A.T @ ds.A
    lam, V = np.linalg.eigh(M)
    keep = lam > 1e-12 * lam.max()
    np.testing.assert_allclose(AtA, (V[:, keep] * lam[keep]) @ V[:, keep].T, atol=1e-10)
    np.testing.assert_allclose(ds.A.T @ ds.b, V[:, keep] @ (V[:, keep].T @ m), atol=1e-10)


@pytest.mark.parametrize("evaluation", ["lstdq", "brm-double"])
@pytest.mark.parametrize("regularizer", ["none", "wsqrt-lasso"])
def test_scale_invariance_of_unregularized_and_wsqrt_solutions(small, evaluation, regularizer):
    """scale='mean' vs 'sum' gives the same weights for none and wsqrt-lasso (module notes)."""
    t, basis = small
    pol = LinearPolicy(0.3)
    ws = []
    for scale in ("mean", "sum"):
        p = make_problem(build_linear_system(t, basis, pol, GAMMA, evaluation, scale=scale), regularizer)
        ws.append(solvers.solve(p, solver="clarabel").w)
    np.testing.assert_allclose(ws[0], ws[1], rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("chunk_size", [None, 10])
@pytest.mark.parametrize("bad, match", [
    (5, r"next actions must be in \[0, 2\) \(n_actions=2\), got 5"),
    (-1, r"next actions must be in \[0, 2\) \(n_actions=2\), got -1"),
    (0.5, r"next actions must be integer action indices, got 0.5"),
])
def test_discrete_next_actions_out_of_range_are_named_errors(chunk_size, bad, match):
    """Both routes refuse invalid discrete next actions (the chunked one used to give them Q = 0)."""
    rng = np.random.default_rng(0)
    n = 30
    s = rng.uniform(-1, 1, (n, 1))
    t = Transitions(s, rng.integers(0, 2, n), -s[:, 0] ** 2, np.clip(s + 0.1, -1, 1), np.zeros(n, bool),
                    np.zeros(n, bool))
    basis = ActionBlocks(Laplace(M=2, bounds=[1.1]), 2).fit(s)
    d = EvaluationData(t, basis, 0.9, chunk_size=chunk_size)
    with pytest.raises(ValueError, match=match):
        d.linear_system(np.full(n, bad), "lstdq")
    assert d.check_next_actions(np.ones(n)).dtype == np.int64  # integral floats are accepted
