"""Tests of the Gram coordinate-descent solver ``"cd"`` (solvers/cd.py, solvers/_cd_jit.py).

Expected values come from independent routes: the reference cases of docs/errata.md, bounded
``scipy.optimize.minimize_scalar`` for the coordinate minimizer, and cvxpy + Clarabel at
tight tolerance (called directly here, not through ``solvers.reference``).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

import solvers
from solvers.cd import CoordinateDescent, coordinate_minimizer


# -- helpers ------------------------------------------------------------------------------
def clarabel_objective(problem) -> float:
    """Optimal value by cvxpy + Clarabel on the problem as stated, tight tolerances."""
    prob, w = problem.to_cvxpy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12, max_iter=500)
    return problem.objective(np.asarray(w.value))


def solve_cd(problem, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error", solvers.ConvergenceWarning)
        return solvers.solve(problem, solver="cd", **kw)


def assert_matches_reference(problem, sol, rel=1e-8):
    ref = clarabel_objective(problem)
    assert sol.status == "optimal"
    # cd is certified: never worse than the reference beyond the tolerance, and the
    # reference (an interior point) is never much better than the certified point
    assert sol.objective <= ref + rel * max(1.0, abs(ref)), (sol.objective, ref)
    assert sol.objective >= ref - rel * max(1.0, abs(ref)), (sol.objective, ref)
    assert sol.gap <= 1e-9 * sol.objective + 1e-14
    return ref


def rng_problem(n, p, seed, kind="wsqrt", lam=None, corr=False, in_range=False, scale=False):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, p))
    if corr:
        A = A @ (np.eye(p) + 0.9 * np.ones((p, p)) / p)
    if scale:
        A = A * np.logspace(-3, 3, p)[rng.permutation(p)]
    b = A @ rng.standard_normal(p) if in_range else rng.standard_normal(n)
    if kind == "wsqrt":
        return solvers.WeightedSqrtLasso(A, b)
    if kind == "sqrt":
        return solvers.SqrtLasso(A, b, lam=lam)
    return solvers.Lasso(A, b, lam=lam)


# -- coordinate minimizer -----------------------------------------------------------------
@pytest.mark.parametrize(
    "args, expected",
    [((5, 2, 3, 0.5), 1.3110177635), ((5, 2, -3, 1.2), -0.6982162743), ((5, 2, 3, 1.5), 0.0), ((9, 1, 3, 0.5), 3.0)],
)
def test_coordinate_minimizer_errata_cases(args, expected):
    assert coordinate_minimizer(*args) == pytest.approx(expected, abs=1e-10)


def _brute(bt, c, lam):
    # evaluated on the vectors (α − 2gx + βx² would cancel at an exact fit)
    f = lambda x: np.linalg.norm(bt - c * x) + lam * abs(x)  # noqa: E731
    hi = 2 * abs(c @ bt) / (c @ c) + 1.0
    res = minimize_scalar(f, bounds=(-hi, hi), method="bounded", options=dict(xatol=1e-12, maxiter=2000))
    return res.x, f


def test_coordinate_minimizer_against_minimize_scalar():
    rng = np.random.default_rng(0)
    worst = 0.0
    for k in range(400):
        m = 4
        c = rng.standard_normal(m) * 10 ** rng.uniform(-2, 2)
        bt = rng.standard_normal(m) if k % 4 else 1.7 * c  # every 4th: exact fit b̃ ∥ c
        alpha, beta, g = bt @ bt, c @ c, c @ bt
        lam = rng.uniform(0, 1.2) * np.sqrt(beta) if k % 3 else np.linalg.norm(c) / np.sqrt(m)  # SPICE weight
        x = coordinate_minimizer(alpha, beta, g, lam)
        xb, f = _brute(bt, c, lam)
        excess = (f(x) - f(xb)) / max(f(xb), 1e-12)
        worst = max(worst, excess)
        assert excess <= 1e-7, (alpha, beta, g, lam, x, xb)
    assert worst <= 1e-7


def test_coordinate_minimizer_edge_cases():
    # β ≤ λ²: f non-decreasing in |x| ⇒ 0 (the printed formula would give NaN)
    assert coordinate_minimizer(1.0, 1.0, 0.9, 1.0) == 0.0
    assert coordinate_minimizer(1.0, 1.0, 0.9, 2.0) == 0.0
    # zero column
    assert coordinate_minimizer(3.0, 0.0, 0.0, 0.5) == 0.0
    # round-off: αβ − g² slightly negative ⇒ clipped, still the exact-fit answer g/β
    g = 3.0 * (1 + 1e-15)
    assert coordinate_minimizer(9.0, 1.0, g, 0.5) == pytest.approx(3.0, rel=1e-7)
    # λ = 0: least squares along the coordinate
    assert coordinate_minimizer(5.0, 2.0, 3.0, 0.0) == pytest.approx(1.5)
    # vectorized
    out = coordinate_minimizer(np.array([5, 5, 9.0]), 2.0, np.array([3, 3, 3.0]), np.array([0.5, 1.5, 0.5]))
    assert out.shape == (3,)
    assert out[1] == 0.0


@pytest.mark.parametrize(
    "args, exc, msg",
    [(("a", 1, 1, 1), TypeError, "alpha"), ((1, -1, 1, 1), ValueError, "beta must be a finite number >= 0"),
     ((1, 1, 1, -0.1), ValueError, "lam must be a finite number >= 0"), ((np.nan, 1, 1, 1), ValueError, "alpha must be a finite number")],
)
def test_coordinate_minimizer_bad_input(args, exc, msg):
    with pytest.raises(exc, match=msg):
        coordinate_minimizer(*args)


# -- the fixed instance of docs/errata.md -----------------------------------------------------------
def test_errata_fixed_instance():
    A = np.array([[1, 2, 0], [0, 1, 1], [2, 0, 1], [1, 1, 1], [0, 3, 1], [1, 0, 2]], float)
    b = np.array([3, 1, 4, 1, 5, 9.0])
    p = solvers.WeightedSqrtLasso(A, b)
    np.testing.assert_allclose(p.weights, [1.0801234497, 1.5811388301, 1.1547005384], atol=1e-9)
    sol = solve_cd(p)
    np.testing.assert_allclose(sol.w, [0.2176240605, 0.0025142322, 2.669143944], atol=1e-8)
    assert sol.objective == pytest.approx(8.9902363979, abs=1e-9)
    assert_matches_reference(p, sol)


# -- regimes --------------------------------------------------------------------------------
REGIMES = {
    "n>p": dict(n=120, p=30),
    "n>p-corr-scaled": dict(n=120, p=30, corr=True, scale=True),
    "n=p": dict(n=40, p=40),
    "n<p": dict(n=30, p=120),
    "n<p-corr": dict(n=30, p=120, corr=True),
    "b-in-range": dict(n=80, p=30, in_range=True),
}


@pytest.mark.parametrize("regime", sorted(REGIMES))
@pytest.mark.parametrize("kind, lam", [("wsqrt", None), ("sqrt", 0.05), ("lasso", 0.5)])
def test_cd_matches_clarabel_in_every_regime(regime, kind, lam):
    p = rng_problem(seed=sorted(REGIMES).index(regime), kind=kind, lam=lam, **REGIMES[regime])
    sol = solve_cd(p)
    assert_matches_reference(p, sol)


def test_small_uniform_lambda_dense_ill_conditioned():
    # well scaled: certified to tol
    p = rng_problem(200, 50, seed=3, kind="sqrt", lam=0.001, corr=True)
    sol = solve_cd(p)
    assert_matches_reference(p, sol)
    assert np.count_nonzero(sol.w) > 40  # a dense, near-least-squares optimum
    # columns over 6 orders with a uniform λ = 0.001: the certificate itself cannot resolve
    # 1e-10 (its floor is eps·max‖aᵢ‖/λᵢ); the status says so and the point is still right
    p = rng_problem(200, 50, seed=3, kind="sqrt", lam=0.001, corr=True, scale=True)
    sol = solve_cd(p)
    assert sol.status in ("optimal", "optimal_inaccurate")
    assert sol.gap <= max(1e-10 * sol.objective, sol.info["certificate_floor"])
    ref = clarabel_objective(p)
    assert abs(sol.objective - ref) <= 1e-8 * ref
    if sol.status == "optimal_inaccurate":
        # once the best point is certified down to the floor, the plan stops: the later
        # stages (CD, smoothing) could only spend the budget on what the certificate cannot resolve
        assert {"stage": "active-set", "stopped": "at the certificate floor"} in sol.info["history"]
        assert set(sol.info["steps"]) == {"active-set"} and sol.iterations < 100


def test_zero_and_duplicate_columns():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((60, 12))
    A[:, 3] = 0.0
    A[:, 7] = A[:, 2]
    b = rng.standard_normal(60)
    for p in (solvers.WeightedSqrtLasso(A, b), solvers.SqrtLasso(A, b, lam=0.1), solvers.Lasso(A, b, lam=1.0)):
        sol = solve_cd(p)
        assert sol.w[3] == 0.0
        assert_matches_reference(p, sol)


def test_column_scaling_invariance_of_spice_problem():
    # docs/errata.md item 8: A → A·diag(s) gives w → w/s for the SPICE weights
    rng = np.random.default_rng(7)
    A, b = rng.standard_normal((80, 10)), rng.standard_normal(80)
    s = np.logspace(-3, 3, 10)
    w1 = solve_cd(solvers.WeightedSqrtLasso(A, b)).w
    w2 = solve_cd(solvers.WeightedSqrtLasso(A * s, b)).w
    np.testing.assert_allclose(w2 * s, w1, rtol=1e-6, atol=1e-9 * np.abs(w1).max())


def test_plain_cd_stalls_in_zero_residual_regime_but_default_does_not():
    # docs/errata.md item 14: n < p, b = Aw₀ ⇒ the optimum interpolates and plain cyclic CD stalls
    p = rng_problem(30, 120, seed=11, kind="wsqrt", in_range=True)
    ref = clarabel_objective(p)
    with pytest.warns(solvers.ConvergenceWarning, match="item 14"):
        plain = solvers.solve(p, solver="cd", strategy="plain")
    assert plain.status == "max_iter"
    assert plain.objective > ref * (1 + 1e-3)  # clearly above the optimum ...
    assert plain.gap > 1e-3 * ref  # ... and the certificate says so
    good = solve_cd(p)
    assert good.status == "optimal"
    assert good.objective == pytest.approx(ref, rel=1e-8)
    assert good.info["stage"] in ("support", "smoothing", "basis-pursuit", "active-set")


def test_lspi_square_system():
    # LSPI: A = Φᵀ(Φ − γΦ'), square and non-symmetric
    rng = np.random.default_rng(2)
    Phi = rng.standard_normal((200, 25))
    Phi2 = Phi[rng.permutation(200)] * 0.5 + 0.5 * rng.standard_normal((200, 25))
    A = Phi.T @ (Phi - 0.9 * Phi2)
    b = Phi.T @ rng.standard_normal(200)
    p = solvers.WeightedSqrtLasso(A, b)
    assert_matches_reference(p, solve_cd(p))


def test_warm_start_same_optimum_fewer_sweeps():
    p1 = rng_problem(150, 40, seed=21, kind="wsqrt", corr=True)
    cold = solve_cd(p1)
    rng = np.random.default_rng(22)
    A2 = p1.A + 1e-3 * rng.standard_normal(p1.A.shape)  # the next, similar, policy-evaluation problem
    p2 = solvers.WeightedSqrtLasso(A2, p1.b)
    cold2 = solve_cd(p2)
    warm2 = solve_cd(p2, warm_start=cold.w)
    assert warm2.objective == pytest.approx(cold2.objective, rel=1e-9)
    assert warm2.iterations < cold2.iterations
    # warm start at the optimum itself: certified without sweeping much
    again = solve_cd(p1, warm_start=cold.w)
    assert again.iterations <= 5


def test_tiny_max_iter_is_honest():
    p = rng_problem(100, 40, seed=4, kind="sqrt", lam=0.01, corr=True)
    with pytest.warns(solvers.ConvergenceWarning, match="max_iter"):
        sol = solvers.solve(p, solver="cd", max_iter=2)
    assert sol.status == "max_iter"
    assert sum(sol.info["steps"].values()) == sol.iterations == 2
    assert np.all(np.isfinite(sol.w))
    assert sol.objective <= p.objective(np.zeros(p.p))  # best iterate, not worse than the start
    assert sol.gap > 1e-10 * sol.objective


def test_loose_tol_and_options():
    p = rng_problem(100, 20, seed=8, kind="lasso", lam=1.0)
    sol = solve_cd(p, tol=1e-6)
    assert sol.status == "optimal" and sol.gap <= 1e-6 * sol.objective
    with pytest.raises(ValueError, match=r"\[cd\] option tol must be a finite float > 0 and < 1, got 0"):
        solvers.solve(p, solver="cd", tol=0)
    with pytest.raises(TypeError, match="max_iter must be an int"):
        solvers.solve(p, solver="cd", max_iter=1.5)
    with pytest.raises(ValueError, match="strategy must be one of"):
        solvers.solve(p, solver="cd", strategy="fast")
    with pytest.raises(TypeError, match="unknown option"):
        solvers.solve(p, solver="cd", tolerance=1e-3)
    with pytest.raises(ValueError, match="does not support"):
        solvers.solve(solvers.Ridge(p.A, p.b, lam=1.0), solver="cd")
    assert "cd" in solvers.available_solvers(p)
    assert isinstance(solvers.get_solver("cd"), CoordinateDescent)


def test_zero_b_gives_zero():
    A = np.random.default_rng(0).standard_normal((10, 4))
    sol = solve_cd(solvers.WeightedSqrtLasso(A, np.zeros(10)))
    assert sol.status == "optimal" and np.all(sol.w == 0)


def test_verbose_prints(capsys):
    p = rng_problem(50, 10, seed=1, kind="wsqrt")
    solve_cd(p, verbose=True)
    assert "[cd]" in capsys.readouterr().out


# -- properties ---------------------------------------------------------------------------------
@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    n=st.integers(5, 40), p=st.integers(2, 40), seed=st.integers(0, 10_000),
    kind=st.sampled_from(["wsqrt", "sqrt", "lasso"]), lam=st.floats(0.01, 2.0),
)
def test_property_status_honest_and_agrees(n, p, seed, kind, lam):
    rng = np.random.default_rng(seed)
    # bounded conditioning: singular values in [0.1, 10]
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    V, _ = np.linalg.qr(rng.standard_normal((p, p)))
    k = min(n, p)
    A = U[:, :k] @ np.diag(rng.uniform(0.1, 10, k)) @ V[:, :k].T
    b = rng.standard_normal(n)
    prob = {"wsqrt": lambda: solvers.WeightedSqrtLasso(A, b), "sqrt": lambda: solvers.SqrtLasso(A, b, lam=lam),
            "lasso": lambda: solvers.Lasso(A, b, lam=lam)}[kind]()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        sol = solvers.solve(prob, solver="cd")
    # status honest ⇒ certificate holds
    if sol.status == "optimal":
        assert solvers.certificate(prob, sol.w, dual=sol.info.get("dual")) <= 1e-10 * sol.objective * (1 + 1e-6)
    assert sol.status == "optimal"  # and on bounded-conditioning problems it always gets there
    ref = clarabel_objective(prob)
    assert sol.objective <= ref + 1e-8 * max(1.0, ref)


# -- regression: the LQR LSTD-Q LASSO of the exact quadratic basis (badly scaled, 4 × 4) ----------
def _lqr_lstdq_lasso_problem():
    """Policy-evaluation problem of LSPI's 2nd iteration (built by cvxlspi; tests may import it)."""
    from cvxlspi import LSPI, collect
    from cvxlspi.bases import Quadratic
    from cvxlspi.envs import LQREnv
    from cvxlspi.evaluation import build_problem

    t = collect(LQREnv(), n_steps=2000, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first = LSPI(Quadratic(1, 1), evaluation="lstdq", regularizer="lasso", lam=1e-2, solver="clarabel",
                     max_iter=1).fit(t)
    return build_problem(t, first.basis_, first.policy(), first.gamma, "lstdq", "lasso", lam=1e-2)


def test_badly_scaled_small_lasso_is_certified_natively():
    # cyclic CD crawls here (objective 0.47 after 2000 sweeps vs 0.077); the active-set
    # finish reaches the optimum, whose certificate sits at its own rounding floor
    p = _lqr_lstdq_lasso_problem()
    assert p.kind == "lasso" and p.A.shape == (4, 4)
    assert np.linalg.cond(p.A) > 1e3
    ref = clarabel_objective(p)
    sol = solve_cd(p)
    assert sol.status in ("optimal", "optimal_inaccurate")
    assert sol.info["stage"] in ("active-set", "support")
    assert sol.iterations < 500
    assert abs(sol.objective - ref) <= 1e-9 * ref
    assert sol.gap <= max(1e-10 * sol.objective, sol.info["certificate_floor"])
    assert sol.info["certificate_floor"] <= 1e-8 * sol.objective  # a floor, not a free pass
