r"""The compiled kernels of the coordinate-descent solver :mod:`solvers.cd`, in numba.

Four entry points, called from the stages (:mod:`solvers._cd_stages`) with numpy arrays:

* :func:`cd_epoch` — cyclic coordinate descent on a working set of the Gram statistics
  ``G = AᵀA``, ``Atb = Aᵀb``, ``bb = bᵀb``, with Anderson extrapolation, stopped on the
  working set's duality gap;
* :func:`gram_gap` — the duality gap from the Gram statistics (inside :func:`cd_epoch`, and
  by the stages between epochs);
* :func:`cmin_sqrt_array` — the closed-form coordinate minimizer, element-wise;
* :func:`active_set_run` — the primal active-set (feature-sign) steps of
  :func:`solvers._cd_active.active_set`, the one implementation of that iteration, on the
  Gram statistics or, when ``p ≫ n`` leaves the Gram unformed (residual mode), on the columns
  of ``A``, with the support's Cholesky factor updated a column at a time.

Every kernel and every helper it calls are in this one module: numba's cache keys a
function by the file that defines it, so a helper changed in another file would leave a
stale compiled kernel in the cache.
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
dominate numba's compile time): the working set is chosen by the stages, the Anderson
step solves its K × K system by a hand-written Cholesky, and the active set keeps its factor
by triangular solves and Givens rotations written out (the first factor of a warm start's
support comes from LAPACK, in the stage). ``fastmath`` stays off (the duality
gap is a difference of nearly equal numbers).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["cd_epoch", "gram_gap", "cmin_sqrt_array", "active_set_run", "ANDERSON_K", "AS_TOP"]

#: iterates combined by one Anderson extrapolation (as in skglm)
ANDERSON_K = 5
#: violators the active set adds at most at once (the size of its list of the worst)
AS_TOP = 64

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


# == the active set ============================================================================
@njit(**_JIT)
def _check_source(G, At, b, Atb, diag, lam, p):
    """Where the active set reads ``G``: True for the residual mode (``G`` is 0 × 0, ``At = Aᵀ``
    is p × n and ``b`` has n entries), False for the Gram (``G`` is p × p); the statistics checked."""
    if G.shape[0] == 0 and G.shape[1] == 0:
        if At.shape[0] != p or b.shape[0] != At.shape[1]:
            raise ValueError("without G, At must be the p × n transpose of A and b must have n entries")
        _check_stats(Atb, diag, lam, p)
        return True
    _check_gram(G, Atb, diag, lam, p)
    return False


# -- the factor ----------------------------------------------------------------------------
# The support's Cholesky factor is kept as L = Rᵀ (lower, row-major: the leading m × m block
# of a c × c buffer, c the largest support; entries above the diagonal are never read), so
# that every update streams along rows: a column joins as a new row, and removing one moves
# the rows after it up while the Givens rotations that make R triangular again are applied
# along each row. yu = R⁻ᵀ A_Sᵀb and yv = R⁻ᵀ(λ_S ⊙ s) are
# updated with it, so that the face's minimizer is one back substitution,
# w_S = R⁻¹(yu − f·yv) with f = √((bᵀb − ‖yu‖²)/(1 − ‖yv‖²)) (LASSO: f = 1/2), the closed
# form of _cd_support._restricted. Dot products run on four partial sums: a single sum would
# wait on each addition (no fastmath: the order of the additions is fixed).


@njit(**_JIT)
def _dot_from(Ri, z, j, m):
    """``Σ_{l=j}^{m-1} Ri[l]·z[l]`` on four partial sums."""
    s0 = s1 = s2 = s3 = 0.0
    while j + 3 < m:
        s0 += Ri[j] * z[j]
        s1 += Ri[j + 1] * z[j + 1]
        s2 += Ri[j + 2] * z[j + 2]
        s3 += Ri[j + 3] * z[j + 3]
        j += 4
    while j < m:
        s0 += Ri[j] * z[j]
        j += 1
    return (s0 + s1) + (s2 + s3)


@njit(**_JIT)
def _forward(L, m, z):
    """``z ← L⁻¹z`` (= R⁻ᵀz), by rows of ``L``."""
    for i in range(m):
        z[i] = (z[i] - _dot_from(L[i], z, 0, i)) / L[i, i]


@njit(**_JIT)
def _backward(L, m, z):
    """``z ← L⁻ᵀz`` (= R⁻¹z), by rows of ``L``."""
    for i in range(m - 1, -1, -1):
        Li = L[i]
        zi = z[i] / Li[i]
        z[i] = zi
        for j in range(i):
            z[j] -= Li[j] * zi


@njit(**_JIT)
def _row_tail(L, r, j0, carry, cs, sn):
    """Row ``r`` of :func:`_drop` from rotation ``j0`` on, with the running entry ``carry``:
    the rotations ``j0..r−1`` along it, then its own (which sets ``cs[r]``, ``sn[r]``)."""
    src, dst = L[r + 1], L[r]
    for j in range(j0, r):
        b = src[j + 1]
        dst[j] = cs[j] * carry + sn[j] * b
        carry = cs[j] * b - sn[j] * carry
    b = src[r + 1]
    rr = math.sqrt(carry * carry + b * b)
    if rr > 0.0:
        cs[r], sn[r] = carry / rr, b / rr
    else:
        cs[r], sn[r] = 1.0, 0.0
    dst[r] = rr


@njit(**_JIT)
def _drop(L, yu, yv, S, sgn, in_s, m, k, cs, sn):
    """Remove position ``k`` of the support; returns the new size.

    Row ``r + 1`` of ``L`` (column ``r + 1`` of ``R``) moves to row ``r`` for ``r ≥ k``;
    ``R`` is then upper Hessenberg from row ``k`` on, and the Givens rotation ``j`` of its
    rows ``(j, j+1)`` (``j = k..m−2``, the cosines and sines kept in ``cs`` and ``sn``) is
    applied along each moved row as it is reached, the rotation of that row's own
    subdiagonal entry last. ``yu`` and ``yv`` take the same rotations (``Rᵀy = a`` stays
    true without the k-th equation, and the last entry drops out).

    Along one row each rotation waits for the previous one (the running entry), so rows
    are taken four at a time: their common rotations ``k..r−1`` in one loop (four
    independent chains), then each row's last ones in order (:func:`_row_tail`). Every row
    sees the same operations in the same order as alone: the result is the same to the bit.
    In place, row ``i`` reads entry ``j + 1`` of row ``i + 1`` (at rotation ``j``) before row
    ``i + 1`` overwrites it (at rotation ``j + 1``), and the first ``k`` entries are copied
    from the top row of the group down.
    """
    r = k
    while r < m - 1:
        if r + 4 <= m - 1:
            for q in range(k):
                L[r, q] = L[r + 1, q]
                L[r + 1, q] = L[r + 2, q]
                L[r + 2, q] = L[r + 3, q]
                L[r + 3, q] = L[r + 4, q]
            c0, c1, c2, c3 = L[r + 1, k], L[r + 2, k], L[r + 3, k], L[r + 4, k]
            for j in range(k, r):
                c, s = cs[j], sn[j]
                b0 = L[r + 1, j + 1]
                L[r, j] = c * c0 + s * b0
                c0 = c * b0 - s * c0
                b1 = L[r + 2, j + 1]
                L[r + 1, j] = c * c1 + s * b1
                c1 = c * b1 - s * c1
                b2 = L[r + 3, j + 1]
                L[r + 2, j] = c * c2 + s * b2
                c2 = c * b2 - s * c2
                b3 = L[r + 4, j + 1]
                L[r + 3, j] = c * c3 + s * b3
                c3 = c * b3 - s * c3
            _row_tail(L, r, r, c0, cs, sn)
            _row_tail(L, r + 1, r, c1, cs, sn)
            _row_tail(L, r + 2, r, c2, cs, sn)
            _row_tail(L, r + 3, r, c3, cs, sn)
            r += 4
        else:
            for q in range(k):
                L[r, q] = L[r + 1, q]
            _row_tail(L, r, k, L[r + 1, k], cs, sn)
            r += 1
    for j in range(k, m - 1):
        c, s = cs[j], sn[j]
        t1, t2 = yu[j], yu[j + 1]
        yu[j], yu[j + 1] = c * t1 + s * t2, c * t2 - s * t1
        t1, t2 = yv[j], yv[j + 1]
        yv[j], yv[j + 1] = c * t1 + s * t2, c * t2 - s * t1
    in_s[S[k]] = False
    for t in range(k, m - 1):
        S[t] = S[t + 1]
        sgn[t] = sgn[t + 1]
    return m - 1


@njit(**_JIT)
def _join(L, yu, yv, m, G, At, res, Atb, lam, S, j, sj, diag):
    """Append column ``j`` (sign ``sj``) to the factor (row ``m`` of ``L``), ``yu`` and
    ``yv``, unless it is (numerically) in the span of the support: new pivot
    ``d² ≤ 1e-10·G_jj`` (the test of ``_cd_support._append``). True if appended."""
    u = L[m]
    if res:
        n = At.shape[1]
        Aj = At[j]
        for t in range(m):
            u[t] = _dot_from(Aj, At[S[t]], 0, n)
    else:
        Gj = G[j]
        for t in range(m):
            u[t] = Gj[S[t]]
    _forward(L, m, u)
    d2 = diag[j]
    for t in range(m):
        d2 -= u[t] * u[t]
    if not d2 > 1e-10 * diag[j]:
        return False
    d = math.sqrt(d2)
    u[m] = d
    yu[m] = (Atb[j] - _dot_from(u, yu, 0, m)) / d
    yv[m] = (lam[j] * sj - _dot_from(u, yv, 0, m)) / d
    return True


@njit(**_JIT)
def _zero(a):
    """``a[:] = 0`` (a loop: numba's slice assignment costs far more to compile)."""
    for k in range(a.shape[0]):
        a[k] = 0.0


@njit(**_JIT)
def _add_col(out, At, i, c):
    """``out += c·aᵢ`` (residual mode: ``aᵢ = At[i]``, column ``i`` of ``A``)."""
    Ai = At[i]
    for k in range(out.shape[0]):
        out[k] += c * Ai[k]


@njit(**_JIT)
def _gd(Atb, lam, sgn, gw, f, i, t):
    """``(G_SS d)_t = aᵢᵀb − f·λᵢ·sgn_t − g_t`` for the step ``d = x − w`` to the face's
    minimum ``x`` (``G_SS x = A_Sᵀb − f·c``; ``i = S[t]``, ``g = G_SS w``)."""
    return Atb[i] - f * (lam[i] * sgn[t]) - gw[t]


@njit(**_JIT)
def _arc_objective(G, At, res, rbuf, S, m, w, x, v, s, f, gw, quad0, Atb, lam, sgn, bb, sqrt_loss, zc, zi):
    """The objective at ``v`` on the face for a point of the projected arc
    ``v = P(w + s(x − w))``: ``P`` zeroes a set ``Z`` of its coordinates.

    With ``g = G_SS w`` (``gw``) and ``G_SS x = A_Sᵀb − f·c`` (``x`` is the face's minimum:
    ``G_SS x = L(yu − f·yv)``, ``c = λ_S ⊙ sgn``), so that ``G_SS d = A_Sᵀb − f·c − g`` for
    the step ``d = x − w``, the quadratic of ``v = w + sd + e`` (``e`` on ``Z``) is
    ``vᵀG_SS v = wᵀg + 2s·dᵀg + s²·dᵀG_SS d + 2eᵀ(g + s·G_SS d) + eᵀG_ZZ e``: ``O(m + |Z|²)``
    instead of the ``m²/2`` of forming ``Lᵀv`` (residual mode: ``eᵀG_ZZ e = ‖A_Z e‖²``, in
    ``rbuf``); ``quad0 = (wᵀg, dᵀg, dᵀG_SS d)`` is formed once per step. ``e`` is found as
    ``v − (w + s(x − w))``, exactly 0 off ``Z`` (the same operations as the point's own);
    ``zc`` and ``zi`` (work) take its values and positions. NaN when ``η`` is too small
    against ``bᵀb`` to be resolved (the Gram's cancellation).
    """
    eh = lin = pen = 0.0
    nz = 0
    for t in range(m):
        i = S[t]
        vt = v[t]
        ct = lam[i] * sgn[t]
        lin += Atb[i] * vt
        pen += ct * vt
        wt = w[i]
        et = vt - (wt + s * (x[t] - wt))
        if et != 0.0:
            zc[nz] = et
            zi[nz] = t
            nz += 1
            eh += et * (gw[t] + s * _gd(Atb, lam, sgn, gw, f, i, t))  # eᵀ(g + s·G_SS d)
    quad = quad0[0] + s * (2.0 * quad0[1] + s * quad0[2]) + 2.0 * eh
    if res:
        _zero(rbuf)
        for a in range(nz):
            _add_col(rbuf, At, S[zi[a]], zc[a])
        quad += _dot_from(rbuf, rbuf, 0, rbuf.shape[0])
    else:
        for a in range(nz):
            Ga = G[S[zi[a]]]
            acc = 0.0
            for q in range(nz):
                acc += Ga[S[zi[q]]] * zc[q]
            quad += zc[a] * acc
    eta = bb - 2.0 * lin + quad
    if not eta >= 1e-6 * bb:
        return math.nan
    return (math.sqrt(eta) if sqrt_loss else eta) + pen


@njit(**_JIT)
def _face_gw(G, At, res, rbuf, S, m, w, gw):
    """``gw[:m] = G_SS w_S``: ``m²`` reads of the Gram, or ``A_Sᵀ(A_S w_S)`` in residual mode
    (at the start of a run, and after a descent along an unbounded face)."""
    if res:
        _zero(rbuf)
        for q in range(m):
            if w[S[q]] != 0.0:
                _add_col(rbuf, At, S[q], w[S[q]])
        for t in range(m):
            gw[t] = _dot_from(At[S[t]], rbuf, 0, rbuf.shape[0])
        return
    for t in range(m):
        Gi = G[S[t]]
        acc = 0.0
        for q in range(m):
            acc += Gi[S[q]] * w[S[q]]
        gw[t] = acc


@njit(**_JIT)
def _kkt_zeta(G, At, b, res, rbuf, Atb, bb, S, m, w, zeta):
    """``ζ = Aᵀ(b − Aw)`` into ``zeta`` and ``η = ‖b − Aw‖²`` (returned, ≥ 0), ``w`` being 0 off
    ``S[:m]``: from rows of the Gram (``ζ = Aᵀb − Gw``, ``η = bᵀb − wᵀ(Aᵀb + ζ)``), or from the
    residual ``r = b − A_S w_S`` (in ``rbuf``) in residual mode."""
    p = zeta.shape[0]
    if res:
        n = rbuf.shape[0]
        for k in range(n):
            rbuf[k] = b[k]
        for t in range(m):
            if w[S[t]] != 0.0:
                _add_col(rbuf, At, S[t], -w[S[t]])
        for j in range(p):
            zeta[j] = _dot_from(At[j], rbuf, 0, n)
        return _dot_from(rbuf, rbuf, 0, n)
    for i in range(p):
        zeta[i] = Atb[i]
    for t in range(m):
        wi = w[S[t]]
        if wi != 0.0:
            Gi = G[S[t]]
            for j in range(p):
                zeta[j] -= wi * Gi[j]
    eta = bb
    for t in range(m):
        i = S[t]
        eta -= w[i] * (Atb[i] + zeta[i])
    return eta if eta > 0.0 else 0.0


@njit(**_JIT)
def _remove_at(a, t, m):
    """Shift ``a[t + 1:m]`` one place down (position ``t`` of the support leaves)."""
    for q in range(t, m - 1):
        a[q] = a[q + 1]


@njit(**_JIT)
def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


@njit(**_JIT)
def _unbounded_descent(L, yv, S, sgn, m, w, d, y):
    r"""Leave a face on which the square-root objective is unbounded below: ``w`` moves, in
    place, to the first zero crossing along :math:`d = -G_{SS}^{-1}c` (``c = λ_S ⊙ s``).

    With :math:`\nu^2 = c^\top G_{SS}^{-1} c > 1`, ``d`` decreases the restricted objective
    from any point: :math:`\|r - tA_S d\| + c^\top(w_S + td) \le \|r\| + c^\top w_S +
    t(\nu - \nu^2)` since :math:`\|A_S d\| = \nu`. The objective itself agrees with the
    restricted one until a penalized coordinate reaches 0, and is bounded below, so some
    coordinate does: the crossing coordinates (and any penalized one that would leave its
    orthant) are set to exact zeros, ``y[:m]`` takes ``w_S`` there. False when no
    coordinate crosses (round-off: ``w`` is left as it was). ``d = −R⁻¹yv``, in ``d``.
    """
    for t in range(m):
        d[t] = -yv[t]
    _backward(L, m, d)
    tcut = math.inf
    for t in range(m):
        wt = w[S[t]]
        if sgn[t] != 0.0 and wt * d[t] < 0.0:
            ti = -wt / d[t]
            if ti < tcut:
                tcut = ti
    if tcut == math.inf:
        return False
    for t in range(m):
        wt = w[S[t]]
        yt = wt + tcut * d[t]
        if sgn[t] != 0.0:
            if wt * d[t] < 0.0 and -wt / d[t] <= tcut * (1 + 1e-12):
                yt = 0.0
            elif yt * sgn[t] <= 0.0:
                yt = 0.0
        y[t] = yt
    for t in range(m):
        w[S[t]] = y[t]
    return True


@njit(**_ENTRY)
def active_set_run(G, At, b, Atb, bb, diag, lam, zero_col, w, S, sgn, L, banned, m, at_min, n_new, k_add, budget,
                   sqrt_loss, add0):
    """Up to ``budget`` steps of the primal active set, in place.

    The face is the support ``S[:m]`` with signs ``sgn[:m]`` (0 on unpenalized coordinates)
    and its factor ``L[:m, :m]`` (``Rᵀ``, lower, row-major; ``S``, ``sgn`` of size p and ``L``
    c × c, ``c ≤ p`` the largest support, hold the face as it grows); ``at_min`` says
    whether ``w`` is the minimum of that face, ``n_new`` how many coordinates joined last,
    ``k_add`` how many violators to add next (``add0`` after a cut step). ``banned`` marks
    the columns set aside, ``zero_col`` the zero columns (both bool per coordinate).

    ``G`` is the p × p Gram matrix; or, in residual mode (``p ≫ n``, where the Gram would
    cost p² memory), a 0 × 0 array, and the products are formed from the columns of ``A``,
    the rows of ``At = Aᵀ`` (p × n), and ``b`` (``At`` and ``b`` have no rows in Gram mode).

    Returns
    -------
    code : int
        0 (budget spent), 1 (no KKT violator: ``w`` is the minimum of its face and satisfies
        the optimality conditions), 2 (square-root kinds: the face of ``w`` is unbounded
        below and no coordinate crosses zero along the descent direction, round-off), 3
        (square-root kinds: the face's minimum fits ``b`` exactly, where the Gram's
        cancellation is too coarse: a zero-residual optimum, for another stage). With codes
        2 and 3 that last step counts and changes nothing.
    m, at_min, n_new, k_add : int, bool, int, int
        The face after the steps.
    steps : int
        The steps taken.
    zeta : ndarray of shape (p,)
        With code 1, ``ζ = Aᵀ(b − Aw)`` of that last KKT check.
    eta : float
        With code 1, ``η = ‖b − Aw‖²`` of that check.

    Notes
    -----
    An unbounded face (``ν² ≥ 1``) met with no new coordinate is left along its descent
    direction (:func:`_unbounded_descent`); met after ``n_new`` coordinates joined, all but
    the first of them leave (or, if it was the only one, it is set aside and ``w`` is the
    minimum of the old face).

    The work arrays: ``x``, ``y`` (the face's minimum and the step's end point), ``yu``,
    ``yv`` (``R⁻ᵀA_Sᵀb`` and ``R⁻ᵀ(λ_S ⊙ s)``), ``zeta``, ``gw`` (``G_SS w_S`` for the
    projected arc, :func:`_arc_objective`: formed at the start and from ``ζ`` at each KKT
    check, updated along each cut step), ``cs``, ``sn`` (Givens rotations), ``zc``, ``zi``
    (the arc's zeroed coordinates), ``topv``, ``topi`` (the worst violators), ``in_s``,
    ``rbuf`` (residual mode: a vector of ``n`` entries).
    """
    p = w.shape[0]
    res = _check_source(G, At, b, Atb, diag, lam, p)
    if zero_col.shape[0] != p or banned.shape[0] != p or S.shape[0] != p or sgn.shape[0] != p:
        raise ValueError("zero_col, banned, S and sgn must have the size of w")
    cap = L.shape[0]
    if L.shape[1] != cap or cap > p or cap < 1:
        raise ValueError("L must be c × c with 1 <= c <= p")
    if k_add < 1 or add0 < 1:
        raise ValueError("k_add and add0 must be >= 1")
    _check_indices(S, m, p)
    if m > cap:
        raise ValueError("m must be at most the size of L")
    x, y, yu, yv, zeta = np.empty(p), np.empty(p), np.empty(p), np.empty(p), np.empty(p)
    gw, cs, sn, zc = np.empty(p), np.empty(p), np.empty(p), np.empty(p)
    topv, topi, zi = np.empty(AS_TOP), np.empty(AS_TOP, dtype=np.int64), np.empty(p, dtype=np.int64)
    in_s = np.zeros(p, dtype=np.bool_)
    rbuf = np.empty(At.shape[1])
    face_min = 1 if at_min else 0  # (an int, as the steps set it)
    for t in range(m):
        if in_s[S[t]]:
            raise ValueError("S[:m] must be distinct coordinates")
        in_s[S[t]] = True
    for t in range(m):
        i = S[t]
        yu[t] = Atb[i]
        yv[t] = lam[i] * sgn[t]
    _forward(L, m, yu)
    _forward(L, m, yv)
    if face_min == 0:
        _face_gw(G, At, res, rbuf, S, m, w, gw)
    spent = 0
    code = 0
    eta = 0.0
    while spent < budget:
        spent += 1
        if face_min == 0:
            if sqrt_loss:
                beta2 = bb
                nu2 = 0.0
                for t in range(m):
                    beta2 -= yu[t] * yu[t]
                    nu2 += yv[t] * yv[t]
                if not nu2 < 1.0:  # unbounded below on the face
                    if n_new == 0:
                        if not _unbounded_descent(L, yv, S, sgn, m, w, x, y):
                            code = 2
                            break
                        for t in range(m - 1, -1, -1):
                            if sgn[t] != 0.0 and y[t] == 0.0:
                                m = _drop(L, yu, yv, S, sgn, in_s, m, t, cs, sn)
                        _face_gw(G, At, res, rbuf, S, m, w, gw)
                    elif n_new == 1:  # the one new column cannot enter: w is the old face's minimum
                        m -= 1
                        banned[S[m]] = True
                        in_s[S[m]] = False
                        n_new = 0
                        face_min = 1
                    else:  # keep the first of the new columns (the worst violator)
                        for t in range(m - n_new + 1, m):
                            in_s[S[t]] = False
                        m = m - n_new + 1
                        n_new = 1
                    k_add = 1
                    continue
                if not beta2 > 1e-12 * bb:
                    code = 3
                    break
                f = math.sqrt(beta2 / (1.0 - nu2))
            else:
                f = 0.5
            for t in range(m):
                x[t] = yu[t] - f * yv[t]
            _backward(L, m, x)
            n_new = 0
            # a joining coordinate that would leave its orthant is set aside
            leaving = False
            for t in range(m - 1, -1, -1):
                if sgn[t] != 0.0 and w[S[t]] == 0.0 and x[t] * sgn[t] <= 0.0:
                    banned[S[t]] = True
                    _remove_at(gw, t, m)
                    m = _drop(L, yu, yv, S, sgn, in_s, m, t, cs, sn)
                    leaving = True
            if leaving:
                k_add = 1
                face_min = 1
                for t in range(m):
                    if sgn[t] != 0.0 and w[S[t]] == 0.0:
                        face_min = 0
                        break
                continue
            # the step towards x, cut at the first sign change (as _cd_support._truncate)
            tcut = math.inf
            for t in range(m):
                wt = w[S[t]]
                if sgn[t] != 0.0 and wt != 0.0 and x[t] * _sign(wt) <= 0.0:
                    st_ = wt / (wt - x[t])
                    if st_ < tcut:
                        tcut = st_
            if tcut == math.inf:
                for t in range(m):
                    w[S[t]] = x[t]
                face_min = 1
                for i in range(p):
                    banned[i] = zero_col[i]
                k_add = min(2 * k_add, 64)
                continue
            for t in range(m):
                wt = w[S[t]]
                yt = wt + tcut * (x[t] - wt)
                if sgn[t] != 0.0 and wt != 0.0:
                    sw = _sign(wt)
                    if x[t] * sw <= 0.0 and wt / (wt - x[t]) <= tcut * (1 + 1e-12):
                        yt = 0.0
                    elif yt * sw < 0.0:
                        yt = 0.0
                y[t] = yt
            # The projected arc v(t) = P(w + t(x − w)), P setting every coordinate that has
            # changed sign to 0, for t = 1, 1/2, … while above twice the first crossing: the
            # first v(t) no worse than the cut point y is taken. From a warm start of the
            # previous problem dozens of coordinates cross at once, and the cut step drops
            # them one per step; the arc drops them together. Either point descends, and
            # every step still drops a coordinate or ends on a face's exact minimum, so the
            # iteration stays finite. zeta is free until the next KKT check: it holds v(t).
            nbad = 0
            tfirst = math.inf
            for t in range(m):
                if sgn[t] != 0.0 and x[t] * sgn[t] <= 0.0:
                    nbad += 1
                    wt = w[S[t]]
                    st_ = wt / (wt - x[t])
                    if st_ < tfirst:
                        tfirst = st_
            sy = tcut
            if nbad >= 2:
                wg = dg = dgd = 0.0
                for t in range(m):
                    i = S[t]
                    dt = x[t] - w[i]
                    wg += w[i] * gw[t]
                    dg += dt * gw[t]
                    dgd += dt * _gd(Atb, lam, sgn, gw, f, i, t)
                quad0 = (wg, dg, dgd)
                fy = _arc_objective(G, At, res, rbuf, S, m, w, x, y, tcut, f, gw, quad0, Atb, lam, sgn, bb, sqrt_loss,
                                    zc, zi)
                if math.isfinite(fy):
                    tt = 1.0
                    for _ in range(8):
                        if not tt > 2.0 * tfirst:
                            break
                        for t in range(m):
                            wt = w[S[t]]
                            vt = wt + tt * (x[t] - wt)
                            if sgn[t] != 0.0 and vt * sgn[t] <= 0.0:
                                vt = 0.0
                            zeta[t] = vt
                        fv = _arc_objective(G, At, res, rbuf, S, m, w, x, zeta, tt, f, gw, quad0, Atb, lam, sgn, bb,
                                            sqrt_loss, zc, zi)
                        if fv <= fy:
                            for t in range(m):
                                y[t] = zeta[t]
                            sy = tt
                            break
                        tt *= 0.5
            # G_SS w at the new point y = w + sy·d + e (e on the coordinates set to 0, as in
            # _arc_objective): g + sy·G_SS d, plus G_SZ e (rows of G, or A_Sᵀ(A_Z e))
            for t in range(m):
                i = S[t]
                wt = w[i]
                et = y[t] - (wt + sy * (x[t] - wt))
                zc[t] = et
                gw[t] += sy * _gd(Atb, lam, sgn, gw, f, i, t)
            if res:
                _zero(rbuf)
                for a in range(m):
                    if zc[a] != 0.0:
                        _add_col(rbuf, At, S[a], zc[a])
                for t in range(m):
                    gw[t] += _dot_from(At[S[t]], rbuf, 0, rbuf.shape[0])
            else:
                for a in range(m):
                    ea = zc[a]
                    if ea != 0.0:
                        Ga = G[S[a]]
                        for t in range(m):
                            gw[t] += ea * Ga[S[t]]
            for t in range(m):
                w[S[t]] = y[t]
            for t in range(m - 1, -1, -1):
                if sgn[t] != 0.0 and y[t] == 0.0:
                    _remove_at(gw, t, m)
                    m = _drop(L, yu, yv, S, sgn, in_s, m, t, cs, sn)
            k_add = add0
            continue
        # at the minimum of the face: the KKT conditions on the other coordinates
        eta = _kkt_zeta(G, At, b, res, rbuf, Atb, bb, S, m, w, zeta)
        rho = math.sqrt(eta) if sqrt_loss else 0.5
        kk = min(k_add, p, topv.shape[0])
        nt = 0
        for i in range(p):
            if in_s[i] or banned[i]:
                continue
            d = diag[i] if diag[i] > 1e-300 else 1e-300
            val = (abs(zeta[i]) - rho * lam[i] * (1.0 + 1e-9)) / math.sqrt(d)
            if not val > 0.0 or (nt == kk and val <= topv[nt - 1]):
                continue
            q = nt if nt < kk else kk - 1  # insertion into the sorted list of the worst
            while q > 0 and topv[q - 1] < val:
                topv[q] = topv[q - 1]
                topi[q] = topi[q - 1]
                q -= 1
            topv[q] = val
            topi[q] = i
            if nt < kk:
                nt += 1
        if nt == 0:
            code = 1
            break
        for q in range(nt):
            j = topi[q]
            sj = _sign(zeta[j])
            if m < cap and _join(L, yu, yv, m, G, At, res, Atb, lam, S, j, sj, diag):
                S[m] = j
                sgn[m] = sj
                in_s[j] = True
                m += 1
                n_new += 1
            else:
                banned[j] = True  # (numerically) in the span of the support
        if n_new:
            face_min = 0
            for t in range(m):
                gw[t] = Atb[S[t]] - zeta[S[t]]  # G_SS w_S (w is 0 off S)
    return code, m, face_min != 0, n_new, k_add, spent, zeta, eta
