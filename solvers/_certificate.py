"""Optimality certificates, computed the same way for every solver.

The certificate of a point ``w`` is the duality gap ``P(w) − D(u)`` of the loss ×
penalty model (:mod:`solvers._model`) at a dual-feasible point ``u`` (scaled into the
dual domain by the loss and the penalty), an upper bound on ``P(w) − P(w*)``, whenever
the penalty gives a dual with a finite value (an L1 weight > 0 or a ridge weight > 0);
otherwise the KKT residual of the loss. This is the only implementation of the gap in
Python.
"""

from __future__ import annotations

import numpy as np

from ._problems import Problem

__all__ = ["certificate", "dual_point", "certificate_scale", "has_duality_gap"]

_TINY = 1e-300


def has_duality_gap(problem: Problem) -> bool:
    """True when the certificate of ``problem`` is a duality gap (an L1 weight > 0, or a ridge weight > 0).

    Otherwise it is the KKT residual of the smooth loss.
    """
    return problem.penalty.has_gap


def certificate_scale(problem: Problem, objective: float) -> float:
    r"""The scale ``S`` of the status rule ``certificate ≤ tol · S`` (see :func:`solvers.solve`).

    * duality gaps: ``S = max(objective(w), 1e-300)``, so ``tol`` is a *relative*
      duality gap and ``optimal`` implies :math:`f(w) - f^\star \le \mathrm{tol}\cdot f(w)`;
    * KKT residuals (least squares, all weights zero), column-normalized: ``2‖b‖`` for
      the squared loss (``maxᵢ 2|aᵢᵀr|/‖aᵢ‖ ≤ tol·2‖b‖``: the residual is orthogonal to
      every column to relative accuracy ``tol``) and 1 for the norm.

    Parameters
    ----------
    problem : Problem
        The problem the certificate is for.
    objective : float
        The objective ``P(w)`` at the point being certified (used for duality gaps only).

    Returns
    -------
    float
        The scale ``S > 0``.
    """
    if has_duality_gap(problem):
        return max(float(objective), _TINY)
    if problem.loss.degree == 1:
        return 1.0
    return max(2.0 * float(np.linalg.norm(problem.b)), _TINY)


