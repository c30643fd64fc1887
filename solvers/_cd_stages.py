r"""The stages of the coordinate-descent solver :mod:`solvers.cd`, one small function each.

Every stage has the same interface::

    stage(state: State, budget: int) -> bool

It works on ``state.w`` (improving it or leaving it as it was), charges its work to
``state.steps`` (coordinate sweeps, active-set steps, LP solves: one unit each) without
exceeding ``budget``, offers its candidates to :meth:`State.consider` (which certifies
them on ``A`` with :func:`solvers.certificate`'s formula and keeps the best) and returns
True when a candidate was certified optimal. The driver in :mod:`solvers.cd` runs them in
a declared order.

Stages
------
:func:`active_set`
    Primal active-set (feature-sign) iterations on the Gram: the exact minimizer on a
    support and sign pattern in closed form, from an incrementally updated Cholesky factor.
    Finite, and independent of the conditioning that makes cyclic CD crawl. The steps run
    compiled (:func:`solvers._cd_jit.active_set_run`); the same iteration in numpy and
    LAPACK (:func:`_python_step`) takes the faces the kernel leaves to it.
:func:`kernel_cd`
    Working-set coordinate descent with Anderson extrapolation (the compiled kernel
    :func:`solvers._cd_jit.cd_epoch`, celer/skglm style), stopped on the duality gap, with the
    support finish after each accuracy level.
:func:`basis_pursuit`
    The zero-residual regime of the square-root kinds (``b ∈ range(A)``; plain CD stalls
    there, docs/errata.md item 14): the weighted basis-pursuit LP
    :math:`\min \sum_i\lambda_i|w_i|` s.t. :math:`Aw = b` on HiGHS (scipy), whose equality
    marginals are the certifying dual point.
:func:`smoothing`
    The same regime by continuation: ‖r‖ replaced by :math:`\sqrt{\|r\|^2+\mu^2}`, μ
    decreased geometrically with warm starts, the support finish at every level.

The support finish (:func:`support_finish`, :func:`gram_finish`) is the closed-form
minimizer on the current support and signs (see :mod:`solvers.cd`), refined on ``A``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

from ._certificate import evaluate
from ._problems import Problem, column_squares

__all__ = [
    "State", "gram_gap", "active_set", "kernel_cd", "plain_cd", "basis_pursuit", "smoothing", "support_finish",
    "gram_finish",
]


#: outcome codes of :func:`kernel_cd`'s inner runs
CONVERGED, MAX_SWEEPS, STALLED = 0, 1, 2


def _kernels():
    """The compiled kernels (:mod:`solvers._cd_jit`), imported on first use: ``import solvers``
    imports no numba."""
    from . import _cd_jit

    return _cd_jit


def _readonly(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a``: the kernels get the Gram statistics with one type (numba
    compiles a function again for each new argument type, writable or not)."""
    v = a.view()
    v.flags.writeable = False
    return v


def _gap_from(eta, pen, btr, ratio, mu2, sqrt_loss):
    """The gap from its four aggregates (the tail of :func:`solvers._cd_jit.gram_gap`)."""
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


def gram_gap(eta, zeta, w, lam, mu2, sqrt_loss, idx=None, m=None):
    """:func:`solvers._cd_jit.gram_gap` in numpy (for the stages; ``idx=None``: every coordinate)."""
    if idx is not None:
        sel = idx[: (len(idx) if m is None else m)]
        w, zeta, lam = w[sel], zeta[sel], lam[sel]
    pen = float(lam @ np.abs(w))
    btr = eta + float(w @ zeta)
    pos = lam > 0.0
    ratio = float(np.max(np.abs(zeta[pos]) / lam[pos])) if np.any(pos) else 0.0
    return _gap_from(eta, pen, btr, ratio, mu2, sqrt_loss)


