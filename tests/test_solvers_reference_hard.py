"""The reference and OSQP on valid problems they used to fail (issue 25, items 2 and 3).

* column-scaled LASSO (column norms over 1e±8) at 0.1·λ_max: Clarabel raised
  ``DualInfeasible``;
* ``λ ≥ λ_max``: ``w = 0`` is optimal (exact subgradient condition, the duality gap at
  ``w = 0`` is zero); Clarabel raised, OSQP said "problem non convex";
* ``p ≫ n`` least squares: solved on ``range(Aᵀ)`` (``n`` variables instead of ``p``);
* ``cd+clarabel`` returns the best-certified of its stages and warns when none certifies.

Expected values come from independent routes: the long-double dual bound of a LASSO
(any dual-feasible point bounds the optimum from below), ``numpy.linalg.lstsq``'s
minimum-norm solution, the subgradient condition at ``w = 0`` written out here.
"""

import warnings

import numpy as np
import pytest

import solvers
from solvers import testing
from solvers._certificate import screened_zeros, zero_is_optimal

LD = np.longdouble


def _quiet(problem, name, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", solvers.ConvergenceWarning)
        return solvers.solve(problem, name, **options)


def column_scaled(seed, kind="lasso", frac=0.1, n=20, p=10):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, p)) * 10.0 ** rng.uniform(-8, 8, p)
    b = rng.standard_normal(n)
    corr = float(np.max(np.abs(A.T @ b)))
    if kind == "lasso":
        return solvers.Lasso(A, b, lam=frac * 2.0 * corr)  # λ_max = 2‖Aᵀb‖∞ for ‖b − Aw‖² + λ‖w‖₁
    return solvers.SqrtLasso(A, b, lam=frac * corr / float(np.linalg.norm(b)))  # λ_max = ‖Aᵀb‖∞/‖b‖


def dual_lower_bound(problem, points) -> float:
    """The weak-duality bound of :func:`solvers.testing.dual_lower_bound` from the residuals of ``points``."""
    A, b = np.asarray(problem.A, LD), np.asarray(problem.b, LD)
    return testing.dual_lower_bound(problem, [b - A @ np.asarray(w, LD) for w in points])


@pytest.mark.parametrize("kind", ["lasso", "sqrt-lasso"])
@pytest.mark.parametrize("seed", range(9))
def test_clarabel_solves_column_scaled_lasso(kind, seed):
    problem = column_scaled(seed, kind)
    ref = solvers.solve(problem, "clarabel")
    cd = solvers.solve(problem, "cd")
    assert ref.status is solvers.Status.OPTIMAL and cd.status is solvers.Status.OPTIMAL
    lo = dual_lower_bound(problem, [ref.w, cd.w, np.zeros(problem.p)])
    assert ref.objective - lo <= 1e-8 * ref.objective
    assert ref.objective == pytest.approx(cd.objective, rel=1e-8)
    if kind == "lasso":
        sol = solvers.solve(problem, "osqp")
        assert sol.status is solvers.Status.OPTIMAL and sol.objective - lo <= 1e-6 * sol.objective


def test_screening_only_removes_coordinates_that_are_zero():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((30, 12)) * np.array([1e-3] * 4 + [1.0] * 8)
    b = rng.standard_normal(30)
    problem = solvers.Lasso(A, b, lam=0.5 * 2 * float(np.max(np.abs(A.T @ b))))
    zero = screened_zeros(problem)
    # the rule: λ > 2‖aᵢ‖‖b‖ ⇒ wᵢ* = 0
    assert np.array_equal(zero, problem.lam > 2 * np.linalg.norm(A, axis=0) * np.linalg.norm(b))
    assert zero[:4].all() and not zero[4:].any()
    sol = solvers.solve(problem, "cd")
    assert sol.status is solvers.Status.OPTIMAL and np.all(sol.w[zero] == 0)
    ref = solvers.solve(problem, "clarabel")
    assert "screened 4 of 12" in ref.info["reduction"] and ref.objective == pytest.approx(sol.objective, rel=1e-9)


@pytest.mark.parametrize("kind", ["lasso", "sqrt-lasso"])
@pytest.mark.parametrize("frac", [1.0 + 1e-9, 1e3, 1e20, 1e60])
def test_lambda_above_lambda_max_gives_zero(kind, frac):
    problem = column_scaled(1, kind, frac=frac)
    assert zero_is_optimal(problem)
    f0 = problem.objective(np.zeros(problem.p))
    for name in solvers.available_solvers(problem):
        sol = solvers.solve(problem, name)
        assert sol.status is solvers.Status.OPTIMAL, name
        assert np.all(sol.w == 0) and sol.objective == f0, name
        assert sol.gap <= 1e-14 * f0, name
        if name in ("clarabel", "osqp"):
            assert sol.raw_status == "w = 0 (lam >= lam_max)" and sol.iterations == 0


@pytest.mark.parametrize("kind", ["lasso", "sqrt-lasso"])
def test_lambda_just_below_lambda_max_is_not_zero(kind):
    problem = column_scaled(1, kind, frac=1.0 - 1e-6)
    assert not zero_is_optimal(problem)
    sol = solvers.solve(problem, "clarabel")
    assert sol.status is solvers.Status.OPTIMAL and np.any(sol.w != 0)
    assert sol.objective < problem.objective(np.zeros(problem.p))