def _project_out(A_Z: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Project ``r`` onto the orthogonal complement of the range of ``A_Z``."""
    if A_Z.shape[1] == 0:
        return r
    coef, *_ = np.linalg.lstsq(A_Z, r, rcond=None)
    return r - A_Z @ coef


def _feasible(problem: Problem, u: np.ndarray) -> np.ndarray:
    """``u`` scaled (and projected) into the dual domain of the loss × penalty."""
    pen = problem.penalty
    fixed = pen.fixed_dual
    if np.any(fixed):
        u = _project_out(problem.A[:, fixed], u)
    s = problem.loss.dual_scale(u, pen.dual_ratio(problem.A.T @ u))
    return u / s if s > 0 else np.zeros_like(u)


def _dual_value(problem: Problem, u: np.ndarray) -> float:
    """``D(u) = bᵀu − L*(u) − R*(Aᵀu)`` at a dual-feasible ``u``."""
    pen = problem.penalty
    value = float(problem.b @ u) - problem.loss.conjugate(u)
    if np.any(pen.ridge > 0):
        value -= pen.conjugate(problem.A.T @ u)
    return value


def dual_point(problem: Problem, w) -> np.ndarray:
    r"""A dual-feasible point built from the residual ``r = b − Aw``.

    The loss's candidate (``r`` for the norm, ``2r`` for the squared loss), with the part
    along the columns that carry no penalty projected out, scaled into the dual domain:
    square-root kinds ``u = r / max(‖r‖, maxᵢ |aᵢᵀr|/λᵢ)``, feasible for
    :math:`\max_u b^\top u` s.t. :math:`\|u\|_2 \le 1,\ |a_i^\top u| \le \lambda_i`;
    squared-loss L1 kind ``θ = 2r·min(1, minᵢ λᵢ/|2aᵢᵀr|)``, feasible for
    :math:`\max_\theta b^\top\theta - \|\theta\|^2/4` s.t. :math:`|a_i^\top\theta| \le \lambda_i`.

    Parameters
    ----------
    problem : Problem
        The problem whose dual the point is feasible for.
    w : array_like of shape (p,)
        The primal point (validated).

    Returns
    -------
    ndarray of shape (n,)
        The dual-feasible point.
    """
    w = problem._check_w(w)
    return _feasible(problem, problem.loss.dual_from_residual(problem.b - problem.A @ w))


def certificate(problem: Problem, w, dual=None, *, refine: bool = False) -> float:
    r"""Optimality certificate of ``w`` for ``problem`` (``≥ 0``; 0 at the optimum).

    Parameters
    ----------
    problem : Problem
    w : array_like of shape (p,)
    dual : array_like of shape (n,), optional
        A candidate dual point offered by the solver (L1 kinds only). It is scaled into
        the dual feasible set by the same rule and the smaller of the two gaps is
        returned. This matters when ``r = b − Aw`` is (numerically) zero: the
        residual-based point is then ``u = 0`` and certifies nothing, while e.g. the
        limit of the smoothed residuals ``r/√(‖r‖² + μ²)`` of a continuation still can.
    refine : bool, default False
        Also try the dual point built from the support and signs of ``w`` (exact at the
        optimum when the support is right; one least-squares solve on the support).
        :func:`solvers.solve` does this before it declares a point not optimal.

    Returns
    -------
    float
        * ``sqrt-lasso``, ``wsqrt-lasso`` (some weight > 0): the duality gap
          :math:`\|r\| + \sum_i\lambda_i|w_i| - b^\top u` with ``u`` from
          :func:`dual_point` (docs/errata.md item 15). It is an upper bound on the
          suboptimality of ``w``; when ``r = 0`` the scaled point is ``u = 0`` and the
          bound is the whole penalty (honest, but loose).
        * ``lasso`` (some weight > 0): the duality gap :math:`P(w) - (b^\top\theta - \|\theta\|^2/4)`.
        * ``ridge`` with ``λ > 0``: the duality gap with the dual
          :math:`b^\top\theta - \|\theta\|^2/4 - \|A^\top\theta\|^2/(4\lambda)` at ``θ = 2r``.
        All the duality gaps are the one gap :math:`P(w) - D(u)` of :mod:`solvers._model`
        (:math:`D(u) = b^\top u - L^*(u) - R^*(A^\top u)`) at the best of the candidates.

        * ``least-squares`` (and every kind with all weights 0): the column-normalized
          KKT residual :math:`\max_i |\partial_i \mathrm{loss}| / \|a_i\|` —
          ``maxᵢ 2|aᵢᵀr|/‖aᵢ‖`` for squared losses, ``maxᵢ |aᵢᵀr|/(‖aᵢ‖‖r‖)`` for the
          unsquared norm (zero columns skipped): invariant to column scaling.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a solvers.Problem, got {type(problem).__name__}")
    return evaluate(problem, w, dual, refine=refine)[1]


def _support_duals(problem: Problem, w: np.ndarray):
    r"""Dual points that are exact at the optimum when ``w`` has the optimal support and signs.

    With ``S`` a support of ``w`` (entries with ``‖aᵢ‖|wᵢ| > τ·max``, for a few
    thresholds ``τ``, plus every zero-weight column), ``P`` the projector on range(A_S)
    and ``s = sign(w_S)``, the optimality conditions fix the dual's part in range(A_S) to
    the minimum-norm solution ``v`` of :math:`A_S^\top v = \lambda_S \odot s` and its part
    orthogonal to it to a multiple of ``(I − P) b`` (because ``(I − P) r = (I − P) b`` for
    every ``w`` supported in ``S``):

    * squared loss: :math:`\theta = v + 2 (I - P) b`;
    * norm loss: :math:`u = v + \sqrt{1 - \|v\|^2}\,(I - P) b / \|(I - P) b\|`.

    Unlike the residual-based point they do not depend on the accuracy of ``w`` on ``S``,
    and they certify optima with a zero residual.
    """
    A, b, pen = problem.A, problem.b, problem.penalty
    mag = np.abs(w) * np.linalg.norm(A, axis=0)
    top = float(mag.max()) if mag.size else 0.0
    fixed = pen.fixed_dual
    seen = set()
    for tau in _SUPPORT_THRESHOLDS:
        S = fixed | (mag > tau * top) if top > 0 else fixed
        key = S.tobytes()
        if key in seen or not np.any(S):
            continue
        seen.add(key)
        A_S = A[:, S]
        t = np.where(fixed[S], 0.0, pen.subgradient_on(np.flatnonzero(S), w))
        try:
            v, *_ = np.linalg.lstsq(A_S.T, t, rcond=None)
            coef, *_ = np.linalg.lstsq(A_S, b, rcond=None)
        except np.linalg.LinAlgError:
            continue
        # (I − P) b at round-off level (b in range(A_S)) is noise: v alone is then the point
        for cand in (problem.loss.complete_dual(v, b - A_S @ coef), v):
            if np.all(np.isfinite(cand)):
                yield cand


_SUPPORT_THRESHOLDS = (1e-13, 1e-10, 1e-8, 1e-6, 1e-4)


def evaluate(problem: Problem, w, dual=None, *, refine: bool = False) -> tuple[float, float]:
    """``(objective(w), certificate(w, dual))`` with one product ``A w`` and one ``Aᵀ r``.

    Used by :func:`solvers.solve` to report the same two numbers for every solver.
    ``refine=True`` also tries the support dual points of :func:`_support_duals` (L1
    penalties; least-squares solves on the support), which :func:`solvers.solve` does
    before it declares a point not optimal.

    The last result is kept on the (immutable) problem with its exact inputs, so that
    :func:`solvers.solve`, judging the point a solver has just certified by this very
    formula, does not repeat the two products with ``A``.
    """
    w = problem._check_w(w)
    d = None if dual is None else np.asarray(dual)
    key = (w.tobytes(), None if d is None else (d.dtype.str, d.shape, d.tobytes()), bool(refine))
    last = problem.__dict__.get(_LAST)
    if last is not None and last[0] == key:
        return last[1]
    out = _evaluate(problem, w, dual, refine)
    object.__setattr__(problem, _LAST, (key, out))
    return out


_LAST = "_solvers_last_evaluation"


def _evaluate(problem: Problem, w: np.ndarray, dual, refine: bool) -> tuple[float, float]:
    A, b, loss, pen = problem.A, problem.b, problem.loss, problem.penalty
    r = b - A @ w
    primal = loss.value(r) + pen.value(w)
    if not pen.has_gap:
        return primal, loss.kkt(A.T @ r, r, np.linalg.norm(A, axis=0))
    candidates = [loss.dual_from_residual(r)]
    if dual is not None:
        cand = np.asarray(dual, dtype=np.float64)
        if cand.shape != (problem.n,) or not np.all(np.isfinite(cand)):
            raise ValueError(f"dual must be a finite array of shape ({problem.n},), got shape {cand.shape}")
        candidates.append(cand)
    gap = min(max(primal - _dual_value(problem, _feasible(problem, u)), 0.0) for u in candidates)
    if refine and gap > 0 and np.any(pen.l1 > 0):
        for u in _support_duals(problem, w):
            gap = min(gap, max(primal - _dual_value(problem, _feasible(problem, u)), 0.0))
    return primal, gap