class State:
    """What the stages share during one solve: the Gram statistics, the iterate, the budget.

    Attributes
    ----------
    w : ndarray of shape (p,)
        The current iterate (stages update it in place or replace it).
    steps : int
        Work units spent so far (sweeps, active-set steps, LP solves).
    best : tuple or None
        ``(objective, w, dual, certificate, stage)`` of the best point certified so far
        (certified optimal first, then lowest objective).
    """

    def __init__(self, problem: Problem, warm_start, tol: float, max_iter: int, verbose: bool = False):
        self.problem = problem
        self.tol = tol
        self.max_iter = max_iter
        self.verbose = verbose
        self.sqrt = bool(problem.sqrt_loss)
        # p >> n: no Gram (p² memory, n·p² flops) unless it is cached already; its blocks come
        # from columns of A on demand, ζ from the residual (a stage that needs the whole Gram,
        # the compiled CD kernel, forms it through :attr:`G`)
        pre = problem.precomputed
        self.residual_mode = "gram" not in pre.computed() and problem.p > 2 * problem.n
        self._G = None
        if self.residual_mode:
            def colstats():  # kept in the problem's Precomputed like the Gram: a path shares it
                A, b = problem.A, problem.b
                return (np.ascontiguousarray(A.T @ b), float(b @ b), np.ascontiguousarray(column_squares(problem)))

            stats = pre.get("cd_column_stats", colstats)
            Atb, self.bb, diag = stats
        else:
            g = problem.gram
            self._G = _readonly(np.ascontiguousarray(g.G, dtype=np.float64))
            Atb = np.ascontiguousarray(g.Atb, dtype=np.float64)
            self.bb = float(g.bb)
            diag = np.ascontiguousarray(np.diag(self._G), dtype=np.float64)
        # read-only views: the kernels only read them (and are compiled for that one type)
        self.Atb, self.diag = _readonly(Atb), _readonly(diag)
        self.lam = _readonly(np.ascontiguousarray(problem.weights, dtype=np.float64))
        self.zero_col = _readonly(self.diag <= 0.0)
        self.free = (self.lam <= 0.0) & ~self.zero_col  # unpenalized columns
        p = problem.p
        w = np.zeros(p) if warm_start is None else np.array(warm_start, dtype=np.float64)
        w[self.zero_col] = 0.0
        self.w = w
        self.steps = 0
        self.history: list[dict] = []
        self.best = None
        self.mu = 0.0
        self.stalled = False  # CD stalled above tolerance (a zero-residual optimum?)
        self.interpolates = False  # an active-set face fits b exactly
        self.tried = set()  # stages that run at most once
        self._cols = None  # (support bytes, A[:, S]) of the last support finish

    # -- bookkeeping ------------------------------------------------------------------
    @property
    def p(self) -> int:
        return self.w.size

    def left(self) -> int:
        return self.max_iter - self.steps

    def log(self, msg: str) -> None:
        if self.verbose:
            print(f"[cd] {msg}")

    @property
    def G(self) -> np.ndarray:
        """The whole Gram matrix (formed on first use in residual mode)."""
        if self._G is None:
            self._G = _readonly(np.ascontiguousarray(self.problem.gram.G, dtype=np.float64))
        return self._G

    def block(self, S, T) -> np.ndarray:
        """``G[S, T]`` (from columns of ``A`` in residual mode)."""
        if self._G is not None:
            return self._G[np.ix_(S, T)]
        A = self.problem.A
        return self.columns(S).T @ A[:, T]

    def zeta_eta(self, w):
        """``ζ = Aᵀ(b − Aw)`` and ``η = ‖b − Aw‖² ≥ 0``: from the Gram (cost p·nnz(w)), or
        from the residual in residual mode (cost n·p)."""
        S = np.flatnonzero(w)
        if S.size == 0:
            return self.Atb.copy(), self.bb
        wS = w[S]
        if self._G is None:
            r = self.problem.b - self.columns(S) @ wS
            return self.problem.A.T @ r, float(r @ r)
        zeta = self.Atb - wS @ self._G[S]  # G is symmetric: rows, not a column gather
        eta = self.bb - float(wS @ (self.Atb[S] + zeta[S]))
        return zeta, (eta if eta > 0.0 else 0.0)

    def columns(self, S: np.ndarray) -> np.ndarray:
        """``A[:, S]`` as a contiguous block, cached for the last support."""
        key = S.tobytes()
        if self._cols is not None and self._cols[0] == key:
            return self._cols[1]
        AS = np.ascontiguousarray(self.problem.A[:, S])
        self._cols = (key, AS)
        return AS

    def certify_on_gram(self, w, stage: str, zeta=None, eta=None) -> bool:
        """Certify ``w`` by its Gram gap alone, when that is reliable; True if certified.

        Reliable means: the gap is ≤ 0.1·tol·F and the residual is not small against ``b``
        (η ≥ 1e-4·bᵀb), so that the Gram's cancellation in η (about eps·bᵀb) moves the gap by
        far less than tol·F; otherwise the caller certifies on ``A``. This saves the two
        products with ``A`` of :meth:`consider`; :func:`solvers.solve` recomputes the
        certificate on ``A`` in any case. ``zeta`` (and ``eta``): ``ζ`` (and ``η``) at ``w``
        if the caller has them (from the active set's last KKT check).
        """
        if zeta is None:
            zeta, eta = self.zeta_eta(w)
        elif eta is None:
            S = np.flatnonzero(w)
            eta = max(self.bb - float(w[S] @ (self.Atb[S] + zeta[S])), 0.0)
        if self._G is not None and not eta >= 1e-4 * self.bb:
            return False
        gap, F = gram_gap(eta, zeta, w, self.lam, 0.0, self.sqrt)
        if np.any(self.free) or not gap <= 0.1 * self.tol * F:
            return False
        self.history.append(dict(stage=stage, objective=F, gram_gap=gap))
        self.log(f"{stage}: objective {F:.14g}, Gram gap {gap:.3e} (need <= {0.1 * self.tol * F:.3e})")
        self.best = (F, w.copy(), None, gap, stage)
        return True

    def consider(self, w, duals, stage: str) -> bool:
        """Certify ``w`` on ``A`` (the certificate of :func:`solvers.certificate`, with each
        offered dual point); remember the best point. True if certified optimal."""
        duals = duals if isinstance(duals, list) else [duals]
        F, gap, dual = None, np.inf, None
        for u in duals:
            F_u, g_u = evaluate(self.problem, w, u)
            if g_u < gap or F is None:
                F, gap, dual = F_u, g_u, u
        ok = gap <= self.tol * F
        self.history.append(dict(stage=stage, objective=F, gap=gap))
        self.log(f"{stage}: objective {F:.14g}, certificate {gap:.3e} (need <= {self.tol * F:.3e})")
        if self.best is None or (ok, -F) > (self.best[3] <= self.tol * self.best[0], -self.best[0]):
            self.best = (F, w.copy(), dual, gap, stage)
        return ok


