r"""The compiled kernels of the coordinate-descent solver :mod:`solvers.cd`, in numba.

Four entry points, called from the stages (:mod:`solvers._cd_stages`) with numpy arrays:

* :func:`cd_epoch` — cyclic coordinate descent on a working set of the Gram statistics
  ``G = AᵀA``, ``Atb = Aᵀb``, ``bb = bᵀb``, with Anderson extrapolation, stopped on the
  working set's duality gap;
* :func:`gram_gap` — the duality gap from the Gram statistics (inside :func:`cd_epoch`, and
  by the stages between epochs);
* :func:`cmin_sqrt_array` — the closed-form coordinate minimizer, element-wise;
* :func:`active_set_run` — the steps of the primal active set, defined with its helpers in
  :mod:`solvers._cd_jit_active` and imported here, so that this module names every kernel.

Each entry point is in one module with every helper it calls: numba's cache keys a function
by the file that defines it, so a change to a helper in another file would not recompile it.
They are ``@njit(cache=True)`` functions: each is compiled on its first call (a process
compiles or loads only the kernels it uses), numba keeps the machine code in its cache and
later processes load it. The stages call each with one set of argument types (float64
C-contiguous arrays, the Gram statistics as read-only views, int64 indices, Python bool and
int scalars), so that each is compiled once. With ``NUMBA_DISABLE_JIT=1`` (numba's switch
for debugging) the same source runs in Python.

The state of a run is the iterate ``w``, the correlations ``ζ = Aᵀ(b − Aw)`` and the
squared residual ``η = ‖b − Aw‖²`` (thesis eqs. 4.21–4.28; docs/errata.md, items 12–13).
The square-root kinds are minimized in their *smoothed* form

.. math:: F_\mu(w) = \sqrt{\|b - Aw\|_2^2 + \mu^2} + \sum_i \lambda_i |w_i|,

the square-root LASSO on the augmented data ``[A; 0]``, ``[b; μ]``; ``μ = 0`` is the
problem itself.

Nothing here calls numpy's linear algebra or sorting (whose compiled implementations
dominate numba's compile time): the working set is chosen by the stages, and the Anderson
step solves its K × K system by a hand-written Cholesky. ``fastmath`` stays off (the duality
gap is a difference of nearly equal numbers).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ._cd_jit_active import AS_TOP, active_set_run

__all__ = ["cd_epoch", "gram_gap", "cmin_sqrt_array", "active_set_run", "ANDERSON_K", "AS_TOP"]

#: iterates combined by one Anderson extrapolation (as in skglm)
ANDERSON_K = 5

# ``error_model="numpy"``: every divisor is tested first, so the ZeroDivisionError branches
# would only be dead code. The helpers are called only from the entry points, never from
# Python: no wrappers for them, and no cache of their own (their code is in the entry's).
_ENTRY = dict(cache=True, error_model="numpy")
_JIT = dict(error_model="numpy", no_cpython_wrapper=True, no_cfunc_wrapper=True)

@njit(**_JIT)
def _check_stats(Atb, diag, lam, p):
    """``Aᵀb``, the column norms² and λ match ``p`` coordinates (the kernels index them without checks)."""
    if Atb.shape[0] != p or diag.shape[0] != p or lam.shape[0] != p:
        raise ValueError("Atb, diag and lam must have the size of w")


@njit(**_JIT)
def _check_gram(G, Atb, diag, lam, p):
    """The Gram statistics match ``p`` coordinates."""
    if G.shape[0] != p or G.shape[1] != p:
        raise ValueError("G must be the p × p Gram matrix of the p coordinates of w")
    _check_stats(Atb, diag, lam, p)


@njit(**_JIT)
def _check_indices(ix, m, p):
    """``ix[:m]`` is a list of coordinates ``0..p−1``."""
    if m < 0 or m > ix.shape[0]:
        raise ValueError("m must be between 0 and the size of the index array")
    for k in range(m):
        if ix[k] < 0 or ix[k] >= p:
            raise ValueError("the indices must be coordinates 0..p-1 of w")


@njit(**_JIT)
def _cmin_sqrt(D, beta, g, lam):
    """argmin_x sqrt(α − 2gx + βx²) + λ|x| in terms of D = αβ − g² (docs/errata.md, item 11).

    With u = βr − |g| the stationarity condition gives r̂ = (|g| − λ√(D/(β−λ²)))/β.
    ``r̂ = 0`` iff ``αλ² ≥ g²`` ⇔ ``Dλ² ≥ g²(β − λ²)`` (item 10), which also covers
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


@njit(**_ENTRY)
def cmin_sqrt_array(alpha, beta, g, lam, out):
    """Element-wise coordinate minimizer from (α, β, g, λ) (α = ‖b̃‖², β = ‖c‖², g = cᵀb̃)."""
    for k in range(out.shape[0]):
        out[k] = _cmin_sqrt(alpha[k] * beta[k] - g[k] * g[k], beta[k], g[k], lam[k])