def test_lambda_max_on_tiny_data_after_rescaling():
    rng = np.random.default_rng(5)
    A, b = 1e-200 * rng.standard_normal((15, 6)), rng.standard_normal(15)
    problem = solvers.Lasso(A, b, lam=1e-150)  # λ_max = 2‖Aᵀb‖∞ ≈ 1e-199
    for name in solvers.available_solvers(problem):
        sol = solvers.solve(problem, name)
        assert sol.status is solvers.Status.OPTIMAL and np.all(sol.w == 0), name


@pytest.mark.parametrize("make", [
    lambda A, b: solvers.LeastSquares(A, b),
    lambda A, b: solvers.Lasso(A, b, lam=0.0),
    lambda A, b: solvers.Ridge(A, b, lam=0.0),
])
def test_wide_least_squares_is_solved_on_the_row_space(make):
    rng = np.random.default_rng(6)
    A, b = rng.standard_normal((20, 3000)), rng.standard_normal(20)
    problem = make(A, b)
    w_min, *_ = np.linalg.lstsq(A, b, rcond=None)  # the minimum-norm minimizer
    for name in ("clarabel", "osqp", "cd+clarabel"):
        if not solvers.get_solver(name).supports(problem):
            continue
        sol = solvers.solve(problem, name)
        assert sol.status is solvers.Status.OPTIMAL, name
        assert sol.objective <= 1e-20 * float(b @ b), name
        assert np.linalg.norm(sol.w - w_min) <= 1e-8 * np.linalg.norm(w_min), name
        if name != "cd+clarabel":
            assert sol.info["reduction"] == "range(A^T)"


def test_wide_ridge_on_the_row_space_matches_the_closed_form():
    rng = np.random.default_rng(7)
    A, b = rng.standard_normal((15, 2000)), rng.standard_normal(15)
    problem = solvers.Ridge(A, b, lam=0.3)
    w = A.T @ np.linalg.solve(A @ A.T + 0.3 * np.eye(15), b)  # the dual form of the ridge solution
    for name in ("clarabel", "osqp"):
        sol = solvers.solve(problem, name)
        assert sol.status is solvers.Status.OPTIMAL and sol.info["reduction"] == "range(A^T)"
        assert sol.w == pytest.approx(w, rel=1e-7, abs=1e-9 * np.abs(w).max())


def test_backend_failure_says_why_and_what_to_use(monkeypatch):
    import clarabel

    class Failing:
        def __init__(self, *args):
            pass

        def solve(self):
            class Res:
                status = "DualInfeasible"
                x = [0.0]
                z = [0.0]
                iterations = 3

            return Res()

    monkeypatch.setattr(clarabel, "DefaultSolver", Failing)
    problem = column_scaled(0, "lasso", frac=0.5, p=4)
    problem = solvers.Lasso(problem.A[:, :4] / np.linalg.norm(problem.A[:, :4], axis=0), problem.b, lam=0.1)
    with pytest.raises(solvers.SolverError, match=r"always feasible and bounded is a numerical failure.*use solver='cd'") as info:
        solvers.solve(problem, "clarabel")
    assert info.value.raw_status == "DualInfeasible"


# -- the composite is never worse than its parts ---------------------------------------------


def _near_interpolating(seed):
    """A square, badly column-scaled square-root LASSO whose b is nearly in range(A)."""
    from solvers.testing import _bounded_gaussian

    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 12))
    A = _bounded_gaussian(rng, n, n) * 10.0 ** rng.uniform(-4, 4, n) * 10.0 ** rng.uniform(-3, 3)
    b = A @ rng.standard_normal(n) + 10.0 ** rng.uniform(-16, -8) * rng.standard_normal(n)
    frac = 10.0 ** rng.uniform(-6, -1)
    return solvers.SqrtLasso(A, b, lam=frac * float(np.max(np.abs(A.T @ b))) / float(np.linalg.norm(b)))


_RANK = {solvers.Status.OPTIMAL: 0, solvers.Status.OPTIMAL_INACCURATE: 1, solvers.Status.MAX_ITER: 2, solvers.Status.ERROR: 3}


@pytest.mark.parametrize("seed", [1, 13, 19, 37, 40, 46, 49])
def test_composite_is_never_worse_than_its_parts(seed):
    """Status at least the best of "cd" and "clarabel"; if not optimal, the smallest certificate, and a warning."""
    problem = _near_interpolating(seed)
    parts = {name: _quiet(problem, name) for name in ("cd", "clarabel")}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = solvers.solve(problem, "cd+clarabel")
    assert _RANK[sol.status] <= min(_RANK[p.status] for p in parts.values())
    assert [s["stage"] for s in sol.info["stages"]][:1] == [parts["cd"].info["stage"]]
    if sol.status is not solvers.Status.OPTIMAL:
        rel = sol.gap / sol.info["certificate_scale"]
        for name, part in parts.items():
            assert rel <= 1.01 * part.gap / part.info["certificate_scale"] + 1e-15, name
        assert any(issubclass(w.category, solvers.ConvergenceWarning) and "cd+clarabel" in str(w.message) for w in caught)
    else:
        assert sol.gap <= sol.info["tol"] * sol.info["certificate_scale"]