# -- the support finish ------------------------------------------------------------------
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


def _delete(R, drop):
    """The factor of ``G_SS`` without the coordinates at positions ``drop``.

    Deleting column ``k`` leaves the first ``k`` rows as they are and the trailing block
    ``R[k:, k+1:]`` upper Hessenberg: only that block is re-triangularized (Givens, by
    scipy's ``qr_delete`` on the block), O((s − k)²) per coordinate.
    """
    for k in sorted((int(i) for i in np.flatnonzero(drop)), reverse=True):
        s = R.shape[0]
        R2 = np.zeros((s - 1, s - 1), order="F")
        R2[:k, :k] = R[:k, :k]
        R2[:k, k:] = R[:k, k + 1:]
        if k < s - 1:
            _, T = sla.qr_delete(np.eye(s - k), R[k:, k:], 0, 1, which="col", check_finite=False)
            R2[k:, k:] = T[: s - k - 1]
        R = R2
    return R


def _shrink(st: State, R, S, drop):
    """The factor of ``G_SS`` without the coordinates at positions ``drop``: Givens
    deletions for one or two, a new factorization of the smaller block for more (a
    projected step drops dozens at once, and each deletion costs a pass over ``R``)."""
    k = int(np.count_nonzero(drop))
    if k > 2:
        R2 = _factor(st.block(S[~drop], S[~drop]))
        if R2 is not None:
            return R2
    return _delete(R, drop) if k else R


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


def _gram_objective(st: State, R, S, c, v) -> float:
    r"""The objective at ``v`` on support ``S`` (in the closed orthant of the signs ``c``)
    from the Gram: :math:`\eta = b^\top b - 2v^\top A_S^\top b + \|Rv\|^2`, NaN when η is
    too small against ``bᵀb`` to be resolved (the Gram's cancellation)."""
    Rv = R @ v
    eta = st.bb - 2.0 * float(st.Atb[S] @ v) + float(Rv @ Rv)
    if not eta >= 1e-6 * st.bb:
        return math.nan
    return (math.sqrt(eta) if st.sqrt else eta) + float(c @ v)


def _projected_step(st: State, R, S, c, wS, x, y, pen):
    """A longer step when the step towards ``x`` crosses zeros: the projected arc.

    ``v(t) = P(wS + t(x − wS))``, ``P`` setting every coordinate that has changed sign to
    0, for ``t = 1, 1/2, …, 1/128`` while above the first crossing; the first ``v(t)`` whose
    objective is no worse than that of the truncated point ``y`` is taken, else ``y``.
    From a warm start of the previous problem dozens of coordinates cross at once, and the
    truncated step drops them one per step; the arc drops them together. Either point
    descends, and every step still drops a coordinate or ends on a face's exact minimum, so
    the iteration stays finite.
    """
    sg = np.sign(c)  # the face's signs (λᵢ > 0 where ``pen``); a joining coordinate has wᵢ = 0
    bad = pen & (x * sg <= 0)
    if np.count_nonzero(bad) < 2:
        return y
    f_y = _gram_objective(st, R, S, c, y)
    if not math.isfinite(f_y):
        return y
    d = x - wS
    t_first = float(np.min(wS[bad] / (wS[bad] - x[bad])))
    t = 1.0
    for _ in range(8):
        if not t > 2.0 * t_first:
            break
        v = wS + t * d
        v[pen & (v * sg <= 0)] = 0.0
        if _gram_objective(st, R, S, c, v) <= f_y:
            return v
        t *= 0.5
    return y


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
        q = zeta / rho
        sol = _cho_solve(R, np.column_stack([c - q, q]))
        Gi_g, Gi_q = sol[:, 0], sol[:, 1]
        den = 1.0 - float(q @ Gi_q)
        if not den > 1e-14:
            break
        x_new = x - rho * (Gi_g + Gi_q * (float(q @ Gi_g) / den))
        if np.any(x_new * sgn <= 0):
            break
        f1, z1, e1 = F(x_new)
        if not f1 < f0:
            break
        x, f0, zeta, eta = x_new, f1, z1, e1
    cand = np.zeros(w.size)
    cand[S] = x
    return cand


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
        q = AS.T @ r / rho
        sol = _cho_solve(R, np.column_stack([c - q, q]))
        Gi_g, Gi_q = sol[:, 0], sol[:, 1]
        den = 1.0 - float(q @ Gi_q)
        if not den > 1e-14:
            break
        x_new = x - rho * (Gi_g + Gi_q * (float(q @ Gi_g) / den))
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


