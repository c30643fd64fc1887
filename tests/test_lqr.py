"""Tests of the exact discounted-LQR oracle (cvxlspi.lqr).

Expected values come from routes independent of python-control: the Kronecker
(vectorized) Lyapunov solve, scalar closed forms, Riccati residuals, Riccati value
iteration, brute-force minimization, Monte-Carlo rollouts (within standard
errors), and the reference values of docs/errata.md.
"""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq, minimize_scalar

from cvxlspi.lqr import LQR, InfiniteValueError, PolicyValue, QFunction

GAMMA = 0.99


def kron_value(A, B, Q, R, gamma, K):
    """P from vec(P) = (I - M^T (x) M^T)^{-1} vec(Q + K^T R K), M = sqrt(gamma)(A - BK)."""
    M = np.sqrt(gamma) * (A - B @ K)
    n = A.shape[0]
    QK = Q + K.T @ R @ K
    vecP = np.linalg.solve(np.eye(n * n) - np.kron(M.T, M.T), QK.reshape(-1, order="F"))
    return vecP.reshape(n, n, order="F")


def riccati_value_iteration(A, B, Q, R, gamma, n_iter=20000, tol=1e-14):
    P = np.zeros_like(Q)
    for _ in range(n_iter):
        G = R + gamma * B.T @ P @ B
        P_new = Q + gamma * A.T @ P @ A - gamma**2 * A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A)
        if np.max(np.abs(P_new - P)) <= tol * max(1.0, np.max(np.abs(P))):
            return P_new
        P = P_new
    return P


def p_scalar(L, a=0.9, b=1.0, q=1.0, r=1.0, gamma=GAMMA):
    return (q + r * L**2) / (1 - gamma * (a - b * L) ** 2)


def random_system(seed, n=4, m=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n) * 1.2
    B = rng.standard_normal((n, m))
    F = rng.standard_normal((n, n))
    Q = F @ F.T / n + 0.1 * np.eye(n)
    G = rng.standard_normal((m, m))
    R = G @ G.T / m + 0.5 * np.eye(m)
    N = rng.standard_normal((n, n)) * 0.3
    return LQR(A, B, Q, R, gamma=0.95, noise_cov=N @ N.T)


# --------------------------------------------------------------- 1-D reference
@pytest.fixture(scope="module")
def m1():
    return LQR.thesis_1d()


def test_thesis_1d_reference_optimum(m1):
    K = m1.optimal_gain()
    assert K.shape == (1, 1)
    assert K[0, 0] == pytest.approx(0.5351587706, abs=1e-9)
    v = m1.optimal_value()
    assert v.P[0, 0] == pytest.approx(1.4816428936, abs=1e-9)
    assert v.c == pytest.approx(1.4668264646, abs=1e-9)
    # closed form of the scalar Riccati equation 0.99 P^2 - 0.7919 P - 1 = 0
    P_cf = (0.7919 + np.sqrt(0.7919**2 + 4 * 0.99)) / (2 * 0.99)
    assert v.P[0, 0] == pytest.approx(P_cf, rel=1e-12)
    # brute-force minimizer of the scalar P(L)
    res = minimize_scalar(p_scalar, bounds=(0.0, 1.5), method="bounded", options={"xatol": 1e-12})
    assert K[0, 0] == pytest.approx(res.x, abs=1e-6)
    # closed-loop poles (docs/errata.md reference table)
    assert 0.9 - K[0, 0] == pytest.approx(0.3648412294, abs=1e-9)
    assert m1.spectral_radius(K, discounted=True) == pytest.approx(0.3630124398, abs=1e-9)


def test_thesis_1d_value_at_fixed_gains(m1):
    for L, P_ref in [(0.5, 1.485266159696), (1.0, 2.019997980002)]:
        v = m1.policy_value(L)
        assert isinstance(v, PolicyValue)
        assert v.P[0, 0] == pytest.approx(P_ref, abs=1e-11)
        assert v.P[0, 0] == pytest.approx(p_scalar(L), rel=1e-12)
        assert v.c == pytest.approx(GAMMA / (1 - GAMMA) * 0.01 * P_ref, rel=1e-10)
    # finite value although the closed loop is unstable (docs/errata.md item 22)
    v = m1.policy_value(1.902)
    assert v.P[0, 0] == pytest.approx(765.0, abs=0.05)
    assert not m1.is_stable(1.902) and m1.finite_value(1.902)


