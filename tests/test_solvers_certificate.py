"""The exact certificate of the least-squares kinds (issue 25, item 1).

Without a penalty the certificate is the excess objective ``P(w) − P*`` (the residual's
part in ``range(A)``), not the KKT residual ``Aᵀr``, which bounds it only through
``1/σ_min(A)``. The independent optimum is computed in doubled precision by
:func:`solvers.testing._least_squares_optimum` (Björck's iterative refinement of the
augmented system with compensated, error-free residuals) and every objective is
evaluated by the same compensated residual. On the near-collinear family below it agrees
with an mpmath QR at 80 digits to 2e-16 relative (checked once, outside the suite: mpmath
is not a dependency); float64 ``lstsq`` alone is off by 6e-8, and long-double residuals
(64-bit mantissa) by up to 4e-9.
"""

import warnings

import numpy as np
import pytest

import solvers
from solvers._certificate import excess_objective
from solvers.testing import _exact_residual, _least_squares_optimum


def dd_objective(A, b, w) -> float:
    """``‖b − Aw‖²`` with a compensated residual (exact to rounding of the result)."""
    r = _exact_residual(A, b, np.asarray(w, dtype=np.float64))
    return float(r @ r)


def dd_least_squares(A, b) -> float:
    """``min ‖b − Aw‖²`` in doubled precision."""
    return _least_squares_optimum(A, b)


def near_collinear(seed, eps, n=30, p0=8, k=5):
    """``A = [A0, A0[:, :k] + eps·N]``: k near-duplicate columns (the issue's reproducer at eps = 1e-10)."""
    rng = np.random.default_rng(seed)
    A0 = rng.standard_normal((n, p0))
    A = np.hstack([A0, A0[:, :k] + eps * rng.standard_normal((n, k))])
    return A, rng.standard_normal(n)


