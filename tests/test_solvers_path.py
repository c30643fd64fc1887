"""Tests of ``solvers.solve_path`` (solvers/path.py).

Expected values come from independent single solves (each level solved cold on a freshly
built problem) and from the optimality condition at ``lam_max`` (``w = 0`` optimal
exactly there).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import solvers
from solvers.path import SolutionPath, lam_grid, lam_max


def _data(n=60, p=12, seed=0):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, p)) * np.logspace(-1, 1, p)
    return A, A[:, :3] @ [1.0, -2.0, 0.5] + 0.3 * rng.standard_normal(n)


def _fresh(kind, A, b, lam):
    if kind == "lasso":
        return solvers.Lasso(A, b, lam=lam)
    if kind == "sqrt-lasso":
        return solvers.SqrtLasso(A, b, lam=lam)
    if kind == "ridge":
        return solvers.Ridge(A, b, lam=lam)
    return solvers.WeightedSqrtLasso(A, b, weights=lam * solvers.spice_weights(A))


@pytest.mark.parametrize("kind", ["lasso", "sqrt-lasso", "wsqrt-lasso"])
def test_path_matches_independent_cold_solves(kind):
    A, b = _data()
    base = _fresh(kind, A, b, 1.0)
    lams = lam_grid(base, n_lams=8, ratio=1e-2)
    path = solvers.solve_path(base, lams[::-1].copy(), solver="cd")  # increasing order given
    assert isinstance(path, SolutionPath) and len(path) == 8
    assert np.array_equal(path.lams, lams[::-1])
    for lam, sol in zip(path.lams, path):
        ref = solvers.solve(_fresh(kind, A, b, lam), solver="cd")
        assert sol.status == "optimal"
        assert sol.objective == pytest.approx(ref.objective, rel=1e-9)
        assert sol.gap <= 1e-9 * sol.objective


def test_lam_max_is_the_threshold_of_w_zero():
    A, b = _data(seed=1)
    for kind in ("lasso", "sqrt-lasso", "wsqrt-lasso"):
        top = lam_max(_fresh(kind, A, b, 1.0))
        above = solvers.solve(_fresh(kind, A, b, 1.0001 * top), solver="cd")
        below = solvers.solve(_fresh(kind, A, b, 0.98 * top), solver="cd")
        assert np.all(above.w == 0), kind
        assert np.any(below.w != 0), kind


def test_path_shares_the_gram_and_the_arrays():
    A, b = _data(seed=2)
    base = solvers.Lasso(A, b, lam=1.0)
    g = base.gram
    path = solvers.solve_path(base, [1.0, 0.5, 0.1], solver="cd")
    for pr in path.problems:
        assert pr.gram is g and pr.A is base.A and pr.b is base.b
    assert [pr.lam for pr in path.problems] == [1.0, 0.5, 0.1]
    assert base.lam == 1.0  # the input problem is unchanged


def test_ridge_path_with_closed_form_and_duplicates():
    A, b = _data(seed=3)
    path = solvers.solve_path(solvers.Ridge(A, b, lam=1.0), [0.1, 10.0, 0.1], solver="closed-form")
    for lam, sol in zip(path.lams, path):
        w = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ b)
        np.testing.assert_allclose(sol.w, w, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(path.coefs[0], path.coefs[2])


def test_wsqrt_levels_multiply_the_weights():
    A, b = _data(seed=4)
    base = solvers.WeightedSqrtLasso(A, b)
    path = solvers.solve_path(base, [1.0, 0.5])
    np.testing.assert_allclose(path.problems[1].weights, 0.5 * base.weights)
    assert path[0].objective == pytest.approx(solvers.solve(base, "cd").objective, rel=1e-10)


def test_path_with_another_solver_and_options():
    A, b = _data(seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = solvers.solve_path(solvers.Lasso(A, b, lam=1.0), [5.0, 1.0], solver="clarabel")
    ref = solvers.solve_path(solvers.Lasso(A, b, lam=1.0), [5.0, 1.0], solver="cd", tol=1e-12)
    np.testing.assert_allclose(path.objectives, ref.objectives, rtol=1e-8)


@pytest.mark.parametrize(
    "lams, exc, msg",
    [([], ValueError, "non-empty"), ([[1.0]], ValueError, "1-D"), ([1.0, -1.0], ValueError, ">= 0"),
     ([np.nan], ValueError, "finite"), ("abc", TypeError, "lams must be"), ([object()], TypeError, "lams must be")],
)
def test_bad_lams(lams, exc, msg):
    A, b = _data()
    with pytest.raises(exc, match=msg):
        solvers.solve_path(solvers.Lasso(A, b, lam=1.0), lams)


def test_bad_problem_and_solver():
    A, b = _data()
    with pytest.raises(ValueError, match="penalty level"):
        solvers.solve_path(solvers.LeastSquares(A, b), [1.0])
    with pytest.raises(TypeError, match="solvers.Problem"):
        solvers.solve_path("x", [1.0])
    with pytest.raises(ValueError, match="does not support"):
        solvers.solve_path(solvers.Lasso(A, b, lam=1.0), [1.0], solver="closed-form")
    with pytest.raises(ValueError, match="warm_start"):
        solvers.solve_path(solvers.Lasso(A, b, lam=1.0), [1.0], warm_start=np.zeros(3))
    with pytest.raises(ValueError, match="ridge"):
        lam_max(solvers.Ridge(A, b, lam=1.0))
    with pytest.raises(ValueError, match="n_lams"):
        lam_grid(solvers.Lasso(A, b, lam=1.0), n_lams=0)


def test_lam_max_edge_cases():
    A, b = _data()
    assert lam_max(solvers.Lasso(A, np.zeros(A.shape[0]), lam=1.0)) == 0.0
    wts = solvers.spice_weights(A)
    wts[0] = 0.0
    assert lam_max(solvers.WeightedSqrtLasso(A, b, weights=wts)) == np.inf