def _finish_and_consider(st: State, stage: str, u_mu=None) -> bool:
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


# -- stage: active set -------------------------------------------------------------------
#: violators added at once after a cut step (doubling, up to 64, after each exact minimum);
#: a few rather than one: a warm start's face changes by several coordinates at once, and
#: each addition costs a step (the step counts are in the benchmark, ``cvxlspi bench solvers``)
_ADD0 = 4


def _unbounded_descent(R, c, w, S, sgn):
    r"""Leave a face on which the square-root objective is unbounded below, in place.

    On the face ``(S, s)`` with :math:`\nu^2 = c^\top G_{SS}^{-1} c > 1` (``c = λ_S ⊙ s``),
    the direction :math:`d = -G_{SS}^{-1}c` decreases the restricted objective from any
    point: :math:`\|r - t A_S d\| + c^\top(w_S + t d) \le \|r\| + c^\top w_S + t(\nu - \nu^2)`
    since :math:`\|A_S d\| = \nu`. The objective itself agrees with the restricted one until
    a penalized coordinate reaches 0, and is bounded below, so some coordinate does: ``w``
    moves to the first crossing (exact zeros there). Returns the mask of the coordinates
    to drop, or None when no coordinate crosses (round-off; the caller gives up).
    """
    d = -_cho_solve(R, c)
    wS = w[S]
    pen = sgn != 0
    cross = pen & (wS * d < 0)
    if not np.any(cross):
        return None
    t_i = -wS[cross] / d[cross]
    t = float(np.min(t_i))
    y = wS + t * d
    drop = np.zeros(S.size, dtype=bool)
    drop[np.flatnonzero(cross)[t_i <= t * (1 + 1e-12)]] = True
    drop |= pen & (y * sgn <= 0)
    y[drop] = 0.0
    w[S] = y
    return drop


def active_set(st: State, budget: int) -> bool:
    r"""Primal active-set (feature-sign) iterations on the Gram, from ``st.w``.

    Repeat: minimize the smooth objective on the support ``S`` with its signs fixed (the
    closed form of :func:`_restricted` from the Cholesky factor of :math:`G_{SS}`, extended
    when columns join, :func:`_append`); if a sign would flip, stop at the first zero
    crossing and drop the zeroed coordinates; otherwise add the worst KKT violators
    :math:`|\zeta_i| > \rho\lambda_i` (ρ = ‖r‖, or 1/2 for the LASSO; 4 after a cut step,
    twice as many after each exact minimum, up to 64) with the sign of
    :math:`\zeta_i`. Each untruncated step is the exact minimum on a distinct (support,
    sign) pair with a lower objective, so the iteration is finite (Lee, Battle, Raina, Ng,
    "Efficient sparse coding algorithms", NIPS 2006). When several signs would flip, the
    projected arc (:func:`_projected_step`) drops them in one step if that is no worse. A
    column that is (numerically) dependent on the support, or that cannot enter with its
    sign, is set aside. When no violator is left, the support finish refines on ``A`` and
    certifies. One step = one unit of budget. Returns True when certified optimal.

    The steps run compiled (:func:`solvers._cd_jit.active_set_run`, the same steps with the
    factor updated by a column at a time and by Givens rotations) whenever the whole Gram
    is at hand; a face whose minimum is unbounded or interpolates (rare) is handled by one
    step of :func:`_python_step`, the same iteration in numpy and LAPACK, which also runs
    the whole stage in residual mode.
    """
    f = _Face.start(st)
    kernel = _CompiledSteps(st) if st._G is not None else None
    spent, outcome = 0, None
    while spent < budget and outcome is None:
        if kernel is not None:
            code, used = kernel.run(f, budget - spent)
            spent += used
            st.steps += used
            if code == _KERNEL_KKT:
                outcome = "kkt"
                break
            if code == _KERNEL_BUDGET:
                break
            # an unbounded or interpolating face: one step in numpy, then the kernel again
        spent += 1
        st.steps += 1
        outcome = _python_step(st, f)
    st.w = f.w
    if outcome == "kkt":
        zeta, eta = f.kkt_zeta  # at f.w, from the KKT check that ended the stage
        return st.certify_on_gram(f.w, "active-set", zeta, eta) or _finish_and_consider(st, "active-set")
    return False


