"""Optimality certificates, computed the same way for every solver.

The certificate of a point ``w`` is an upper bound on ``objective(w) − objective(w*)``
where a dual-feasible point can be built from the residual (L1 kinds with positive
weights, ridge with ``λ > 0``), and otherwise the KKT residual of the smooth part.
"""

from __future__ import annotations

import numpy as np

from ._problems import Problem

__all__ = ["certificate", "dual_point", "certificate_scale", "has_duality_gap"]

_TINY = 1e-300


def has_duality_gap(problem: Problem) -> bool:
    """True when the certificate of ``problem`` is a duality gap (an L1 weight > 0, or ridge λ > 0).

    Otherwise it is the KKT residual of the smooth loss.
    """
    return (problem.l1 and bool(np.any(problem.weights > 0))) or problem.ridge > 0


def certificate_scale(problem: Problem, objective: float) -> float:
    r"""The scale ``S`` of the status rule ``certificate ≤ tol · S`` (see :func:`solvers.solve`).

    * duality gaps: ``S = max(objective(w), 1e-300)``, so ``tol`` is a *relative*
      duality gap and ``optimal`` implies :math:`f(w) - f^\star \le \mathrm{tol}\cdot f(w)`;
    * KKT residuals (least squares, all weights zero): the largest value the gradient
      of the loss can take at the scale of the data, ``2·maxᵢ‖aᵢ‖·‖b‖`` for the squared
      loss and ``maxᵢ‖aᵢ‖`` for the norm (whose gradient ``Aᵀr/‖r‖`` has unit-free ``r``).
    """
    if has_duality_gap(problem):
        return max(float(objective), _TINY)
    amax = float(np.sqrt(np.max(np.einsum("ij,ij->j", problem.A, problem.A))))
    if problem.sqrt_loss:
        return max(amax, _TINY)
    return max(2.0 * amax * float(np.linalg.norm(problem.b)), _TINY)


