r"""The numba source of the coordinate-descent kernels of :mod:`solvers.cd`.

Imported only to compile them, once per installation: :mod:`solvers._cd_kernels` keeps the
machine code of the C entry points at the end of this file on disk and calls it without
numba. Three functions:

* :func:`cd_epoch` — cyclic coordinate descent on a working set of the Gram statistics
  ``G = AᵀA``, ``Atb = Aᵀb``, ``bb = bᵀb``, with Anderson extrapolation, stopped on the
  working set's duality gap;
* :func:`gram_gap` — the duality gap from the Gram statistics (used inside
  :func:`cd_epoch` and by the Python driver between epochs);
* :func:`cmin_sqrt_array` — the closed-form coordinate minimizer, element-wise.

The state of a run is the iterate ``w``, the correlations ``ζ = Aᵀ(b − Aw)`` and the
squared residual ``η = ‖b − Aw‖²`` (thesis eqs. 4.21–4.28; docs/errata.md, items 12–13).
The square-root kinds are minimized in their *smoothed* form

.. math:: F_\mu(w) = \sqrt{\|b - Aw\|_2^2 + \mu^2} + \sum_i \lambda_i |w_i|,

the square-root LASSO on the augmented data ``[A; 0]``, ``[b; μ]``; ``μ = 0`` is the
problem itself.

Nothing here calls numpy's linear algebra or sorting (whose compiled implementations
dominate numba's compile time): the working set is chosen by the Python driver, and the
Anderson step solves its K × K system by a hand-written Cholesky. ``fastmath`` stays off
(the duality gap is a difference of nearly equal numbers). Nothing allocates either (the
caller passes the work arrays), so the compiled code needs no numba runtime.
"""

from __future__ import annotations

import math

from numba import carray, cfunc, njit, types

from ._cd_kernels import ANDERSON_K
from ._cd_stages import gram_gap_loop as _gram_gap_py

__all__ = ["cd_epoch", "gram_gap", "cmin_sqrt_array", "compile_entry_points"]

# No numba cache: the C entry points below are compiled once and their machine code is kept
# by solvers._cd_kernels. ``error_model="numpy"``: no division can be by zero here (every
# divisor is tested first), so the ZeroDivisionError branches would only be dead code that
# references numba's exception helpers. The jitted functions are called only from the entry
# points, never from Python: no CPython or C wrappers for them (a sixth of the compile time).
_OPTS = dict(cache=False, fastmath=False, error_model="numpy")
_JIT = dict(_OPTS, no_cpython_wrapper=True, no_cfunc_wrapper=True)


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


@njit(**_JIT)
def cmin_sqrt_array(alpha, beta, g, lam, out):
    """Element-wise coordinate minimizer from (α, β, g, λ) (α = ‖b̃‖², β = ‖c‖², g = cᵀb̃)."""
    for k in range(out.shape[0]):
        out[k] = _cmin_sqrt(alpha[k] * beta[k] - g[k] * g[k], beta[k], g[k], lam[k])


#: the Gram duality gap of :func:`solvers._cd_stages.gram_gap_loop`, compiled
gram_gap = njit(**_JIT)(_gram_gap_py)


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


@njit(**_JIT)
def cd_epoch(G, Atb, bb, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, max_sweeps, target, hist, x, zbuf, M, c):
    """Up to ``max_sweeps`` cyclic sweeps over the working set ``ws[:m]``.

    ``hist`` (K+1 × m), ``x`` (p), ``zbuf`` (m), ``M`` (K × K) and ``c`` (K) are work arrays
    (K = ``ANDERSON_K``); their content on entry does not matter.

    ``ζ`` and ``η`` must be exact on entry (the driver recomputes them between epochs);
    only ``ζ`` on the working set is kept up to date. Every ``ANDERSON_K + 1`` sweeps an
    Anderson extrapolation of the iterates is tried and kept only if it lowers the
    objective; every 5 sweeps the working set's own gap is compared with ``target``.

    Returns
    -------
    sweeps, eta : int, float
    """
    sweeps = 0
    while sweeps < max_sweeps:
        eta = _sweep(G, diag, lam, w, zeta, eta, mu2, sqrt_loss, ws, m)
        slot = sweeps % (ANDERSON_K + 1)
        sweeps += 1
        for k in range(m):
            hist[slot, k] = w[ws[k]]
        if slot == ANDERSON_K:
            eta = _anderson(G, Atb, bb, lam, w, zeta, eta, mu2, sqrt_loss, ws, m, hist, x, zbuf, M, c)
        if sweeps % 5 == 0:
            gap, _ = gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, ws, m)
            if gap <= target:
                break
    return sweeps, eta