#: outcome codes of the compiled steps (:func:`solvers._cd_jit.active_set_run`) that end
#: the stage's loop; the others leave one step to :func:`_python_step`
_KERNEL_BUDGET, _KERNEL_KKT = 0, 1


class _Face:
    """The active set's state: the iterate ``w``, the support ``S`` with its signs ``sgn``
    (0 on unpenalized coordinates) and the upper factor ``R`` of :math:`G_{SS}`, the columns
    set aside, whether ``w`` is the minimum of its face, the violators to add next and the
    coordinates that joined last, and ``kkt_zeta``: ``(ζ, η)`` of the KKT check that found no
    violator (``η`` None when the kernel's: the caller forms it from ``ζ``). After compiled
    steps, ``R`` is formed from the kernel's factor only when a Python step reads it."""

    __slots__ = ("w", "S", "sgn", "_R", "_L", "banned", "at_min", "k_add", "n_new", "kkt_zeta")

    @property
    def R(self) -> np.ndarray:
        if self._R is None:
            L, m = self._L
            self._R = np.asfortranarray(np.tril(L[:m, :m]).T)
        return self._R

    @R.setter
    def R(self, R) -> None:
        self._R, self._L = R, None

    @classmethod
    def start(cls, st: State):
        """The face of the warm start: its support and the unpenalized columns, less those
        (numerically) in the span of the others."""
        f = cls()
        f.kkt_zeta = (None, None)
        f.w = st.w.copy()
        f.S = np.flatnonzero((f.w != 0) | st.free)
        R = _factor(st.block(f.S, f.S))
        if R is None:
            # a singular support (rank-deficient LSPI systems): the columns that are not in
            # the span of the ones before them, as they would join; w leaves the others at 0
            R, ok = _append(st, np.zeros((0, 0), order="F"), np.zeros(0, dtype=np.intp), f.S)
            f.w[f.S[~ok]] = 0.0
            f.S = f.S[ok]
        f.R = R
        f.banned = st.zero_col.copy()
        f.sgn = np.where(st.free[f.S], 0.0, np.sign(f.w[f.S]))
        f.at_min, f.k_add, f.n_new = f.S.size == 0, _ADD0, 0
        return f


class _CompiledSteps:
    """The buffers of the compiled steps for one solve, and the copies between them and a
    :class:`_Face` (at the start and around a step the kernel leaves to Python)."""

    def __init__(self, st: State):
        self.K, self.st = _kernels(), st  # compiled on first use only
        p = st.p
        self.L = np.empty((p, p))  # the factor's transpose, row-major (the kernel's layout)
        self.S = np.empty(p, dtype=np.int64)
        self.sgn = np.empty(p)
        self.banned = np.empty(p, dtype=bool)

    def run(self, f: _Face, budget: int):
        """Compiled steps from ``f`` (updated in place): ``(code, steps)``."""
        st, m = self.st, f.S.size
        if f._L is None or f._L[0] is not self.L:  # else the kernel's factor is still in place
            self.L[:m, :m] = f.R.T
        self.S[:m] = f.S
        self.sgn[:m] = f.sgn
        self.banned[:] = f.banned
        code, m, at_min, n_new, k_add, used, zeta = self.K.active_set_run(
            st.G, st.Atb, st.bb, st.diag, st.lam, st.zero_col, f.w, self.S, self.sgn, self.L, self.banned, int(m),
            bool(f.at_min), int(f.n_new), int(f.k_add), int(budget), st.sqrt, _ADD0)
        if code == _KERNEL_KKT:
            f.kkt_zeta = (zeta, None)
        f.S = self.S[:m].astype(np.intp)
        f.sgn = self.sgn[:m].copy()
        f._R, f._L = None, (self.L, m)
        f.banned = self.banned.copy()
        f.at_min, f.n_new, f.k_add = bool(at_min), int(n_new), int(k_add)
        return code, int(used)