@njit(**_ENTRY)
def gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, idx, m):
    """Duality gap from the Gram statistics on the coordinates ``idx[:m]`` (all: the problem's gap).

    Returns ``(gap, primal)`` of the smoothed problem (``μ² = mu2``; 0 is the problem itself)
    from ``η = ‖b − Aw‖²`` and ``ζ = Aᵀ(b − Aw)``. Square-root kinds: dual point
    ``[r; μ]/s`` with ``s = max(√(η+μ²), maxᵢ |ζᵢ|/λᵢ)`` and ``bᵀr = η + wᵀζ``. Squared loss:
    ``θ = 2r·min(1, minᵢ λᵢ/|2ζᵢ|)``. The dual points of :func:`solvers.certificate` (which
    evaluates them on ``A``); coordinates with ``λᵢ = 0`` are left out of the scaling.

    :func:`solvers._cd_stages.gram_gap` is the same formula in numpy (for the stages).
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
        sc = 1.0 / (2.0 * ratio) if 2.0 * ratio > 1.0 else 1.0
        dual = 2.0 * sc * btr - sc * sc * eta
    gap = primal - dual
    return (gap if gap > 0.0 else 0.0), primal


@njit(**_JIT)
def _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m):
    """One cyclic pass over ``ws[:m]`` (ζ updated on the working set only); returns η."""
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
        else:  # argmin βx² − 2gx + λ|x|: soft-thresholding at λ/2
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
            for kk in range(m):
                j = ws[kk]
                zeta[j] += Gi[j] * d
    return eta


@njit(**_JIT)
def _anderson(G, Atb, bb, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, hist, x, zbuf, M, c):
    """Anderson extrapolation of the K+1 iterates in ``hist``; kept only if it lowers F."""
    K = hist.shape[0] - 1
    for a in range(K):
        for e in range(a + 1):
            s = 0.0
            for j in range(m):
                s += (hist[a + 1, j] - hist[a, j]) * (hist[e + 1, j] - hist[e, j])
            M[a, e] = s
            M[e, a] = s
    tr = 0.0
    for a in range(K):
        tr += M[a, a]
    if not tr > 0.0:
        return eta
    for a in range(K):
        M[a, a] += 1e-10 * tr
    # in-place Cholesky of M (lower triangle), then M c = 1
    for j in range(K):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        if not s > 0.0:
            return eta
        M[j, j] = math.sqrt(s)
        for i in range(j + 1, K):
            t = M[i, j]
            for k in range(j):
                t -= M[i, k] * M[j, k]
            M[i, j] = t / M[j, j]
    for i in range(K):
        t = 1.0
        for k in range(i):
            t -= M[i, k] * c[k]
        c[i] = t / M[i, i]
    for i in range(K - 1, -1, -1):
        t = c[i]
        for k in range(i + 1, K):
            t -= M[k, i] * c[k]
        c[i] = t / M[i, i]
    sc = 0.0
    for a in range(K):
        sc += c[a]
    if sc == 0.0 or not math.isfinite(sc):
        return eta
    pen = 0.0
    pen_x = 0.0
    for j in range(m):
        v = 0.0
        for a in range(K):
            v += c[a] * hist[a + 1, j]
        i = ws[j]
        x[i] = v / sc
        pen += lam[i] * abs(w[i])
        pen_x += lam[i] * abs(x[i])
        zbuf[j] = Atb[i]
    F_cur = (math.sqrt(eta + mu2) if sqrt_loss else eta) + pen
    # objective at x (zero outside the working set) and ζ on the working set
    for kk in range(m):
        xj = x[ws[kk]]
        if xj != 0.0:
            Gj = G[ws[kk]]
            for k in range(m):
                zbuf[k] -= Gj[ws[k]] * xj
    eta_x = bb
    for k in range(m):
        xj = x[ws[k]]
        if xj != 0.0:
            eta_x -= xj * (Atb[ws[k]] + zbuf[k])
    if eta_x < 0.0:
        eta_x = 0.0
    F_x = (math.sqrt(eta_x + mu2) if sqrt_loss else eta_x) + pen_x
    if not F_x < F_cur:
        return eta
    for k in range(m):
        w[ws[k]] = x[ws[k]]
        zeta[ws[k]] = zbuf[k]
    return eta_x


@njit(**_ENTRY)
def cd_epoch(G, Atb, bb, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, max_sweeps, target):
    """Up to ``max_sweeps`` cyclic sweeps over the working set ``ws[:m]``, in place.

    ``ζ`` and ``η`` must be exact on entry (the driver recomputes them between epochs);
    ``w`` and ``ζ`` on the working set are updated in place (``ζ`` off it is left alone).
    Every ``ANDERSON_K + 1`` sweeps an Anderson extrapolation of the iterates is tried and
    kept only if it lowers the objective; every 5 sweeps the working set's own gap is
    compared with ``target``.

    Returns
    -------
    sweeps, eta : int, float
    """
    p = w.shape[0]
    _check_gram(G, Atb, diag, lam, p)
    if zeta.shape[0] != p:
        raise ValueError("zeta must have the size of w")
    _check_indices(ws, m, p)
    K = ANDERSON_K
    hist, x, zbuf, M, c = np.empty((K + 1, m)), np.empty(p), np.empty(m), np.empty((K, K)), np.empty(K)  # work
    sweeps = 0
    while sweeps < max_sweeps:
        eta = _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m)
        slot = sweeps % (K + 1)
        sweeps += 1
        for k in range(m):
            hist[slot, k] = w[ws[k]]
        if slot == K:
            eta = _anderson(G, Atb, bb, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, hist, x, zbuf, M, c)
        if sweeps % 5 == 0:
            gap, _ = gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, ws, m)
            if gap <= target:
                break
    return sweeps, eta