@pytest.mark.parametrize(
    "K, weights",
    [
        (0.5351587706, [-1.4668264646, -2.1881294364, -2.4668264646, -2.6402876363]),
        (0.0, [-4.9974760222, -5.0479555780, -5.9974760222, -8.9954568400]),
    ],
)
def test_thesis_1d_q_weights(m1, K, weights):
    q = m1.q_matrix(K)
    assert isinstance(q, QFunction)
    # weights of (1, s^2, a^2, s a) for Q(s, a) = -(z^T H z + c)
    got = [-q.c, -q.H[0, 0], -q.H[1, 1], -2 * q.H[0, 1]]
    np.testing.assert_allclose(got, weights, atol=2e-9)


def test_thesis_1d_policy_iteration(m1):
    res = m1.policy_iteration(0.0, n_iter=5, tol=0.0)
    ref = [0, 0.74993687, 0.55143990, 0.53526757, 0.53515878, 0.53515877]
    np.testing.assert_allclose(res.gains.ravel(), ref, atol=1e-8)
    assert res.n_iter == 5 and len(res) == 6 and not res.converged
    full = m1.policy_iteration(0.0)
    assert full.converged
    np.testing.assert_allclose(full.K, m1.optimal_gain(), atol=1e-12)


def test_thesis_1d_intervals(m1):
    lo, hi = 0.9 - 1 / np.sqrt(GAMMA), 0.9 + 1 / np.sqrt(GAMMA)
    assert lo == pytest.approx(-0.1050378153, abs=1e-10)
    assert hi == pytest.approx(1.9050378153, abs=1e-10)
    # independent: root of gamma (0.9 - L)^2 = 1
    assert brentq(lambda L: GAMMA * (0.9 - L) ** 2 - 1, 1.0, 3.0) == pytest.approx(hi, abs=1e-12)
    eps = 1e-6
    assert m1.finite_value(lo + eps) and m1.finite_value(hi - eps)
    assert not m1.finite_value(lo - eps) and not m1.finite_value(hi + eps)
    assert m1.is_stable(-0.1 + eps) and m1.is_stable(1.9 - eps)
    assert not m1.is_stable(-0.1 - eps) and not m1.is_stable(1.9 + eps)
    with pytest.raises(InfiniteValueError, match=r"infinite.*rho\(sqrt\(gamma\)\(A - B K\)\) = 1\.0944"):
        m1.policy_value(2.0)
    with pytest.raises(ValueError):  # InfiniteValueError is a ValueError
        m1.q_matrix(hi + 0.1)
    try:
        m1.cost_gap(2.0)
    except InfiniteValueError as exc:
        assert exc.spectral_radius == pytest.approx(np.sqrt(GAMMA) * 1.1)
    else:  # pragma: no cover
        pytest.fail("cost_gap of an infinite-value gain must raise")


def test_wrong_531_regression_guard(m1):
    K = m1.optimal_gain()
    P = m1.optimal_value().P
    printed = GAMMA * np.linalg.solve(1.0 + GAMMA * P + 1.0, P * 0.9)  # Z2 twice
    assert printed[0, 0] == pytest.approx(0.380793, abs=1e-6)
    assert m1.greedy_gain(K)[0, 0] == pytest.approx(0.5351587706, abs=1e-9)
    assert abs(m1.greedy_gain(K)[0, 0] - printed[0, 0]) > 0.1


def test_destabilizing_optimum():
    # docs/errata.md item 22: the discounted optimum can leave the closed loop unstable
    m = LQR(1.004, 1.0, 1.0, 1e5, gamma=0.99)
    K = m.optimal_gain()
    assert K[0, 0] == pytest.approx(0.002287, abs=5e-7)
    assert 1.004 - K[0, 0] == pytest.approx(1.0017, abs=1e-4)
    assert m.finite_value(K) and not m.is_stable(K)
    assert m.spectral_radius(K) == pytest.approx(1.004 - K[0, 0])


