r"""The support finish of :mod:`solvers.cd`: the exact minimizer on a support and its signs.

With support ``S`` and signs ``s`` (``c = λ_S ⊙ s``), the smooth objective on the face has a
closed form from the Cholesky factor of :math:`G_{SS}` (:func:`_restricted`); the finish
(:func:`support_finish`, :func:`gram_finish`) takes it from the current iterate and refines
it on ``A`` (iterative refinement, Newton steps), and :func:`finish_and_consider` certifies
the result. The factor helpers (:func:`_factor`, :func:`_append`) also give the active set
(:mod:`solvers._cd_active`) the factor of its first face.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from ._cd_state import State

__all__ = ["support_finish", "gram_finish", "finish_and_consider"]


def _factor(G_SS):
    """Upper Cholesky factor (Fortran order, for LAPACK) of ``G_SS`` or None when singular.

    Singular means a column (numerically) in the span of the ones before it:
    ``Rₖₖ ≤ 1e-7·√Gₖₖ`` (``Rₖₖ/‖aₖ‖`` is the sine of the angle between ``aₖ`` and the
    span of the previous columns). The test is invariant to column scaling, as the
    accuracy of the factorization is (van der Sluis): SPICE-weighted problems have column
    norms over many orders (RBF features far from the data), and a test on ``Rₖₖ/maxⱼRⱼⱼ``
    would reject well-conditioned supports for their scaling alone.
    """
    if G_SS.shape[0] == 0:
        return np.zeros((0, 0), order="F")
    diag = np.abs(np.diag(G_SS))
    # G_SS is symmetric: its transpose is the Fortran-ordered copy LAPACK wants (potrf
    # called directly, as potrs in _cho_solve: scipy's wrapper costs as much as the factor)
    R, info = lapack.dpotrf(G_SS.T, lower=0, clean=1, overwrite_a=0)
    if info != 0 or not np.all(np.abs(np.diag(R)) > 1e-7 * np.sqrt(diag)):
        return None
    return R


def _cho_solve(R, rhs):
    """``G_SS⁻¹ rhs`` from the upper factor ``R`` (LAPACK potrs called directly: the stages
    solve with the factor at every step, and scipy's wrappers cost as much as the solve)."""
    if R.shape[0] == 0:
        return np.zeros(rhs.shape)
    return lapack.dpotrs(R, rhs, lower=0)[0]


def _append(st: State, R, S, J):
    """The factor of ``G`` on ``S`` followed by the columns ``J`` that are not (numerically)
    in the span of the columns before them, in order: ``(R', accepted mask over J)``.

    One block solve :math:`X = R^{-\top} G_{SJ}` and the Schur complement
    :math:`C = G_{JJ} - X^\top X`, then an incremental factorization of ``C`` that skips
    column ``t`` when its new pivot is ``d² ≤ 1e-10·G_tt`` — the same test, column by
    column, as appending them one at a time.
    """
    m, k = S.size, J.size
    if m:
        X = lapack.dtrtrs(R, st.block(S, J), lower=0, trans=1)[0]
        C = st.block(J, J) - X.T @ X
    else:
        X, C = np.zeros((0, k)), st.block(J, J)
    U = np.zeros((k, k), order="F")
    acc = np.zeros(k, dtype=bool)
    a = 0
    for t in range(k):
        if a:
            u = lapack.dtrtrs(U[:a, :a], C[acc, t], lower=0, trans=1)[0]
            d2 = C[t, t] - float(u @ u)
        else:
            u, d2 = None, C[t, t]
        if not d2 > 1e-10 * st.diag[J[t]]:
            continue
        if a:
            U[:a, a] = u
        U[a, a] = math.sqrt(d2)
        acc[t] = True
        a += 1
    if not a:
        return R, acc
    R2 = np.zeros((m + a, m + a), order="F")
    R2[:m, :m] = R
    R2[:m, m:] = X[:, acc]
    R2[m:, m:] = U[:a, :a]
    return R2, acc


def _restricted(st: State, R, S, c, why: bool = False):
    """Minimizer of the smooth objective on support ``S`` with linear penalty ``c = λ_S ⊙ s``
    (Gram only), or None when it is unbounded on the span or (nearly) interpolates
    (``why=True``: a pair ``(x or None, "ok" | "unbounded" | "interpolates")``)."""
    rhs = np.column_stack([st.Atb[S], c])
    sol = _cho_solve(R, rhs)
    x_ls, z = sol[:, 0], sol[:, 1]
    x, reason = None, "ok"
    if not st.sqrt:
        x = x_ls - 0.5 * z
    else:
        beta2 = st.bb - float(st.Atb[S] @ x_ls)
        nu2 = float(c @ z)
        if not nu2 < 1.0:
            reason = "unbounded"
        elif not beta2 > 1e-12 * st.bb:
            reason = "interpolates"
        else:
            x = x_ls - np.sqrt(beta2 / (1.0 - nu2)) * z
    return (x, reason) if why else x


def _signs(st: State, S, w):
    """Linear penalty ``λ_S ⊙ sign(w_S)`` (0 on unpenalized coordinates)."""
    return st.lam[S] * np.sign(w[S])


def _truncate(wS, x, pen):
    """Step from ``wS`` towards ``x`` stopped at the first sign change of a penalized coordinate.

    Returns ``(y, crossed)``: the point and whether the step was cut (the crossing
    coordinates are then exactly 0). The objective is convex and decreasing along the
    segment up to there (its minimum on the sign pattern's span is at ``x``).
    """
    bad = pen & (x * np.sign(wS) <= 0) & (wS != 0)
    if not np.any(bad):
        return x, False
    steps = wS[bad] / (wS[bad] - x[bad])
    t = float(np.min(steps))
    y = wS + t * (x - wS)
    y[np.flatnonzero(bad)[steps <= t * (1 + 1e-12)]] = 0.0
    y[pen & (y * np.sign(wS) < 0)] = 0.0
    return y, True


def gram_finish(st: State, steps: int = 2):
    r"""The support finish from the Gram only (square-root kinds), or None.

    The closed form on the support and signs of ``st.w``, then up to ``steps`` Newton
    steps on :math:`\sqrt{bb - 2x^\top A_S^\top b + x^\top G_{SS}x} + c^\top x`
    (Sherman–Morrison on the Cholesky factor), kept while the Gram objective decreases.
    None when a sign would flip, the support system is singular or the optimum (nearly)
    interpolates — there the Gram's cancellation is too coarse and :func:`support_finish`
    refines on ``A``. Never trusted: the caller certifies it on ``A``.
    """
    w = st.w
    S = np.flatnonzero(w)
    if S.size == 0 or not st.sqrt or np.any(st.free[S]) or np.any(st.free):
        return None
    GS = st.block(S, S)
    R = _factor(GS)
    if R is None:
        return None
    sgn = np.sign(w[S])
    c = st.lam[S] * sgn
    x = _restricted(st, R, S, c)
    if x is None or np.any(x * sgn <= 0):
        return None
    AtbS = st.Atb[S]

    def F(xx):
        zeta = AtbS - GS @ xx
        eta = max(st.bb - float(xx @ (AtbS + zeta)), 0.0)
        return np.sqrt(eta) + float(c @ xx), zeta, eta

    f0, zeta, eta = F(x)
    for _ in range(steps):
        rho = np.sqrt(eta)
        if not rho > 1e-6 * np.sqrt(st.bb):
            return None
        x_new = _newton_step(R, x, c, zeta / rho, rho)
        if x_new is None or np.any(x_new * sgn <= 0):
            break
        f1, z1, e1 = F(x_new)
        if not f1 < f0:
            break
        x, f0, zeta, eta = x_new, f1, z1, e1
    cand = np.zeros(w.size)
    cand[S] = x
    return cand


def _newton_step(R, x, c, q, rho):
    """One Newton step on ``‖r‖ + cᵀx`` with ``q = A_Sᵀr/‖r‖`` and ``rho = ‖r‖``: the Hessian
    ``(G_SS − qqᵀ)/ρ`` inverted by Sherman–Morrison on the Cholesky factor ``R`` of ``G_SS``.
    None when ``1 − qᵀG_SS⁻¹q`` is not positive (the step is undefined)."""
    sol = _cho_solve(R, np.column_stack([c - q, q]))
    Gi_g, Gi_q = sol[:, 0], sol[:, 1]
    den = 1.0 - float(q @ Gi_q)
    if not den > 1e-14:
        return None
    return x - rho * (Gi_g + Gi_q * (float(q @ Gi_g) / den))


def _newton_polish(st: State, R, AS, x, c, steps=2):
    """Newton steps on the support with residuals from ``A`` (accuracy beyond the Gram).

    Gradient ``−A_Sᵀr/‖r‖ + c``, Hessian ``(G_SS − ζζᵀ/‖r‖²)/‖r‖`` inverted by
    Sherman–Morrison on the Cholesky factor of ``G_SS``; a step is kept only if the exact
    objective decreases.
    """
    b = st.problem.b

    def F(xx):
        r = b - AS @ xx
        return float(np.linalg.norm(r)) + float(c @ xx), r

    f0, r = F(x)
    for _ in range(steps):
        rho = float(np.linalg.norm(r))
        if rho <= 0:
            break
        x_new = _newton_step(R, x, c, AS.T @ r / rho, rho)
        if x_new is None:
            break
        f1, r1 = F(x_new)
        if not f1 < f0:
            break
        x, f0, r = x_new, f1, r1
    return x


def support_finish(st: State, u_mu=None):
    """Exact minimizer on the support and signs of ``st.w``, refined on ``A``.

    Returns ``(candidate, duals, truncated)`` or None (singular support system, or
    unbounded on its span). ``truncated``: a sign would flip, so the candidate is the
    point where the segment from ``st.w`` first crosses zero. At a (near) zero residual
    the dual points that survive ``r → 0`` are offered (the interpolation dual
    :math:`A_S G_{SS}^{-1}(\\lambda_S\\odot s)`, plus the part of the smoothed residual
    ``u_mu`` orthogonal to range(A_S)).
    """
    w = st.w
    S = np.flatnonzero(w)
    if S.size == 0:
        return None
    b = st.problem.b
    c = _signs(st, S, w)
    pen = ~st.free[S]
    R = _factor(st.block(S, S))
    if R is None:
        return None
    AS = st.columns(S)

    def solve2(M):
        return _cho_solve(R, M)

    duals: list = [None]
    if st.sqrt:
        x_ls = solve2(st.Atb[S])
        # iterative refinement on A itself: β = ‖b − A_S x_LS‖ must not come from the
        # Gram's cancellation
        r0 = b - AS @ x_ls
        x_ls += solve2(AS.T @ r0)
        r0 = b - AS @ x_ls
        beta = float(np.linalg.norm(r0))
        z = solve2(c)
        nu2 = float(c @ z)
        if not nu2 < 1.0:
            return None
        x = x_ls - (beta / np.sqrt(1.0 - nu2)) * z
        if beta > 1e-6 * np.sqrt(st.bb):
            x = _newton_polish(st, R, AS, x, c)
        else:
            v = AS @ z
            duals.append(v)
            if beta > 0:
                duals.append(v + np.sqrt(1.0 - nu2) * r0 / beta)
            if u_mu is not None:
                duals.append(v + (u_mu - AS @ solve2(AS.T @ u_mu)))
    else:
        x = solve2(st.Atb[S] - 0.5 * c)
        for _ in range(2):  # iterative refinement with residuals from A
            x += solve2(AS.T @ (b - AS @ x) - 0.5 * c)
    y, truncated = _truncate(w[S], x, pen)
    cand = np.zeros(w.size)
    cand[S] = y
    return cand, duals, truncated


def finish_and_consider(st: State, stage: str, u_mu=None) -> bool:
    """Support finish from ``st.w``; certify it; keep it as the iterate if it is no worse."""
    if st.sqrt and st.mu == 0.0:
        cand = gram_finish(st)
        if cand is not None and (st.certify_on_gram(cand, stage) or st.consider(cand, None, stage)):
            st.w = cand
            return True
    fin = support_finish(st, u_mu)
    if fin is None:
        return False
    cand, duals, truncated = fin
    if st.consider(cand, duals if not truncated else [None], stage):
        st.w = cand
        return True
    if st.problem.objective(cand) <= st.problem.objective(st.w):
        st.w = cand
    return False

