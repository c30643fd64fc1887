"""Optimality certificates, computed the same way for every solver.

The certificate of a point ``w`` is the duality gap ``P(w) − D(u)`` of the loss ×
penalty model (:mod:`solvers._model`) at a dual-feasible point ``u`` (scaled into the
dual domain by the loss and the penalty), an upper bound on ``P(w) − P(w*)``, whenever
the penalty gives a dual with a finite value (an L1 weight > 0 or a ridge weight > 0).
Without a penalty (least squares, and every kind with all weights 0) it is the **excess
objective** ``P(w) − P*`` itself, exact up to rounding: the part of the residual in the
range of ``A`` (:func:`excess_objective`), from a rank-revealing factorization. Both are
upper bounds on ``P(w) − P(w*)``. This is the only implementation of the gap in Python.
"""

from __future__ import annotations

import weakref

import numpy as np

import scipy.linalg
import scipy.linalg.lapack as lapack

from ._compress import compress
from ._problems import Problem

__all__ = [
    "certificate", "dual_point", "certificate_scale", "has_duality_gap", "excess_objective", "zero_is_optimal",
    "screened_zeros", "RANK_RTOL",
]

_TINY = 1e-300

#: Relative rank tolerance of :func:`excess_objective`: directions of ``range(A)`` whose
#: singular value is at most ``RANK_RTOL·max(n, p)·σ_max`` are round-off, not range
#: (numpy's ``matrix_rank`` and ``lstsq`` default). It only matters for numerically
#: rank-deficient ``A``: a full-rank factor always uses its whole range.
RANK_RTOL = float(np.finfo(float).eps)

#: Floor of the status scale without a duality gap: ``S = max(P(w), 1e-4·P(0))``
_ZERO_OPTIMUM_FLOOR = 1e-4


def has_duality_gap(problem: Problem) -> bool:
    """True when the certificate of ``problem`` is a duality gap (an L1 weight > 0, or a ridge weight > 0).

    Otherwise it is the excess objective of :func:`excess_objective`.
    """
    return problem.penalty.has_gap


def certificate_scale(problem: Problem, objective: float) -> float:
    r"""The scale ``S`` of the status rule ``certificate ≤ tol · S`` (see :func:`solvers.solve`).

    * duality gaps: ``S = max(objective(w), 1e-300)``, so ``tol`` is a *relative*
      duality gap and ``optimal`` implies :math:`f(w) - f^\star \le \mathrm{tol}\cdot f(w)`;
    * excess objectives (least squares, all weights zero):
      ``S = max(objective(w), 1e-4·f(0))`` (``f(0) = ‖b‖^k``, ``k`` the loss's degree), so
      ``optimal`` implies :math:`f(w) - f^\star \le \mathrm{tol}\cdot\max(f(w), 10^{-4} f(0))`:
      a relative excess, with a floor for optima that (nearly) interpolate ``b``, where
      ``f* = 0`` and no relative accuracy is possible in floating point (a float64 ``w``
      with large entries cannot fit ``b`` beyond ``eps·Σⱼ|wⱼ|‖aⱼ‖``). The floor is the
      one of :func:`solvers.testing.objective_error`.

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
    floor = _ZERO_OPTIMUM_FLOOR * float(np.linalg.norm(problem.b)) ** problem.loss.degree
    return max(float(objective), floor, _TINY)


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

        * ``least-squares`` (and every kind with all weights 0): the excess objective
          :math:`P(w) - P^\star` of :func:`excess_objective` (``‖P_A r‖²`` for the
          squared loss). Unlike the KKT residual ``Aᵀr``, which bounds it only through
          ``1/σ_min(A)``, it is exact whatever the conditioning of ``A``.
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

    Without a penalty the certificate is the excess objective of :func:`excess_objective`
    (a factorization of ``A``, see there) and the objective comes from the same, possibly
    long-double, residual.

    Used by :func:`solvers.solve` to report the same two numbers for every solver.
    ``refine=True`` also tries the support dual points of :func:`_support_duals` (L1
    penalties; least-squares solves on the support), which :func:`solvers.solve` does
    before it declares a point not optimal.

    The last result is kept in the problem's :class:`~solvers.Precomputed` with its exact
    inputs (the problem itself among them), so that :func:`solvers.solve`, judging the point
    a solver has just certified by this very formula, does not repeat the two products with ``A``.
    """
    w = problem._check_w(w)
    d = None if dual is None else np.asarray(dual)
    key = (w.tobytes(), None if d is None else (d.dtype.str, d.shape, d.tobytes()), bool(refine))
    memo = problem.precomputed.get("_last_evaluation", lambda: [None, None, None])
    if memo[0] is not None and memo[0]() is problem and memo[1] == key:
        return memo[2]
    out = _evaluate(problem, w, dual, refine)
    memo[:] = [weakref.ref(problem), key, out]
    return out