def _python_step(st: State, f: _Face):
    """One step of the active set on ``f`` (in place), in numpy and LAPACK: None, or
    ``"kkt"`` (no violator left: ``f.w`` is to be certified) or ``"stop"`` (a
    zero-residual or unbounded face that the stage cannot leave: another stage)."""
    lam, diag, p = st.lam, st.diag, st.p
    w, S, R, sgn = f.w, f.S, f.R, f.sgn
    if not f.at_min:
        c = lam[S] * sgn
        x, why = _restricted(st, R, S, c, why=True) if S.size else (np.zeros(0), "ok")
        if x is None:
            if why == "unbounded" and f.n_new == 0:
                # the face of w itself (e.g. a warm start's) is unbounded: descend along
                # the ray to the first zero crossing and drop the coordinates that reach 0
                drop = _unbounded_descent(R, c, w, S, sgn)
                if drop is not None:
                    f.R = _shrink(st, R, S, drop)
                    f.S, f.sgn, f.k_add = S[~drop], sgn[~drop], 1
                    return None
            if why == "interpolates" or f.n_new == 0:
                st.interpolates = st.interpolates or why == "interpolates"
                return "stop"  # a zero-residual optimum: another stage
            # unbounded with the new coordinates: keep only the first (or set it aside)
            if f.n_new == 1:
                f.banned[S[-1]] = True
                m, f.n_new, f.at_min = S.size - 1, 0, True  # w is the minimum of the old face
            else:
                m, f.n_new = S.size - f.n_new + 1, 1
            f.S, f.sgn, f.R, f.k_add = S[:m], sgn[:m], R[:m, :m], 1
            return None
        f.n_new = 0
        pen = sgn != 0
        wS = w[S]
        new = pen & (wS == 0)
        if np.any(new & (x * sgn <= 0)):
            # a joining coordinate would leave its orthant: set it aside, keep the rest
            drop = new & (x * sgn <= 0)
            f.banned[S[drop]] = True
            keep = ~drop
            f.R = _shrink(st, R, S, drop)
            f.S, f.sgn = S[keep], sgn[keep]
            f.k_add = 1
            # without joining coordinates left, w is still the minimum of its own face
            f.at_min = not np.any(w[f.S][f.sgn != 0] == 0)
            return None
        y, crossed = _truncate(wS, x, pen)
        if crossed:
            y = _projected_step(st, R, S, c, wS, x, y, pen)
        w[S] = y
        if crossed:
            keep = (y != 0) | ~pen
            f.R = _shrink(st, R, S, ~keep)
            f.S, f.sgn = S[keep], sgn[keep]
            f.k_add = _ADD0
            return None
        f.at_min = True
        f.banned[:] = st.zero_col  # a new face: set-aside columns may enter again
        f.k_add = min(2 * f.k_add, 64)
        return None
    # at the minimum on (S, sgn): KKT on the other coordinates
    zeta, eta = st.zeta_eta(w)
    rho = np.sqrt(eta) if st.sqrt else 0.5
    viol = (np.abs(zeta) - rho * lam * (1.0 + 1e-9)) / np.sqrt(np.maximum(diag, 1e-300))
    viol[S] = -np.inf
    viol[f.banned] = -np.inf
    k = min(f.k_add, p)
    top = np.argpartition(-viol, k - 1)[:k] if k < p else np.arange(p)
    top = top[viol[top] > 0]
    if top.size == 0:
        f.kkt_zeta = (zeta, eta)  # the certificate's ζ and η at f.w
        return "kkt"
    top = top[np.argsort(-viol[top])]
    f.R, ok = _append(st, R, S, top)
    f.banned[top[~ok]] = True  # (numerically) in the span of the support
    f.n_new = int(np.count_nonzero(ok))
    if f.n_new:
        f.S = np.concatenate([S, top[ok]])
        f.sgn = np.concatenate([sgn, np.sign(zeta[top[ok]])])
        f.at_min = False
    return None