def test_cost_gap_1d(m1):
    Ks = m1.optimal_gain()
    assert m1.cost_gap(Ks) == pytest.approx(0.0, abs=1e-12)
    for L in [0.0, 0.5, 1.0, -0.05]:
        # direct route: scalar closed form for P and c, E[s0^2] = 1 (default) and 4
        dP = p_scalar(L) - 1.4816428936
        dc = GAMMA / (1 - GAMMA) * 0.01 * dP
        assert m1.cost_gap(L) == pytest.approx(dP + dc, rel=1e-8)
        assert m1.cost_gap(L, s0_cov=4.0) == pytest.approx(4 * dP + dc, rel=1e-8)
        assert m1.cost_gap(L) > 0
    gaps = [m1.cost_gap(K) for K in m1.policy_iteration(0.0, n_iter=4, tol=0.0)]
    assert all(g1 >= g2 for g1, g2 in zip(gaps, gaps[1:]))


# ---------------------------------------------------------- Bellman consistency
def test_q_function_bellman_and_value(m1):
    rng = np.random.default_rng(0)
    for model, K in [(m1, np.array([[0.3]])), (random_system(1), None)]:
        if K is None:
            K = model.optimal_gain() + 0.05
        n, mdim = model.state_dim, model.action_dim
        v = model.policy_value(K)
        q = model.q_matrix(K)
        S = rng.standard_normal((7, n))
        U = rng.standard_normal((7, mdim))
        # Q(s, a) = r(s, a) + gamma (E[s'^T P s'] + c), E[s'^T P s'] = m^T P m + tr(Sigma P)
        Mn = S @ model.A.T + U @ model.B.T
        EV = -(np.einsum("ij,jk,ik->i", Mn, v.P, Mn) + np.trace(model.noise_cov @ v.P) + v.c)
        np.testing.assert_allclose(q(S, U), model.reward(S, U) + model.gamma * EV, rtol=1e-10)
        # V(s) = Q(s, -K s)
        np.testing.assert_allclose(q(S, -S @ K.T), v(S), rtol=1e-10)
        # the greedy gain from the quadratic form equals greedy_gain
        np.testing.assert_allclose(q.greedy_gain(), model.greedy_gain(K), rtol=1e-10, atol=1e-12)