def _evaluate(problem: Problem, w: np.ndarray, dual, refine: bool) -> tuple[float, float]:
    A, b, loss, pen = problem.A, problem.b, problem.loss, problem.penalty
    r = b - A @ w
    if not pen.has_gap:
        r = _accurate_residual(problem, w, r)
        return loss.value(r) + pen.value(w), _excess(problem, r)
    primal = loss.value(r) + pen.value(w)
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


def excess_objective(problem: Problem, w) -> float:
    r"""``P(w) − P*`` of a problem without penalty, from the residual's part in ``range(A)``.

    With ``r = b − Aw`` and ``P_A`` the orthogonal projector onto the range of ``A``, every
    minimizer's residual is ``(I − P_A) b = (I − P_A) r``, so

    .. math::

        \|r\|^2 - \|r^\star\|^2 = \|P_A r\|^2, \qquad
        \|r\| - \|r^\star\| = \frac{\|P_A r\|^2}{\|r\| + \sqrt{\|r\|^2 - \|P_A r\|^2}}

    for the squared and the norm loss: the excess objective itself, not a bound through
    ``1/σ_min(A)`` as the KKT residual ``Aᵀr`` is.

    ``‖P_A r‖`` is computed by the cheapest route that is exact for the problem:

    * a well-conditioned ``A`` (the equilibrated Gram matrix has a reciprocal condition
      estimate above 1e-8): for ``n > p``, :math:`\|P_A r\|^2 = g^\top G^{-1} g` with
      ``g = Aᵀr`` and a Cholesky factor of the problem's cached Gram matrix ``G`` (one
      ``O(p³/3)`` factorization); for ``n ≤ p``, a nonsingular ``AAᵀ`` proves
      ``range(A) = ℝⁿ`` and ``P_A r = r``;
    * otherwise a factor with the range of ``A``: for ``n > p`` the Householder QR of
      ``[A, b]`` kept for the problem by :func:`solvers._compress.compress`
      (``A = Q_p R``, ``‖P_A r‖ = ‖P_R Q_pᵀ r‖``; when LAPACK's condition estimate of
      ``R`` exceeds the rank tolerance, ``P_R = I``); then, or for ``n ≤ p`` directly on
      ``A``, a QR factorization with column pivoting (``dgeqp3``, rank-revealing) gives
      the numerical range: the pivots above ``max(n, p)·eps`` times the largest
      (:data:`RANK_RTOL`); what lies along the other directions counts as unreachable.
      Taking a factor as nonsingular can only overstate the excess, never understate it.

    The residual is computed in long double when its float64 rounding
    ``eps·(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)`` exceeds ``1e-7·‖r‖`` (near-collinear columns, where the
    minimizer's entries are huge); the objective reported with it is then accurate too.

    Parameters
    ----------
    problem : Problem
        A problem whose penalty is zero (``not has_duality_gap(problem)``).
    w : array_like of shape (p,)
        The point.

    Returns
    -------
    float
        The excess objective (``≥ 0``).

    Raises
    ------
    ValueError
        ``problem`` has a penalty (its certificate is a duality gap).
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a solvers.Problem, got {type(problem).__name__}")
    if problem.penalty.has_gap:
        raise ValueError(f"problem must have no penalty (all weights 0) for an excess objective, got a {problem.kind!r} problem with a penalty")
    w = problem._check_w(w)
    return _excess(problem, _accurate_residual(problem, w, problem.b - problem.A @ w))


def _range_part(problem: Problem, r: np.ndarray) -> float:
    """``‖P_A r‖`` (see :func:`excess_objective`)."""
    fast = _range_part_fast(problem, r)
    if fast is not None:
        return fast
    A = problem.A
    n, p = A.shape
    tol = RANK_RTOL * max(n, p)
    if n > p:
        comp = compress(problem)
        M, t = comp.M, comp.from_original(r)[0]
    else:
        M, t = A, r
    if M.shape[0] == M.shape[1] and np.all(np.diag(M) != 0) and n > p:
        rcond, info = lapack.dtrcon(M)
        if info == 0 and rcond > tol:
            return float(np.linalg.norm(t))  # R nonsingular: P_R = I
    return _pivoted_range_norm(M, t, tol)


def _pivoted_range_norm(M: np.ndarray, t: np.ndarray, tol: float) -> float:
    """``‖P t‖`` with ``P`` the projector on the numerical range of ``M`` (QR with column pivoting).

    ``M Π = Q R`` (LAPACK ``dgeqp3``); the rank ``k`` counts the diagonal entries of ``R``
    above ``tol·|R₁₁|``, and ``‖P t‖ = ‖(Qᵀt)[:k]‖``.
    """
    m = M.shape[0]
    try:
        qr, _, tau, _, info = lapack.dgeqp3(np.array(M, order="F"))
    except (np.linalg.LinAlgError, ValueError):
        info = -1
    if info != 0:
        return float(np.linalg.norm(t))  # the whole space: an upper bound
    diag = np.abs(np.diag(qr))
    k = int(np.count_nonzero(diag > tol * (diag[0] if diag.size else 0.0)))
    if k == 0:
        return 0.0
    C = np.asfortranarray(t.reshape(m, 1))
    H = qr[:, : tau.size]  # the reflectors (all of qr unless M is wide)
    lwork = int(lapack.dormqr(b"L", b"T", H, tau, C, -1)[1][0])
    out, _, info = lapack.dormqr(b"L", b"T", H, tau, C, max(lwork, 1))
    if info != 0:  # pragma: no cover - LAPACK argument error
        return float(np.linalg.norm(t))
    return float(np.linalg.norm(out[:k, 0]))


#: The fast routes of :func:`_range_part_fast` are taken when the equilibrated Gram
#: matrix has a reciprocal condition estimate above this (``cond(A) ≲ 1e4``): its
#: Cholesky factor then gives ``‖P_A r‖²`` to a relative accuracy of about ``n·eps/rcond``.
_GRAM_RCOND = 1e-8


def _range_part_fast(problem: Problem, r: np.ndarray) -> float | None:
    r"""``‖P_A r‖`` without a rank-revealing factorization where one is not needed, else None.

    Zero columns (``n > p``) or rows (``n ≤ p``) of ``A`` are left out first: they add
    nothing to ``range(A)`` (a zero row ``i`` takes coordinate ``i`` out of it).

    * ``n > p``: :math:`\|P_A r\|^2 = g^\top G^{-1} g` with ``g = Aᵀr`` and a Cholesky
      factor of the problem's cached Gram matrix ``G`` (``O(p³/3)``), when ``G`` is well
      conditioned;
    * ``n = p``: an LU factorization whose reciprocal condition estimate exceeds the rank
      tolerance makes ``A`` nonsingular, so ``P_A r = r`` (and at worst this overstates
      the excess);
    * ``n < p``: a well-conditioned ``AAᵀ`` (Cholesky) makes ``range(A) = ℝⁿ``.

    The Gram matrices are scaled by the inverse square roots of their diagonals first
    (powers of two), so columns (rows) on different scales do not count as ill conditioning.
    """
    A = problem.A
    n, p = A.shape
    if n > p:
        G = problem.gram.G
        nz = np.diag(G) > 0
        K = G if np.all(nz) else G[np.ix_(nz, nz)]
    else:
        nz = np.any(A != 0, axis=1)
        if not np.any(nz):
            return 0.0
        rows = A if np.all(nz) else A[nz]
        if n == p and np.all(nz):
            try:
                lu, _, info = lapack.dgetrf(A)
                if info == 0:
                    rcond, info = lapack.dgecon(lu, float(np.max(np.sum(np.abs(A), axis=0))), norm="1")
                    if info == 0 and rcond > RANK_RTOL * n:
                        return float(np.linalg.norm(r))
            except (np.linalg.LinAlgError, ValueError):
                pass
            return None
        K = rows @ rows.T
    if K.size == 0:
        return 0.0
    d = 2.0 ** -np.round(0.5 * np.log2(np.diag(K)))
    Ks = d[:, None] * K * d[None, :]
    try:
        L, info = lapack.dpotrf(Ks, lower=0, clean=1)
        if info != 0:
            return None
        rcond, info = lapack.dpocon(L, float(np.max(np.sum(np.abs(Ks), axis=0))))
    except (np.linalg.LinAlgError, ValueError):
        return None
    if info != 0 or not rcond > _GRAM_RCOND:
        return None
    if n <= p:
        return float(np.linalg.norm(r[nz]))
    g = A.T @ r
    g = g if np.all(nz) else g[nz]
    y = scipy.linalg.solve_triangular(L, d * g, trans="T", lower=False, check_finite=False)
    return float(np.linalg.norm(y))


def _accurate_residual(problem: Problem, w: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``b − Aw`` again in long double when the rounding of the float64 one matters.

    The float64 residual is off by about ``ε = eps·(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)``: with near-collinear
    columns, where the minimizer has entries far above ``‖b‖/‖aⱼ‖``, that is more than the
    objective's last digits. When ``ε > 1e-7·‖r‖`` the residual (hence the objective and the
    excess) is recomputed with ``np.longdouble`` accumulation (one ``O(np)`` pass without
    BLAS), then rounded to float64.
    """
    if np.finfo(np.longdouble).eps >= np.finfo(np.float64).eps:
        return r  # no extended precision on this platform
    from ._problems import column_squares

    eps = float(np.finfo(np.float64).eps)
    noise = eps * (float(np.linalg.norm(problem.b)) + float(np.sqrt(column_squares(problem)) @ np.abs(w)))
    if not noise > 1e-7 * float(np.linalg.norm(r)):
        return r
    rl = problem.b.astype(np.longdouble) - problem.A.astype(np.longdouble) @ w.astype(np.longdouble)
    return rl.astype(np.float64)