# -- C entry points ------------------------------------------------------------------------
# Plain C signatures (pointers and scalars): solvers._cd_kernels calls them through ctypes,
# from the machine code kept on disk, so a later process needs neither numba nor its typing
# and target contexts (most of the time numba takes to load a cached function).
_f8p = types.CPointer(types.float64)
_i8p = types.CPointer(types.int64)
_i8, _f8 = types.int64, types.float64

#: the C signatures of the entry points (:data:`solvers._cd_kernels.C_SIGNATURES` mirrors them for ctypes)
CD_EPOCH_SIG = _i8(_f8p, _f8p, _f8p, _f8p, _f8p, _f8p, _i8p, _f8p, _f8p, _f8p, _f8p, _f8p, _f8p,
                   _i8, _i8, _i8, _i8, _f8, _f8, _f8, _f8)
GRAM_GAP_SIG = _f8(_f8p, _f8p, _f8p, _i8p, _f8p, _i8, _i8, _i8, _f8, _f8)
CMIN_SQRT_ARRAY_SIG = types.void(_f8p, _f8p, _f8p, _f8p, _f8p, _i8)


@njit(**_JIT)
def _indices_ok(ix, m, p):
    for k in range(m):
        if ix[k] < 0 or ix[k] >= p:
            return False
    return True


def _cd_epoch_c(G_, Atb_, diag_, lam_, w_, zeta_, ws_, hist_, x_, zbuf_, M_, c_, eta_out_,
                p, m, max_sweeps, sqrt_loss, bb, eta, mu2, target):
    """:func:`cd_epoch` on raw arrays; returns the sweeps (``η`` in ``eta_out_[0]``), −1 if
    ``ws[:m]`` is not a list of indices 0..p−1 (nothing is touched then)."""
    K = ANDERSON_K
    ws = carray(ws_, m)
    if not _indices_ok(ws, m, p):
        return -1
    sw, eta = cd_epoch(carray(G_, (p, p)), carray(Atb_, p), bb, carray(diag_, p), carray(lam_, p),
                       carray(w_, p), carray(zeta_, p), eta, mu2, sqrt_loss != 0, ws, m,
                       max_sweeps, target, carray(hist_, (K + 1, m)), carray(x_, p), carray(zbuf_, m),
                       carray(M_, (K, K)), carray(c_, K))
    eta_out = carray(eta_out_, 1)
    eta_out[0] = eta
    return sw


def _gram_gap_c(zeta_, w_, lam_, idx_, primal_out_, p, m, sqrt_loss, eta, mu2):
    """:func:`gram_gap` on raw arrays; returns the gap (the primal in ``primal_out_[0]``),
    −1 if ``idx[:m]`` is not a list of indices 0..p−1."""
    idx = carray(idx_, m)
    if not _indices_ok(idx, m, p):
        return -1.0
    gap, primal = gram_gap(eta, carray(zeta_, p), carray(w_, p), carray(lam_, p), mu2, sqrt_loss != 0, idx, m)
    out = carray(primal_out_, 1)
    out[0] = primal
    return gap


def _cmin_sqrt_array_c(alpha_, beta_, g_, lam_, out_, n):
    cmin_sqrt_array(carray(alpha_, n), carray(beta_, n), carray(g_, n), carray(lam_, n), carray(out_, n))


def compile_entry_points() -> dict:
    """Compile the C entry points (a few seconds); ``{name: numba CFunc}``."""
    sigs = dict(cd_epoch=(_cd_epoch_c, CD_EPOCH_SIG), gram_gap=(_gram_gap_c, GRAM_GAP_SIG),
                cmin_sqrt_array=(_cmin_sqrt_array_c, CMIN_SQRT_ARRAY_SIG))
    return {name: cfunc(sig, **_OPTS)(fn) for name, (fn, sig) in sigs.items()}