# -- stage: working-set coordinate descent -------------------------------------------------
def _cd_level(st: State, rel: float, budget: int, mu: float = 0.0, use_ws: bool = True, stall_rel: float = 1e-13):
    """CD until the Gram duality gap is ≤ ``rel · F`` (or ``budget`` sweeps, or a stall).

    Epochs of the compiled kernel on a working set — the support plus the worst
    scale-free KKT violators ``(|ζᵢ| − ρλᵢ)/√βᵢ``, of size ``max(2·nnz, 10)`` — each run
    until the working set's own gap is below 0.3× the full one; ``ζ`` and ``η`` are
    recomputed from the Gram between epochs. Without ``use_ws`` every epoch is one full
    sweep (the corrected Algorithm 1 with gap stopping). A stall (the objective decreased
    by less than ``stall_rel``·F over 3 gap checks while the gap is above tolerance — what
    happens at a zero residual) ends the level. Returns ``(code, eta)``.
    """
    K = _kernels()  # compiled on first use only
    p = st.p
    idx = np.arange(p, dtype=np.int64)
    mu2 = mu * mu
    w = st.w
    start = st.steps
    n_stall, F_prev = 0, np.inf
    score = np.empty(p)
    while True:
        zeta, eta = st.zeta_eta(w)
        gap, F = K.gram_gap(float(eta), zeta, w, st.lam, float(mu2), st.sqrt, idx, p)
        rec = dict(stage="cd", mu=mu, gram_gap=float(gap), objective=float(F), sweeps=st.steps - start)
        if gap <= rel * F:
            st.history.append(rec)
            return CONVERGED, eta
        if st.steps - start >= budget:
            st.history.append(rec)
            return MAX_SWEEPS, eta
        if F > F_prev - stall_rel * abs(F):
            n_stall += 1
            if n_stall >= 3:
                st.history.append(rec)
                return STALLED, eta
        else:
            n_stall = 0
        F_prev = min(F, F_prev)
        if use_ws:
            rho = np.sqrt(eta + mu2) if st.sqrt else 0.5
            nz = w != 0
            np.divide(np.abs(zeta) - rho * st.lam, np.sqrt(np.maximum(st.diag, 1e-300)), out=score)
            score[nz] = np.inf
            score[st.zero_col] = -np.inf
            m = max(2 * int(nz.sum()), 10)
            if m >= p:
                ws, m = idx, p
            else:
                ws = np.sort(np.argpartition(-score, m - 1)[:m]).astype(np.int64)
            target = max(0.3 * gap, rel * F)
            inner = min(200, budget - (st.steps - start))
        else:
            ws, m, target, inner = idx, p, 0.0, 1
        sw, _ = K.cd_epoch(st.G, st.Atb, st.bb, st.diag, st.lam, w, zeta, float(eta), float(mu2), st.sqrt, ws, int(m),
                           int(inner), float(target))
        st.steps += int(sw)


def kernel_cd(st: State, budget: int, rel0: float = 1e-3) -> bool:
    """Working-set CD to relative gaps ``rel0, rel0·1e-2, … , tol``, the support finish after
    each level (certified on ``A``). Returns True when certified optimal; ``st.stalled``
    tells the driver whether CD stalled (a zero-residual optimum)."""
    stop = st.steps + budget
    rel = max(rel0, st.tol)
    while st.steps < stop:
        code, _ = _cd_level(st, max(rel, st.tol), stop - st.steps)
        if code == CONVERGED and rel <= st.tol and st.consider(st.w, None, "cd"):
            return True
        if _finish_and_consider(st, "support"):
            return True
        if code == STALLED:
            st.stalled = True
            break
        if code == MAX_SWEEPS or rel <= st.tol:
            break
        rel *= 1e-2
    return st.consider(st.w, None, "cd")


def plain_cd(st: State, budget: int) -> bool:
    """The corrected Algorithm 1 alone: full cyclic sweeps stopped on the duality gap."""
    _cd_level(st, st.tol, budget, use_ws=False, stall_rel=1e-16)
    return st.consider(st.w, None, "cd")


# -- stages: the zero-residual regime of the square-root kinds -------------------------------
#: relative least-squares residual above which a tall or square system cannot interpolate (the LP is not tried)
_BP_RESIDUAL = 1e-9
#: simplex iterations allowed to the basis-pursuit LP (at least two per equality)
_BP_ITERATIONS = 1000