def _excess(problem: Problem, r: np.ndarray) -> float:
    """The excess objective at the residual ``r`` (see :func:`excess_objective`)."""
    e = _range_part(problem, r)
    if problem.loss.degree == 2:
        return e * e
    nr = float(np.linalg.norm(r))
    if nr <= 0:
        return 0.0
    e = min(e, nr)
    rest = max(nr * nr - e * e, 0.0)
    return e * e / (nr + np.sqrt(rest))


def zero_is_optimal(problem: Problem) -> bool:
    r"""True when ``w = 0`` is a minimizer of an L1 problem: ``λ ≥ λ_max``, checked coordinate-wise.

    The subgradient condition at ``w = 0`` (a penalty ``Σλᵢ|wᵢ|`` without ridge part):

    * squared loss ``‖b − Aw‖² + Σλᵢ|wᵢ|``: :math:`|2 a_i^\top b| \le \lambda_i` for every
      ``i`` (for a uniform weight, :math:`\lambda \ge \lambda_{max} = 2\|A^\top b\|_\infty`);
    * norm loss ``‖b − Aw‖ + Σλᵢ|wᵢ|``: :math:`|a_i^\top b| \le \lambda_i \|b\|`
      (:math:`\lambda_{max} = \|A^\top b\|_\infty / \|b\|`), or ``b = 0``.

    At such a problem the duality gap of :func:`certificate` at ``w = 0`` is zero up to
    rounding (the residual-based dual point needs no scaling), so the answer ``w = 0``
    carries its own certificate.

    Parameters
    ----------
    problem : Problem
        Any problem (False unless its penalty is a pure L1 penalty).

    Returns
    -------
    bool
        Whether ``w = 0`` satisfies the optimality conditions.
    """
    pen = problem.penalty
    if np.any(pen.ridge != 0) or not np.any(pen.l1 > 0):
        return False
    b = problem.b
    nb = float(np.linalg.norm(b))
    if nb == 0:
        return True
    corr = np.abs(problem.A.T @ b)
    need = 2.0 * corr if problem.loss.degree == 2 else corr / nb
    return bool(np.all(need <= pen.l1))