def _project_out(A_Z: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Project ``r`` onto the orthogonal complement of the range of ``A_Z``."""
    if A_Z.shape[1] == 0:
        return r
    coef, *_ = np.linalg.lstsq(A_Z, r, rcond=None)
    return r - A_Z @ coef


def _max_ratio(A: np.ndarray, u: np.ndarray, lam: np.ndarray, zero: np.ndarray) -> float:
    """``max_i |a_iᵀu| / λ_i`` over the columns with positive weight (no copy of A when none is zero)."""
    if not np.any(zero):
        return float(np.max(np.abs(A.T @ u) / lam))
    keep = ~zero
    if not np.any(keep):
        return 0.0
    return float(np.max(np.abs(A.T @ u)[keep] / lam[keep]))


def dual_point(problem: Problem, w) -> np.ndarray:
    r"""A dual-feasible point built from the residual ``r = b − Aw``.

    Square-root kinds (ERRATA item 15): ``u = r / max(‖r‖, maxᵢ |aᵢᵀr|/λᵢ)``, feasible
    for :math:`\max_u b^\top u` s.t. :math:`\|u\|_2 \le 1,\ |a_i^\top u| \le \lambda_i`.
    Squared-loss L1 kind: ``θ = 2r·min(1, minᵢ λᵢ/|2aᵢᵀr|)``, feasible for
    :math:`\max_\theta b^\top\theta - \|\theta\|^2/4` s.t. :math:`|a_i^\top\theta| \le \lambda_i`.
    Columns with zero weight must satisfy ``aᵢᵀu = 0``: ``r`` is first projected
    onto the orthogonal complement of their span (a no-op at the optimum).
    """
    w = problem._check_w(w)
    return _dual_from_residual(problem, problem.b - problem.A @ w)


def _dual_from_residual(problem: Problem, r: np.ndarray) -> np.ndarray:
    A = problem.A
    lam = problem.weights
    zero = lam <= 0
    r = _project_out(A[:, zero], r) if np.any(zero) else r
    ratio = _max_ratio(A, r, lam, zero)
    if problem.sqrt_loss:
        scale = max(float(np.linalg.norm(r)), ratio)
        return r / scale if scale > 0 else np.zeros_like(r)
    theta = 2.0 * r
    if ratio > 0:
        theta *= min(1.0, 1.0 / (2.0 * ratio))
    return theta


def _scaled_dual_gap(problem: Problem, w: np.ndarray, u: np.ndarray, primal: float) -> float:
    """Gap at a candidate dual point ``u`` after scaling it into the feasible set."""
    A, b, lam = problem.A, problem.b, problem.weights
    zero = lam <= 0
    if np.any(zero):
        u = _project_out(A[:, zero], u)
    ratio = _max_ratio(A, u, lam, zero)
    if problem.sqrt_loss:
        scale = max(1.0, float(np.linalg.norm(u)), ratio)
        u = u / scale
        return max(primal - float(b @ u), 0.0)
    u = u / max(1.0, ratio)
    return max(primal - float(b @ u - 0.25 * (u @ u)), 0.0)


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
          :func:`dual_point` (ERRATA item 15). It is an upper bound on the
          suboptimality of ``w``; when ``r = 0`` the scaled point is ``u = 0`` and the
          bound is the whole penalty (honest, but loose).
        * ``lasso`` (some weight > 0): the duality gap :math:`P(w) - (b^\top\theta - \|\theta\|^2/4)`.
        * ``ridge`` with ``λ > 0``: the duality gap with the dual
          :math:`b^\top\theta - \|\theta\|^2/4 - \|A^\top\theta\|^2/(4\lambda)` at ``θ = 2r``.
        * ``least-squares`` (and every kind with all weights 0): the KKT residual
          :math:`\|\nabla_w \mathrm{loss}\|_\infty` — ``‖2Aᵀr‖∞`` for squared losses,
          ``‖Aᵀr‖∞/‖r‖`` for the unsquared norm.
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
    A, b, lam = problem.A, problem.b, problem.weights
    mag = np.abs(w) * np.sqrt(np.einsum("ij,ij->j", A, A))
    top = float(mag.max()) if mag.size else 0.0
    seen = set()
    for tau in _SUPPORT_THRESHOLDS:
        S = (lam <= 0) | (mag > tau * top) if top > 0 else (lam <= 0)
        key = S.tobytes()
        if key in seen or not np.any(S):
            continue
        seen.add(key)
        A_S = A[:, S]
        t = np.where(lam[S] > 0, lam[S] * np.sign(w[S]), 0.0)
        try:
            v, *_ = np.linalg.lstsq(A_S.T, t, rcond=None)
            coef, *_ = np.linalg.lstsq(A_S, b, rcond=None)
        except np.linalg.LinAlgError:
            continue
        e = b - A_S @ coef
        if problem.sqrt_loss:
            ne = float(np.linalg.norm(e))
            u = v + (np.sqrt(max(1.0 - float(v @ v), 0.0)) / ne) * e if ne > 0 else v
        else:
            u = v + 2.0 * e
        # (I − P) b at round-off level (b in range(A_S)) is noise: v alone is then the point
        for cand in (u, v):
            if np.all(np.isfinite(cand)):
                yield cand


_SUPPORT_THRESHOLDS = (1e-13, 1e-10, 1e-8, 1e-6, 1e-4)


def evaluate(problem: Problem, w, dual=None, *, refine: bool = False) -> tuple[float, float]:
    """``(objective(w), certificate(w, dual))`` with one product ``A w`` and one ``Aᵀ r``.

    Used by :func:`solvers.solve` to report the same two numbers for every solver.
    ``refine=True`` also tries the support dual point of :func:`_support_duals` (L1 kinds;
    one least-squares solve on the support), which :func:`solvers.solve` does before it
    declares a point not optimal.
    """
    w = problem._check_w(w)
    A, b = problem.A, problem.b
    r = b - A @ w
    loss = float(np.linalg.norm(r)) if problem.sqrt_loss else float(r @ r)
    primal = loss + float(problem.weights @ np.abs(w) + problem.ridge * (w @ w))
    if problem.l1 and np.any(problem.weights > 0):
        u = _dual_from_residual(problem, r)
        value = float(b @ u) if problem.sqrt_loss else float(b @ u - 0.25 * (u @ u))
        gap = max(primal - value, 0.0)
        if dual is not None:
            cand = np.asarray(dual, dtype=np.float64)
            if cand.shape != (problem.n,) or not np.all(np.isfinite(cand)):
                raise ValueError(f"dual must be a finite array of shape ({problem.n},), got shape {cand.shape}")
            gap = min(gap, _scaled_dual_gap(problem, w, cand, primal))
        if refine and gap > 0:
            for cand in _support_duals(problem, w):
                gap = min(gap, _scaled_dual_gap(problem, w, cand, primal))
        return primal, gap
    if problem.ridge > 0:
        theta = 2.0 * r
        At = A.T @ theta
        value = float(b @ theta - 0.25 * (theta @ theta) - (At @ At) / (4.0 * problem.ridge))
        return primal, max(primal - value, 0.0)
    grad = A.T @ r
    if problem.sqrt_loss:
        nr = float(np.linalg.norm(r))
        return primal, (float(np.max(np.abs(grad)) / nr) if nr > 0 else 0.0)
    return primal, float(2.0 * np.max(np.abs(grad)))