def basis_pursuit(st: State, budget: int) -> bool:
    r"""Weighted basis pursuit :math:`\min_w \sum_i\lambda_i|w_i|` s.t. :math:`Aw = b` on HiGHS.

    When the square-root LASSO's optimum interpolates (``r = 0``), it is this LP's
    solution, and the LP's equality marginals ``y`` (:math:`|a_i^\top y| \le \lambda_i`)
    are a dual point of the square-root LASSO as soon as ``‖y‖ ≤ 1`` — the certificate is
    then the LP's own duality gap. One LP solve = one unit of budget. Returns True when
    certified optimal (otherwise the optimum does not interpolate, or the LP failed). A tall
    or square ``A`` whose least-squares residual is above ``1e-9·‖b‖`` cannot interpolate:
    the LP is then not tried (the history says why).
    """
    if budget < 1 or not st.sqrt or "basis-pursuit" in st.tried or not (st.interpolates or st.stalled):
        return False
    st.tried.add("basis-pursuit")
    from scipy.optimize import linprog

    pr = st.problem
    A, b, lam = pr.A, pr.b, st.lam
    st.steps += 1
    if not st.interpolates and pr.n >= pr.p:
        # CD stalled on a tall or square system: the LP is feasible only if b ∈ range(A), and
        # HiGHS does not fail fast otherwise (it can run for minutes on a nearly consistent
        # system, or return a vertex far above the optimum on a rank-deficient one), so the
        # least-squares residual decides (a few Gram times)
        x, *_ = np.linalg.lstsq(A, b, rcond=None)
        rel = float(np.linalg.norm(b - A @ x)) / math.sqrt(st.bb)
        if not rel <= _BP_RESIDUAL:
            st.history.append(dict(stage="basis-pursuit", skipped=f"b is not in range(A): least-squares residual "
                                   f"{rel:.2e}·‖b‖ > {_BP_RESIDUAL:g}"))
            return False
    keep = ~st.zero_col
    Ak = A[:, keep]
    ck = lam[keep]
    # w = u − v, u, v ≥ 0
    # at most _BP_ITERATIONS simplex iterations (or two per equality, if more: a random
    # system needs about two per equality), as HiGHS's simplex can wander for thousands of
    # iterations on a rank-deficient LSTD-Q system
    res = linprog(np.concatenate([ck, ck]), A_eq=np.hstack([Ak, -Ak]), b_eq=b, bounds=(0, None), method="highs",
                  options={"maxiter": max(_BP_ITERATIONS, 2 * pr.n)})
    st.history.append(dict(stage="basis-pursuit", status=int(res.status), message=str(res.message),
                           iterations=int(getattr(res, "nit", -1))))
    if res.status != 0 or res.x is None:
        return False
    k = int(keep.sum())
    w = np.zeros(st.p)
    w[keep] = res.x[:k] - res.x[k:]
    mag = np.abs(w) * np.sqrt(st.diag)
    w[mag <= 1e-12 * float(mag.max(initial=0.0))] = 0.0  # the vertex's round-off entries
    y = np.asarray(res.eqlin.marginals, dtype=np.float64)
    if float(b @ y) < 0:  # the marginals' sign convention: the LP dual has bᵀy = Σλ|w| ≥ 0
        y = -y
    duals = [None, y, _shortest_dual(st, w, y)]
    if st.consider(w, duals, "basis-pursuit"):  # a vertex: exact zeros already
        st.w = w
        return True
    # the LP's dual is too long for the square-root LASSO's unit ball: leave the iterate to
    # the stages that build a shorter one (smoothing); the vertex is kept as a candidate
    st.bp_point = w
    return False


def _shortest_dual(st: State, w, y):
    r"""A shorter LP dual: on the segment from ``y`` to the minimum-norm solution ``v`` of
    :math:`A_S^\top v = \lambda_S\odot s`, the point closest to ``v`` that keeps
    :math:`|a_j^\top u| \le \lambda_j` off the support.

    Every point of the segment satisfies the support's equalities, so ``bᵀu = Σλ|w|`` and
    the point certifies ``w`` for the square-root LASSO as soon as ``‖u‖ ≤ 1``; the LP's
    own marginals ``y`` often have ``‖y‖ > 1`` (LP duals are not unique).
    """
    A, lam = st.problem.A, st.lam
    S = np.flatnonzero(w)
    if S.size == 0:
        return None
    v, *_ = np.linalg.lstsq(A[:, S].T, lam[S] * np.sign(w[S]), rcond=None)
    alpha, beta = A.T @ v, A.T @ y
    off = np.ones(st.p, dtype=bool)
    off[S] = False
    off &= lam > 0
    t = 0.0
    hi = off & (alpha > lam)
    lo = off & (alpha < -lam)
    with np.errstate(divide="ignore", invalid="ignore"):
        if np.any(hi):
            t = max(t, float(np.max((alpha[hi] - lam[hi]) / (alpha[hi] - beta[hi]))))
        if np.any(lo):
            t = max(t, float(np.max((-lam[lo] - alpha[lo]) / (beta[lo] - alpha[lo]))))
    t = min(max(t, 0.0), 1.0)
    return v + t * (y - v)


def smoothing(st: State, budget: int, level_budget: int = 500) -> bool:
    r"""Continuation on :math:`\sqrt{\|r\|^2+\mu^2}` from ``μ = 1e-2‖b‖`` down by 10× per level.

    Each level runs working-set CD on the smoothed problem (warm-started), then the support
    finish with the smoothed dual point :math:`u_\mu = r/\sqrt{\|r\|^2+\mu^2}` offered to the
    certificate. Returns True when certified optimal.
    """
    if not st.sqrt:
        return False
    pr = st.problem
    stop = st.steps + budget
    mu = 1e-2 * np.sqrt(st.bb)
    mu_min = 1e-9 * np.sqrt(st.bb)
    try:
        while mu >= mu_min and st.steps < stop:
            st.mu = mu
            code, eta = _cd_level(st, st.tol, min(level_budget, stop - st.steps), mu=mu)
            u_mu = (pr.b - pr.A @ st.w) / np.sqrt(eta + mu * mu)
            if code == MAX_SWEEPS and st.steps >= stop:
                break
            if _finish_and_consider(st, "smoothing", u_mu):
                return True
            mu *= 0.1
    finally:
        st.mu_last = st.mu
        st.mu = 0.0
    return False