def _quiet(problem, name, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        return solvers.solve(problem, name, **options)


# -- the certificate is the excess objective ---------------------------------------------------


@pytest.mark.parametrize(
    "shape,how",
    [((40, 7), "plain"), ((40, 7), "duplicate"), ((40, 7), "zero"), ((7, 7), "plain"), ((5, 12), "plain"),
     ((6, 12), "duplicate-rows"), ((7, 7), "duplicate")],
)
def test_excess_objective_is_the_objective_above_the_minimum(shape, how):
    rng = np.random.default_rng(7)
    A = rng.standard_normal(shape)
    if how == "duplicate":
        A[:, 1] = A[:, 0]
    elif how == "zero":
        A[:, 2] = 0.0
    elif how == "duplicate-rows":
        A[1] = A[0]
    b = rng.standard_normal(shape[0])
    w_star, *_ = np.linalg.lstsq(A, b, rcond=None)
    f_star = float(np.sum((b - A @ w_star) ** 2))
    w = w_star + rng.standard_normal(shape[1])
    ls = solvers.LeastSquares(A, b)
    f = ls.objective(w)
    assert solvers.certificate(ls, w) == pytest.approx(f - f_star, rel=1e-10)
    assert excess_objective(ls, w) == solvers.certificate(ls, w)
    # the norm loss (square-root LASSO at λ = 0): ‖r‖ − ‖r*‖
    sq = solvers.SqrtLasso(A, b, lam=0.0)
    assert solvers.certificate(sq, w) == pytest.approx(np.sqrt(f) - np.sqrt(f_star), rel=1e-9)
    # at the optimum: zero to rounding
    assert solvers.certificate(ls, w_star) <= 1e-12 * max(f_star, 1.0)


def test_excess_objective_refuses_penalized_problems():
    A, b = near_collinear(0, 1e-3)
    with pytest.raises(ValueError, match=r"problem must have no penalty.*got a 'lasso' problem"):
        excess_objective(solvers.Lasso(A, b, lam=1.0), np.zeros(A.shape[1]))
    with pytest.raises(TypeError, match=r"problem must be a solvers.Problem, got ndarray"):
        excess_objective(A, np.zeros(A.shape[1]))


def test_kkt_residual_would_certify_the_issue_reproducer_but_the_excess_does_not():
    """The issue's point: 'optimal' at 31.274-like objectives while lstsq reaches far lower."""
    A, b = near_collinear(0, 1e-10)
    f_star = dd_least_squares(A, b)
    ls = solvers.LeastSquares(A, b)
    # the minimizer of the columns without their perturbations: Aᵀr is round-off, the excess is not
    w = np.zeros(A.shape[1])
    w[:8], *_ = np.linalg.lstsq(A[:, :8], b, rcond=None)
    r = b - A @ w
    assert np.max(np.abs(A.T @ r) / np.linalg.norm(A, axis=0)) < 1e-8 * np.linalg.norm(b)
    assert solvers.certificate(ls, w) == pytest.approx(dd_objective(A, b, w) - f_star, rel=1e-6)
    assert dd_objective(A, b, w) - f_star > 0.1 * f_star


def test_status_scale_without_penalty():
    A, b = near_collinear(0, 1e-3)
    ls = solvers.LeastSquares(A, b)
    nb = float(np.linalg.norm(b))
    assert solvers.certificate_scale(ls, 3.0) == 3.0
    assert solvers.certificate_scale(ls, 0.0) == pytest.approx(1e-4 * nb**2)
    assert solvers.certificate_scale(solvers.SqrtLasso(A, b, lam=0), 0.0) == pytest.approx(1e-4 * nb)


# -- every solver on the near-collinear family -------------------------------------------------

FAMILY = [(seed, eps) for seed in range(4) for eps in (1e-8, 1e-9, 1e-10)]


@pytest.mark.parametrize("seed,eps", FAMILY)
def test_no_wrong_optimal_on_near_collinear_least_squares(seed, eps):
    A, b = near_collinear(seed, eps)
    f_star = dd_least_squares(A, b)
    problems = [solvers.LeastSquares(A, b), solvers.Ridge(A, b, lam=0.0), solvers.Lasso(A, b, lam=0.0),
                solvers.SqrtLasso(A, b, lam=0.0)]
    for problem in problems:
        for name in solvers.available_solvers(problem):
            try:
                sol = _quiet(problem, name)
            except solvers.SolverError as exc:  # named, with what to use instead
                assert name == "osqp" and "solver='closed-form'" in str(exc), (name, exc)
                continue
            if sol.status is not solvers.Status.OPTIMAL:
                continue
            f = dd_objective(A, b, sol.w)
            assert f - f_star <= 1e-7 * f_star, (name, problem.kind, f, f_star)
    # the solvers with a least-squares polish reach the optimum and certify it
    for name in ("clarabel", "closed-form"):
        sol = _quiet(solvers.LeastSquares(A, b), name)
        assert sol.status is solvers.Status.OPTIMAL, name
        assert dd_objective(A, b, sol.w) == pytest.approx(f_star, rel=1e-8), name


@pytest.mark.parametrize("seed,eps", FAMILY)
def test_cd_solves_the_l1_kinds_at_lam_zero_as_least_squares(seed, eps):
    # λ = 0 leaves nothing penalized: cd solves the least-squares problem (SVD) and certifies it,
    # where its active set on the near-singular Gram used to stop after a few steps, far above
    A, b = near_collinear(seed, eps)
    f_star = dd_least_squares(A, b)
    for problem in (solvers.Lasso(A, b, lam=0.0), solvers.SqrtLasso(A, b, lam=0.0)):
        sol = solvers.solve(problem, "cd")
        assert sol.status is solvers.Status.OPTIMAL, problem.kind
        assert sol.info["stage"] == "least-squares"
        assert dd_objective(A, b, sol.w) == pytest.approx(f_star, rel=1e-9), problem.kind


def test_issue_reproducer_is_polished_to_the_optimum():
    A, b = near_collinear(0, 1e-10)
    f_star = dd_least_squares(A, b)
    for name in ("clarabel", "osqp"):
        sol = solvers.solve(solvers.LeastSquares(A, b), name)
        assert sol.status is solvers.Status.OPTIMAL
        assert dd_objective(A, b, sol.w) == pytest.approx(f_star, rel=1e-9)
    # without the polish, Clarabel's interior point stops far above the minimum: demoted, with a warning
    with pytest.warns(solvers.ConvergenceWarning, match=r"\[clarabel\] reported 'optimal'.*certificate"):
        sol = solvers.solve(solvers.LeastSquares(A, b), "clarabel", polish=False)
    assert sol.status is solvers.Status.OPTIMAL_INACCURATE and sol.info["claimed_status"] == "optimal"
    assert sol.gap == pytest.approx(dd_objective(A, b, sol.w) - f_star, rel=1e-6)
