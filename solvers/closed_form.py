r"""Closed-form solutions of least squares and ridge regression (registry name ``"closed-form"``).

Least squares
    :math:`\hat w = A^+ b`, computed by ``scipy.linalg.lstsq`` (LAPACK ``gelsd``, SVD
    based). When ``A`` is rank deficient the minimizers form an affine set and this is
    its **minimum-norm** element, refined once by the same solve on the residual when the
    excess objective misses the declared tolerance (``info["refined"]``) (unless that leaves a residual not orthogonal to a
    column, as when column norms span many orders: the columns are then equilibrated
    first and the element of minimum norm of ``diag(‖aᵢ‖)·w`` is returned); ``info["rank"]`` reports the numerical rank
    (singular values below ``max(n, p)·eps·σ_max`` count as zero). Square systems
    (LSTD-Q's ``A = Φᵀ(Φ − γΦ')``) are solved by LU instead when LAPACK's reciprocal
    condition estimate exceeds ``√eps`` (then the solution is unique and equal).
Ridge, λ > 0 (thesis eq. 4.5 with the sign of docs/errata.md item 6)
    :math:`\hat w = (A^\top A + \lambda I)^{-1} A^\top b` by a Cholesky factorization
    of the cached Gram matrix when ``n ≥ p``, and by the equivalent
    :math:`\hat w = A^\top (A A^\top + \lambda I)^{-1} b` when ``n < p`` (an ``n × n``
    factorization). One step of iterative refinement with the residual computed from
    ``A`` (not from the Gram matrix) follows.
Ridge, λ = 0
    Least squares (the same minimum-norm solution).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.linalg

from ._base import BaseSolver
from ._exceptions import SolverError
from ._model import Kind
from ._certificate import certificate_scale, evaluate
from ._problems import LeastSquares, Problem
from ._solution import Solution, Status

__all__ = ["ClosedFormSolver"]


def _gelsd(A: np.ndarray, b: np.ndarray):
    try:
        w, _, rank, _ = scipy.linalg.lstsq(A, b, lapack_driver="gelsd", check_finite=False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SolverError(f"lstsq failed: {exc}", solver="closed-form", raw_status="lstsq-failed") from exc
    return np.asarray(w, dtype=np.float64), int(rank)


class ClosedFormSolver(BaseSolver):
    """Direct solver for ``LeastSquares`` and ``Ridge`` problems.

    ``warm_start`` is accepted and ignored (``info["warm_start"] = "ignored"``); there
    are no options. The declared tolerance ``tol = 1e-10`` (see :class:`~solvers.Solver`)
    is what a backward-stable factorization reaches on moderately conditioned data;
    :func:`solvers.solve` reports ``optimal_inaccurate`` where it is not met.
    """

    name = "closed-form"
    kinds = frozenset({Kind.LEAST_SQUARES.value, Kind.RIDGE.value})
    tol = 1e-10

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        if options:
            raise TypeError(f"closed-form takes no options, got {sorted(options)}")
        if not self.supports(problem):
            raise ValueError(f"closed-form supports {sorted(self.kinds)}, got a {problem.kind!r} problem")
        t0 = time.perf_counter()
        lam = problem.ridge
        info: dict[str, Any] = {"warm_start": "ignored" if warm_start is not None else None}
        if lam > 0:
            try:
                w, method = self._ridge(problem, lam)
            except (np.linalg.LinAlgError, ValueError) as exc:  # LAPACK failed on both routes
                raise SolverError(f"ridge factorization failed: {exc}", solver=self.name, raw_status="LinAlgError") from exc
        else:
            w = self._square_solve(problem) if problem.n == problem.p else None
            if w is not None:
                method = "LU (square, well conditioned)"
                info["rank"] = problem.p
            else:
                w, rank = self._lstsq(problem)
                method = "lstsq (minimum norm)"
                info["rank"] = rank
                w, info["refined"] = self._refine(problem, w)
        info["method"] = method
        if not np.all(np.isfinite(w)):
            raise SolverError("closed form produced non-finite values", solver=self.name, raw_status="non-finite")
        return Solution(
            w=w,
            objective=problem.objective(w),
            status=Status.OPTIMAL,
            solver=self.name,
            iterations=1,
            gap=float("nan"),
            solve_time=time.perf_counter() - t0,
            raw_status=method,
            info=info,
        )

    @staticmethod
    def _square_solve(problem: Problem):
        """LU solve of a square system (LSTD-Q's ``A w = b``) when it is well conditioned.

        About 10× cheaper than the SVD; returns None (→ lstsq, minimum norm) when LAPACK's
        reciprocal condition estimate is below ``√eps``, so the answer never depends on a
        near-singular factorization.
        """
        try:
            lu, piv, info = scipy.linalg.lapack.dgetrf(problem.A)
            if info != 0:
                return None
            anorm = float(np.max(np.sum(np.abs(problem.A), axis=0)))
            rcond, info = scipy.linalg.lapack.dgecon(lu, anorm, norm="1")
            if info != 0 or not rcond > np.sqrt(np.finfo(float).eps):
                return None
            w, info = scipy.linalg.lapack.dgetrs(lu, piv, problem.b)
        except (np.linalg.LinAlgError, ValueError):
            return None
        return np.asarray(w, dtype=np.float64) if info == 0 else None

    def _refine(self, problem: Problem, w: np.ndarray) -> tuple[np.ndarray, bool]:
        """One step of iterative refinement when the excess objective misses the declared tolerance.

        ``w + A⁺(b − Aw)`` (the same SVD solve on the residual) recovers the digits an
        ill-conditioned ``A`` (near-collinear columns) costs the first solve; it is kept
        only if it lowers the certificate.
        """
        F, gap = evaluate(problem, w)
        if not gap > self.tol * certificate_scale(problem, F):
            return w, False
        try:
            step, _ = self._lstsq(LeastSquares(problem.A, problem.residual(w), copy=False))
        except SolverError:
            return w, False
        w2 = w + step
        if not np.all(np.isfinite(w2)):
            return w, False
        F2, gap2 = evaluate(problem, w2)
        if gap2 < gap:
            return w2, True
        evaluate(problem, w)  # the judge of solvers.solve reuses the last evaluation
        return w, False

    @staticmethod
    def _lstsq(problem: Problem):
        A, b = problem.A, problem.b
        w, rank = _gelsd(A, b)
        norms = np.linalg.norm(A, axis=0)
        r = b - A @ w
        pos = norms > 0
        kkt = float(np.max(np.abs(A.T @ r)[pos] / norms[pos])) if np.any(pos) else 0.0
        if kkt > 1e-12 * float(np.linalg.norm(b)):
            # gelsd's rank cut-off is relative to σ_max: with columns over many orders of
            # magnitude it discards small columns that are not round-off. Columns
            # equilibrated (w = D v, D powers of two: exact) put each on its own scale;
            # that solution has the minimum norm of D⁻¹w instead of w.
            d = np.where(pos, 2.0 ** -np.round(np.log2(np.where(pos, norms, 1.0))), 1.0)
            v, rank = _gelsd(A * d, b)
            w = d * v
        return w, rank

    @staticmethod
    def _ridge(problem: Problem, lam: float):
        A, b = problem.A, problem.b
        try:
            if problem.n >= problem.p:
                g = problem.gram
                K = g.G + lam * np.eye(problem.p)
                cf = scipy.linalg.cho_factor(K, lower=True, check_finite=False)
                w = scipy.linalg.cho_solve(cf, g.Atb, check_finite=False)
                # iterative refinement: residual of the normal equations from A, not from G
                res = A.T @ (b - A @ w) - lam * w
                w = w + scipy.linalg.cho_solve(cf, res, check_finite=False)
                return w, "cholesky (AᵀA + λI)"
            K = A @ A.T + lam * np.eye(problem.n)
            cf = scipy.linalg.cho_factor(K, lower=True, check_finite=False)
            alpha = scipy.linalg.cho_solve(cf, b, check_finite=False)
            alpha = alpha + scipy.linalg.cho_solve(cf, b - A @ (A.T @ alpha) - lam * alpha, check_finite=False)
            return A.T @ alpha, "cholesky (AAᵀ + λI)"
        except np.linalg.LinAlgError:
            # λ below round-off of ‖A‖²: solve the equivalent augmented least squares
            aug = np.vstack([A, np.sqrt(lam) * np.eye(problem.p)])
            rhs = np.concatenate([b, np.zeros(problem.p)])
            w, *_ = scipy.linalg.lstsq(aug, rhs, lapack_driver="gelsd", check_finite=False)
            return np.asarray(w), "lstsq ([A; √λ I])"