def screened_zeros(problem: Problem) -> np.ndarray:
    r"""Coordinates that are zero at every minimizer of an L1 problem (a safe screening rule).

    Every minimizer has ``P(w*) ≤ P(0)``, hence ``‖r*‖ ≤ ‖b‖``. The optimality condition
    ``|∂ᵢ loss| ≤ λᵢ`` holds with equality wherever ``w*ᵢ ≠ 0``; so ``w*ᵢ = 0`` whenever

    * squared loss: :math:`\lambda_i > 2\|a_i\|\,\|b\|` (as :math:`|2a_i^\top r^\star| \le 2\|a_i\|\|b\|`);
    * norm loss: :math:`\lambda_i > \|a_i\|` (as :math:`|a_i^\top u| \le \|a_i\|` for ``‖u‖ ≤ 1``).

    Parameters
    ----------
    problem : Problem
        Any problem (no coordinate is screened without a pure L1 penalty).

    Returns
    -------
    ndarray of bool, shape (p,)
        True where ``w*ᵢ = 0`` is proven.
    """
    pen = problem.penalty
    if np.any(pen.ridge != 0) or not np.any(pen.l1 > 0):
        return np.zeros(problem.p, dtype=bool)
    norms = np.linalg.norm(problem.A, axis=0)
    bound = 2.0 * norms * float(np.linalg.norm(problem.b)) if problem.loss.degree == 2 else norms
    return pen.l1 > bound
