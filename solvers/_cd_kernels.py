r"""Compiled (numba) kernels of the Gram coordinate-descent solver :mod:`solvers.cd`.

Everything here works on the Gram statistics ``G = AᵀA``, ``Atb = Aᵀb``, ``bb = bᵀb``
only; the state of a run is the iterate ``w``, the correlations ``ζ = Aᵀ(b − Aw)`` and
the squared residual ``η = ‖b − Aw‖²`` (thesis eqs. 4.21–4.28, ERRATA items 12–13).

The square-root kinds are minimized in their *smoothed* form

.. math:: F_\mu(w) = \sqrt{\|b - Aw\|_2^2 + \mu^2} + \sum_i \lambda_i |w_i|,

which is the square-root LASSO on the augmented data ``[A; 0]``, ``[b; μ]``. ``μ = 0`` is
the problem itself (ERRATA item 13's corrected Algorithm 1); ``μ > 0`` keeps the loss
differentiable, so cyclic CD cannot stall at a zero residual (ERRATA item 14).

All kernels are ``cache=True`` and ``fastmath=False`` (the duality gap is a difference of
nearly equal numbers; reassociation would break it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["cmin_sqrt", "cmin_sqrt_array", "cd_run", "gram_state", "gram_gap"]

#: return codes of :func:`cd_run`
CONVERGED, MAX_SWEEPS, STALLED = 0, 1, 2


@njit(cache=True, fastmath=False, inline="always")
def _cmin_sqrt(D, beta, g, lam):
    """argmin_x sqrt(α − 2gx + βx²) + λ|x| in terms of D = αβ − g² (ERRATA item 11).

    With u = βr − |g| the stationarity condition gives r̂ = (|g| − λ√(D/(β−λ²)))/β.
    ``r̂ = 0`` iff ``αλ² ≥ g²`` ⇔ ``Dλ² ≥ g²(β − λ²)`` (ERRATA item 10), which also covers
    ``β ≤ λ²``. ``D`` is clipped at 0 (round-off) and so is ``r̂``; ``β = 0`` gives 0.
    """
    if beta <= 0.0:
        return 0.0
    den = beta - lam * lam
    if den <= 0.0:
        return 0.0
    if D < 0.0:
        D = 0.0
    if D * lam * lam >= g * g * den:
        return 0.0
    r = (abs(g) - lam * math.sqrt(D / den)) / beta
    if r <= 0.0:
        return 0.0
    return r if g > 0.0 else -r


@njit(cache=True, fastmath=False)
def cmin_sqrt(alpha, beta, g, lam):
    """Scalar coordinate minimizer from (α, β, g, λ) (α = ‖b̃‖², β = ‖c‖², g = cᵀb̃)."""
    return _cmin_sqrt(alpha * beta - g * g, beta, g, lam)


@njit(cache=True, fastmath=False)
def cmin_sqrt_array(alpha, beta, g, lam, out):
    """Element-wise :func:`cmin_sqrt` over 1-D arrays of equal length."""
    for k in range(out.shape[0]):
        out[k] = _cmin_sqrt(alpha[k] * beta[k] - g[k] * g[k], beta[k], g[k], lam[k])


@njit(cache=True, fastmath=False)
def gram_state(G, Atb, bb, w, zeta):
    """Recompute ``ζ = Atb − Gw`` in place (cost p·nnz(w)) and return ``η = ‖b − Aw‖² ≥ 0``.

    ``η = bb − wᵀAtb − wᵀζ`` (clipped at 0): the form with one fewer cancellation than
    ``bb − 2wᵀAtb + wᵀGw``; its absolute error is still about eps·bb, which is why the
    final certificate is evaluated on ``A`` itself.
    """
    p = w.shape[0]
    for j in range(p):
        zeta[j] = Atb[j]
    for k in range(p):
        wk = w[k]
        if wk != 0.0:
            Gk = G[k]
            for j in range(p):
                zeta[j] -= Gk[j] * wk
    s = bb
    for j in range(p):
        if w[j] != 0.0:
            s -= w[j] * (Atb[j] + zeta[j])
    return s if s > 0.0 else 0.0


@njit(cache=True, fastmath=False)
def gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, idx, m):
    """Duality gap on the coordinates ``idx[:m]`` (all of them: the full problem's gap).

    Returns ``(gap, primal)`` of the smoothed problem (``μ² = mu2``; ``mu2 = 0`` is the
    problem itself). Square-root kinds (ERRATA item 15 on the augmented data):
    dual point ``[r; μ]/s`` with ``s = max(√(η+μ²), maxᵢ |ζᵢ|/λᵢ)`` and
    ``bᵀr = η + wᵀζ``. Squared loss: ``θ = 2r·min(1, minᵢ λᵢ/|2ζᵢ|)``. Coordinates with
    ``λᵢ = 0`` are left out of the scaling (CD makes their ``ζᵢ`` vanish).
    """
    pen = 0.0
    btr = eta
    ratio = 0.0
    for k in range(m):
        i = idx[k]
        wi = w[i]
        if wi != 0.0:
            pen += lam[i] * abs(wi)
            btr += wi * zeta[i]
        if lam[i] > 0.0:
            q = abs(zeta[i]) / lam[i]
            if q > ratio:
                ratio = q
    if sqrt_loss:
        loss = math.sqrt(eta + mu2)
        s = loss if loss > ratio else ratio
        primal = loss + pen
        dual = (btr + mu2) / s if s > 0.0 else 0.0
    else:
        primal = eta + pen
        sc = 1.0
        if 2.0 * ratio > 1.0:
            sc = 1.0 / (2.0 * ratio)
        dual = 2.0 * sc * btr - sc * sc * eta
    gap = primal - dual
    return (gap if gap > 0.0 else 0.0), primal


@njit(cache=True, fastmath=False)
def _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, full):
    """One cyclic pass over ``ws[:m]``; returns the updated ``η``.

    Every time ``w_i`` changes by ``d = w_old − w_new`` (ERRATA item 13, lines 22–25):
    ``η ← η + β_i d² + 2dζ_i`` and ``ζ ← ζ + G[:, i]·d`` — on all p coordinates when
    ``full`` and only on the working set otherwise (the rest is recomputed by the caller).
    """
    p = w.shape[0]
    for k in range(m):
        i = ws[k]
        beta = diag[i]
        if beta <= 0.0:
            continue
        wi = w[i]
        zi = zeta[i]
        g = zi + beta * wi
        if sqrt_loss:
            new = _cmin_sqrt(beta * (eta + mu2) - zi * zi, beta, g, lam[i])
        else:
            # argmin βx² − 2gx + λ|x|: soft-thresholding at λ/2
            t = abs(g) - 0.5 * lam[i]
            new = 0.0
            if t > 0.0:
                new = t / beta if g > 0.0 else -t / beta
        d = wi - new
        if d != 0.0:
            eta = eta + beta * d * d + 2.0 * d * zi
            if eta < 0.0:
                eta = 0.0
            w[i] = new
            Gi = G[i]
            if full:
                for j in range(p):
                    zeta[j] += Gi[j] * d
            else:
                for kk in range(m):
                    j = ws[kk]
                    zeta[j] += Gi[j] * d
    return eta


ANDERSON_K = 5


@njit(cache=True, fastmath=False)
def _objective_ws(G, Atb, bb, lam, x, ws, m, mu2, sqrt_loss, zbuf):
    """Objective at ``x`` (zero outside ``ws[:m]``) and ``ζ`` on the working set in ``zbuf``."""
    for k in range(m):
        zbuf[k] = Atb[ws[k]]
    pen = 0.0
    for kk in range(m):
        j = ws[kk]
        xj = x[j]
        if xj != 0.0:
            pen += lam[j] * abs(xj)
            Gj = G[j]
            for k in range(m):
                zbuf[k] -= Gj[ws[k]] * xj
    eta = bb
    for k in range(m):
        xj = x[ws[k]]
        if xj != 0.0:
            eta -= xj * (Atb[ws[k]] + zbuf[k])
    if eta < 0.0:
        eta = 0.0
    F = (math.sqrt(eta + mu2) if sqrt_loss else eta) + pen
    return F, eta


@njit(cache=True, fastmath=False)
def _anderson(G, Atb, bb, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, full, hist):
    """Try the Anderson-extrapolated point of ``hist`` (K+1 consecutive iterates on ws)."""
    K_ = hist.shape[0] - 1
    U = np.empty((K_, m))
    for k in range(K_):
        for j in range(m):
            U[k, j] = hist[k + 1, j] - hist[k, j]
    M = U @ U.T
    tr = 0.0
    for k in range(K_):
        tr += M[k, k]
    if tr <= 0.0:
        return eta
    for k in range(K_):
        M[k, k] += 1e-10 * tr
    ones = np.ones(K_)
    c = np.linalg.solve(M, ones)
    sc = c.sum()
    if sc == 0.0 or not np.isfinite(sc):
        return eta
    c /= sc
    p = w.shape[0]
    x = w.copy()
    for j in range(m):
        v = 0.0
        for k in range(K_):
            v += c[k] * hist[k + 1, j]
        x[ws[j]] = v
    # current objective (η is tracked incrementally)
    pen = 0.0
    for j in range(m):
        pen += lam[ws[j]] * abs(w[ws[j]])
    F_cur = (math.sqrt(eta + mu2) if sqrt_loss else eta) + pen
    zbuf = np.empty(m)
    F_acc, eta_acc = _objective_ws(G, Atb, bb, lam, x, ws, m, mu2, sqrt_loss, zbuf)
    if not (F_acc < F_cur):
        return eta
    # accept: w ← x, ζ from scratch on the working set (or everywhere when full)
    for j in range(m):
        w[ws[j]] = x[ws[j]]
    if full:
        return gram_state(G, Atb, bb, w, zeta)
    for k in range(m):
        zeta[ws[k]] = zbuf[k]
    return eta_acc


@njit(cache=True, fastmath=False)
def cd_run(G, Atb, bb, diag, lam, w, zeta, mu2, sqrt_loss, tol_rel, max_sweeps, use_ws, inner_max, stall_rel):
    """Coordinate descent with working sets, stopped on the (smoothed) duality gap.

    Outer iterations recompute ``ζ`` and ``η`` exactly from the Gram, evaluate the gap of
    the full problem and stop when it is ``≤ tol_rel·F`` (F: the current objective). With ``use_ws`` they then pick a
    working set (celer/skglm style): the support plus the coordinates with the largest
    scale-free KKT violation ``(|ζᵢ| − ρλᵢ)/√βᵢ``, of size ``max(2·nnz, 10)`` capped
    at p, and run up to ``inner_max`` sweeps on it until its own gap is below
    0.3× the outer one; every ``ANDERSON_K + 1`` sweeps an Anderson extrapolation of the
    iterates is tried and kept only if it lowers the objective. Without ``use_ws`` every sweep covers all p coordinates and the
    gap is checked after each one (the corrected Algorithm 1 with gap stopping).

    A stall (the objective decreased by less than ``stall_rel``·F in 3 consecutive outer
    checks while the gap is above tolerance — what happens at a zero residual, ERRATA
    item 14) returns code ``STALLED``.

    Returns
    -------
    sweeps, eta, gap, primal, code : int, float, float, float, int
    """
    p = w.shape[0]
    all_idx = np.arange(p)
    ws = np.empty(p, dtype=np.int64)
    score = np.empty(p)
    sweeps = 0
    ws_size = 0
    n_stall = 0
    F_prev = np.inf
    while True:
        eta = gram_state(G, Atb, bb, w, zeta)
        gap, F = gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, all_idx, p)
        tol_abs = tol_rel * F
        if gap <= tol_abs:
            return sweeps, eta, gap, F, CONVERGED
        if sweeps >= max_sweeps:
            return sweeps, eta, gap, F, MAX_SWEEPS
        if F > F_prev - stall_rel * abs(F):
            n_stall += 1
            if n_stall >= 3:
                return sweeps, eta, gap, F, STALLED
        else:
            n_stall = 0
        if F < F_prev:
            F_prev = F
        if not use_ws:
            eta = _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, all_idx, p, True)
            sweeps += 1
            continue
        # --- working set -------------------------------------------------------------
        rho = math.sqrt(eta + mu2) if sqrt_loss else 0.5
        nnz = 0
        for i in range(p):
            if diag[i] <= 0.0:
                score[i] = -np.inf
            elif w[i] != 0.0:
                score[i] = np.inf
                nnz += 1
            else:
                score[i] = (abs(zeta[i]) - rho * lam[i]) / math.sqrt(diag[i])
        ws_size = max(2 * nnz, 10)
        if ws_size >= p:
            ws_size = p
            m = p
            for i in range(p):
                ws[i] = i
        else:
            order = np.argsort(-score)
            m = ws_size
            for k in range(m):
                ws[k] = order[k]
            ws[:m].sort()
        full = m == p
        target = 0.3 * gap
        if target < tol_abs:
            target = tol_abs
        hist = np.empty((ANDERSON_K + 1, m))
        for it in range(inner_max):
            eta = _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, full)
            sweeps += 1
            if sweeps >= max_sweeps:
                break
            # Anderson extrapolation of the last K+1 iterates (as in skglm): accepted only
            # if it lowers the objective, so it never hurts
            slot = it % (ANDERSON_K + 1)
            for k in range(m):
                hist[slot, k] = w[ws[k]]
            if slot == ANDERSON_K:
                eta = _anderson(G, Atb, bb, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, full, hist)
            if it % 5 == 4:
                g_in, _ = gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, ws, m)
                if g_in <= target:
                    break


@njit(cache=True, fastmath=False)
def chol(M):
    """Lower Cholesky factor ``L`` of a small SPD matrix (``LLᵀ = M``) and a success flag.

    Single-threaded on purpose: the active-set steps factor many small support Grams,
    where a threaded LAPACK call costs far more in synchronisation than in arithmetic.
    """
    m = M.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return L, False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    return L, True


@njit(cache=True, fastmath=False)
def chol_solve(L, rhs):
    """Solve ``LLᵀx = rhs`` with the factor of :func:`chol`."""
    m = L.shape[0]
    y = rhs.copy()
    for i in range(m):
        t = y[i]
        for k in range(i):
            t -= L[i, k] * y[k]
        y[i] = t / L[i, i]
    for i in range(m - 1, -1, -1):
        t = y[i]
        for k in range(i + 1, m):
            t -= L[k, i] * y[k]
        y[i] = t / L[i, i]
    return y