# ------------------------------------------------------------- n-D systems
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_system_value_matches_kronecker(seed):
    m = random_system(seed)
    Ks = m.optimal_gain()
    for K in [Ks, Ks + 0.1 * np.random.default_rng(seed).standard_normal(Ks.shape)]:
        if not m.finite_value(K):
            continue
        P = m.policy_value(K).P
        P_kron = kron_value(m.A, m.B, m.Q, m.R, m.gamma, K)
        np.testing.assert_allclose(P, P_kron, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(P, P.T, atol=0)
        assert np.linalg.eigvalsh(P).min() > 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_system_riccati(seed):
    m = random_system(seed)
    A, B, Q, R, g = m.A, m.B, m.Q, m.R, m.gamma
    v = m.optimal_value()
    P, K = v.P, m.optimal_gain()
    # Riccati residual (5.32)
    resid = g * A.T @ P @ A - g**2 * A.T @ P @ B @ np.linalg.solve(g * B.T @ P @ B + R, B.T @ P @ A) + Q - P
    assert np.max(np.abs(resid)) <= 1e-10 * max(1.0, np.max(np.abs(P)))
    # gain formula (5.31, corrected) and stabilizing solution
    np.testing.assert_allclose(K, g * np.linalg.solve(R + g * B.T @ P @ B, B.T @ P @ A), rtol=1e-9, atol=1e-12)
    assert m.finite_value(K)
    # independent routes: Riccati value iteration, scipy DARE, Lyapunov of K*, Hewer PI
    np.testing.assert_allclose(P, riccati_value_iteration(A, B, Q, R, g), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(P, solve_discrete_are(np.sqrt(g) * A, np.sqrt(g) * B, Q, R), rtol=1e-9)
    np.testing.assert_allclose(P, kron_value(A, B, Q, R, g, K), rtol=1e-9)
    pi = m.policy_iteration(np.zeros_like(K) if m.finite_value(np.zeros_like(K)) else K + 0.1)
    assert pi.converged
    np.testing.assert_allclose(pi.K, K, rtol=1e-8, atol=1e-10)
    # K* minimizes the value: P_{K*} <= P_K for perturbed K (in the PSD order)
    rng = np.random.default_rng(seed)
    for _ in range(3):
        Kp = K + 0.05 * rng.standard_normal(K.shape)
        if m.finite_value(Kp):
            assert np.linalg.eigvalsh(m.policy_value(Kp).P - P).min() >= -1e-9
            assert m.cost_gap(Kp) > 0


def test_policy_iteration_monotone():
    m = random_system(5)
    K0 = m.optimal_gain() + 0.2
    if not m.finite_value(K0):
        K0 = m.optimal_gain() + 0.02
    Ps = [m.policy_value(K).P for K in m.policy_iteration(K0, n_iter=6, tol=0.0)]
    for P1, P2 in zip(Ps, Ps[1:]):
        assert np.linalg.eigvalsh(P1 - P2).min() >= -1e-9


# ------------------------------------------------------------ Dean et al. 3-D
def test_dean_3d():
    m = LQR.dean_3d(noise_std=1.0)
    assert (m.state_dim, m.action_dim, m.gamma) == (3, 3, 0.99)
    np.testing.assert_allclose(m.A, [[1.01, 0.01, 0], [0.01, 1.01, 0.01], [0, 0.01, 1.01]])
    # open loop: unstable and, with gamma = 0.99, infinite value
    rho_open = 1.01 + 0.01 * np.sqrt(2)
    assert m.spectral_radius(np.zeros((3, 3))) == pytest.approx(rho_open, rel=1e-12)
    assert not m.finite_value(np.zeros((3, 3)))
    with pytest.raises(InfiniteValueError, match="infinite"):
        m.policy_value(np.zeros((3, 3)))
    K = m.optimal_gain()
    P = m.optimal_value().P
    np.testing.assert_allclose(P, riccati_value_iteration(m.A, m.B, m.Q, m.R, m.gamma), rtol=1e-9)
    np.testing.assert_allclose(P, kron_value(m.A, m.B, m.Q, m.R, m.gamma, K), rtol=1e-9)
    assert m.is_stable(K)
    pi = m.policy_iteration(np.eye(3))
    np.testing.assert_allclose(pi.K, K, atol=1e-10)
    assert m.optimal_value().c == pytest.approx(99 * np.trace(P), rel=1e-12)


# ---------------------------------------------------------------- Monte Carlo
def mc_returns(model, K, s0, a0=None, n_rollouts=4000, horizon=1400, seed=0):
    rng = np.random.default_rng(seed)
    S = np.tile(np.asarray(s0, float), (n_rollouts, 1))
    G = np.zeros(n_rollouts)
    disc = 1.0
    for t in range(horizon):
        U = np.tile(np.asarray(a0, float), (n_rollouts, 1)) if (t == 0 and a0 is not None) else -S @ K.T
        G += disc * model.reward(S, U)
        S = model.sample(S, U, rng)
        disc *= model.gamma
    return G


@pytest.mark.parametrize("K", [0.5351587706, 0.0, 1.2])
def test_monte_carlo_value_and_q_1d(m1, K):
    K = np.array([[K]])
    v, q = m1.policy_value(K), m1.q_matrix(K)
    G = mc_returns(m1, K, [1.0], n_rollouts=2000, horizon=1400, seed=1)
    se = G.std(ddof=1) / np.sqrt(len(G))
    assert abs(G.mean() - v([1.0])[0]) < 4 * se + 1e-6
    G = mc_returns(m1, K, [-0.7], a0=[0.8], n_rollouts=2000, horizon=1400, seed=2)
    se = G.std(ddof=1) / np.sqrt(len(G))
    assert abs(G.mean() - q([-0.7], [0.8])[0]) < 4 * se + 1e-6


def test_monte_carlo_value_dean():
    m = LQR.dean_3d(noise_std=0.1, gamma=0.9)
    K = m.optimal_gain()
    s0 = [1.0, -0.5, 0.3]
    G = mc_returns(m, K, s0, n_rollouts=2000, horizon=300, seed=3)
    se = G.std(ddof=1) / np.sqrt(len(G))
    assert abs(G.mean() - m.policy_value(K)(s0)[0]) < 4 * se


def test_sample_moments(m1):
    rng = np.random.default_rng(4)
    S = np.full((20000, 1), 2.0)
    U = np.full((20000, 1), -1.0)
    Sn = m1.sample(S, U, rng)
    assert Sn.shape == (20000, 1)
    assert abs(Sn.mean() - 0.8) < 4 * 0.1 / np.sqrt(20000)
    assert Sn.var() == pytest.approx(0.01, rel=0.05)
    np.testing.assert_array_equal(m1.sample(S[:5], U[:5], 7), m1.sample(S[:5], U[:5], 7))
    # singular noise covariance is fine: noise only along the first axis
    m = LQR(np.eye(2), np.eye(2), np.eye(2), np.eye(2), noise_cov=np.diag([1.0, 0.0]))
    Sn = m.sample(np.zeros((1000, 2)), np.zeros((1000, 2)), 0)
    assert np.all(Sn[:, 1] == 0) and Sn[:, 0].std() > 0.5


def test_sample_non_diagonal_noise_covariance():
    # a correlated Sigma (its eigenvectors are not the axes): would catch Z @ F instead of Z @ F.T
    Sigma = np.array([[1.0, 0.9, 0.2], [0.9, 2.0, -0.6], [0.2, -0.6, 0.8]])
    m = LQR(np.eye(3), np.eye(3), np.eye(3), np.eye(3), noise_cov=Sigma)
    n = 40000
    W = m.sample(np.zeros((n, 3)), np.zeros((n, 3)), 0)
    C = W.T @ W / n
    se = np.sqrt((np.outer(np.diag(Sigma), np.diag(Sigma)) + Sigma**2) / n)
    assert np.all(np.abs(C - Sigma) < 5 * se), (C, Sigma)
    assert np.all(np.abs(W.mean(axis=0)) < 5 * np.sqrt(np.diag(Sigma) / n))


# --------------------------------------------------------------- bad inputs
def test_gamma_validation():
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\), got 1.5"):
        LQR(1, 1, 1, 1, gamma=1.5)
    with pytest.raises(ValueError, match=r"gamma must be in \[0, 1\), got 1"):
        LQR(1, 1, 1, 1, gamma=1)
    with pytest.raises(TypeError, match=r"gamma must be a real number in \[0, 1\), got str"):
        LQR(1, 1, 1, 1, gamma="0.9")
    m = LQR(0.9, 1, 1, 1, gamma=0.0)  # gamma = 0: P = Q + K^T R K
    assert m.policy_value(0.5).P[0, 0] == pytest.approx(1.25)


def test_shape_validation():
    A = np.eye(3)
    with pytest.raises(ValueError, match=r"A must be square, got shape \(3, 2\)"):
        LQR(np.ones((3, 2)), np.ones((3, 1)), A, 1)
    with pytest.raises(ValueError, match=r"B must have as many rows as A, got A.shape = \(3, 3\) and B.shape = \(2, 1\)"):
        LQR(A, np.ones((2, 1)), A, 1)
    with pytest.raises(ValueError, match=r"Q must have shape \(3, 3\) to match A.shape = \(3, 3\), got Q.shape = \(2, 2\)"):
        LQR(A, np.ones((3, 1)), np.eye(2), 1)
    with pytest.raises(ValueError, match=r"R must have shape \(1, 1\) to match B.shape = \(3, 1\), got R.shape = \(2, 2\)"):
        LQR(A, np.ones((3, 1)), A, np.eye(2))
    with pytest.raises(ValueError, match=r"noise_cov must have shape \(3, 3\)"):
        LQR(A, np.ones((3, 1)), A, 1, noise_cov=np.eye(2))
    m = LQR(A, [1.0, 0.0, 0.0], A, 1)  # vector B for a single input
    assert m.B.shape == (3, 1)
    with pytest.raises(ValueError, match=r"K must have shape \(1, 3\), got shape \(3, 3\)"):
        m.policy_value(np.eye(3))
    with pytest.raises(ValueError, match=r"K must have shape \(1, 3\), got a scalar"):
        m.policy_value(0.5)
    with pytest.raises(ValueError, match=r"K0 must have shape \(1, 3\)"):
        m.policy_iteration(np.zeros(2))
    with pytest.raises(ValueError, match=r"s0_cov must have shape \(3, 3\)"):
        m.cost_gap(np.zeros((1, 3)) + 0.5, s0_cov=np.eye(2))


def test_value_validation():
    with pytest.raises(ValueError, match="Q must be symmetric"):
        LQR(np.eye(2), np.eye(2), [[1, 1], [0, 1]], np.eye(2))
    with pytest.raises(ValueError, match="Q must be positive semidefinite, got minimum eigenvalue -1"):
        LQR(np.eye(2), np.eye(2), np.diag([1.0, -1.0]), np.eye(2))
    with pytest.raises(ValueError, match="R must be positive definite, got minimum eigenvalue 0"):
        LQR(np.eye(2), np.eye(2), np.eye(2), np.diag([1.0, 0.0]))
    with pytest.raises(ValueError, match="noise_cov must be positive semidefinite"):
        LQR(1, 1, 1, 1, noise_cov=-0.1)
    with pytest.raises(ValueError, match="A must be finite"):
        LQR(np.nan, 1, 1, 1)
    with pytest.raises(TypeError, match="A must be an array of real numbers"):
        LQR("abc", 1, 1, 1)
    with pytest.raises(TypeError, match="B must be an array of real numbers"):
        LQR(1, None, 1, 1)
    with pytest.raises(ValueError, match="K must be finite"):
        LQR.thesis_1d().policy_value(np.inf)
    with pytest.raises(ValueError, match="n_iter must be an int >= 0, got -1"):
        LQR.thesis_1d().policy_iteration(0.0, n_iter=-1)
    with pytest.raises(ValueError, match="noise_std must be a finite number >= 0, got -1"):
        LQR.dean_3d(noise_std=-1)


def test_unstabilizable_optimum_raises():
    # the second mode is unstable (2 * sqrt(0.99) > 1) and unreachable
    m = LQR(np.diag([0.5, 2.0]), [[1.0], [0.0]], np.eye(2), 1.0)
    with pytest.raises(ValueError, match="no stabilizing solution"):
        m.optimal_gain()


def test_read_only_and_repr(m1):
    with pytest.raises(ValueError):
        m1.A[0, 0] = 3.0
    with pytest.raises(ValueError):
        m1.optimal_value().P[0, 0] = 3.0
    assert "LQR(state_dim=1, action_dim=1, gamma=0.99" in repr(m1)


# ------------------------------------------------- review fixes (cost gap, signs, NaN)
def test_cost_gap_raises_on_negative_gap_beyond_round_off(m1):
    # a P* that is too large by far more than round-off must not be hidden by clipping
    m = LQR.thesis_1d()
    v = m.optimal_value()
    fake = PolicyValue(K=v.K, P=v.P + 0.1, c=v.c)
    object.__setattr__(m, "_optimal", fake)
    with pytest.raises(ValueError, match="cost_gap is negative beyond round-off"):
        m.cost_gap(v.K)
    # round-off below the optimum is still clipped: exactly 0 at K*, never negative
    for model in (m1, LQR.dean_3d(), LQR(1.004, 1.0, 1.0, 1e5, gamma=0.99)):
        assert model.cost_gap(model.optimal_gain()) == pytest.approx(0.0, abs=1e-6)
        assert model.cost_gap(model.optimal_gain()) >= 0.0


def test_optimal_value_warns_when_not_detectable():
    # the first mode (1.2, sqrt(0.99)*1.2 > 1) is unstable and cost-free: leaving it alone costs 0,
    # so the stabilizing DARE solution is only optimal among finite-value gains
    m = LQR(np.diag([1.2, 0.5]), np.eye(2), np.diag([0.0, 1.0]), np.eye(2))
    with pytest.warns(UserWarning, match="not detectable"):
        P = m.optimal_value().P
    assert P[0, 0] > 0.1  # pays for stabilizing a mode that costs nothing
    # independent check of the restricted optimum: scalar DARE of the first mode with q = 0
    a, g = 1.2, GAMMA
    p_ref = solve_discrete_are(np.array([[np.sqrt(g) * a]]), np.array([[np.sqrt(g)]]), np.zeros((1, 1)), np.eye(1))
    assert P[0, 0] == pytest.approx(p_ref[0, 0], rel=1e-9)
    # gains with finite value never beat it
    for k in (0.5, 1.0, 1.5):
        assert m.cost_gap(np.diag([k, 0.3])) >= 0
    # detectable models stay quiet
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        LQR.thesis_1d().optimal_value()
        LQR.dean_3d().optimal_value()
        LQR(np.diag([1.2, 0.5]), np.eye(2), np.diag([0.0, 1.0]) + np.diag([1e-3, 0]), np.eye(2)).optimal_value()


@pytest.mark.parametrize("bad", [[np.nan], [np.inf], [[1.0], [-np.inf]]])
def test_non_finite_states_and_actions_rejected(m1, bad):
    with pytest.raises(ValueError, match="states must be finite"):
        m1.policy_value(0.5)(bad)
    q = m1.q_matrix(0.5)
    with pytest.raises(ValueError, match="actions must be finite"):
        q(np.zeros((np.shape(bad)[0], 1)), bad)
    with pytest.raises(ValueError, match="states must be finite"):
        m1.sample(bad, np.zeros((np.shape(bad)[0], 1)), 0)
    with pytest.raises(ValueError, match="actions must be finite"):
        m1.reward(np.zeros((np.shape(bad)[0], 1)), bad)
    with pytest.raises(TypeError, match="states must be an array of real numbers"):
        m1.policy_value(0.5)([[1.0], [1.0, 2.0]])


def test_q_function_to_quadratic_weights_sign(m1):
    from cvxlspi.bases import Quadratic

    # docs/errata.md reference weights (1, s^2, a^2, s a) at K*, as in test_thesis_1d_q_weights
    w = m1.q_matrix(0.5351587706).to_quadratic_weights()
    np.testing.assert_allclose(w, [-1.4668264646, -2.1881294364, -2.4668264646, -2.6402876363], atol=2e-9)
    # any dimension: basis(s, a) @ w equals the oracle's Q(s, a); and the greedy gains agree
    m = random_system(3)
    K = m.optimal_gain()
    q = m.q_matrix(K)
    basis = Quadratic(m.state_dim, m.action_dim)
    w = q.to_quadratic_weights(basis)
    rng = np.random.default_rng(0)
    S, U = rng.standard_normal((7, m.state_dim)), rng.standard_normal((7, m.action_dim))
    np.testing.assert_allclose(basis(S, U) @ w, q(S, U), rtol=1e-12)
    np.testing.assert_allclose(basis.greedy_gain(w), q.greedy_gain(), rtol=1e-10)
    np.testing.assert_allclose(basis.greedy_gain(w), m.greedy_gain(K), rtol=1e-8)
    with pytest.raises(ValueError, match=r"basis must have \(state_dim, action_dim\) = \(4, 2\)"):
        q.to_quadratic_weights(Quadratic(1, 1))
    with pytest.raises(TypeError, match="basis must be a cvxlspi.bases.Quadratic"):
        q.to_quadratic_weights("quadratic")
    with pytest.raises(ValueError, match="c must be 0 for a Quadratic basis without constant"):
        LQR.thesis_1d().q_matrix(0.5).to_quadratic_weights(Quadratic(1, 1, constant=False))
