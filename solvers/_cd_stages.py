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
    Primal active-set (feature-sign) iterations: the exact minimizer on a support and sign
    pattern in closed form, from an incrementally updated Cholesky factor. Finite, and
    independent of the conditioning that makes cyclic CD crawl. The steps are the compiled
    kernel :func:`solvers._cd_jit.active_set_run` (:mod:`solvers._cd_active`).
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

The support finish (:func:`support_finish`, :func:`gram_finish`, in
:mod:`solvers._cd_support`) is the closed-form minimizer on the current support and signs
(see :mod:`solvers.cd`), refined on ``A``. What the stages share is :class:`State`
(:mod:`solvers._cd_state`).
"""

from __future__ import annotations

import math

import numpy as np

from ._cd_active import active_set
from ._cd_state import State, _kernels, gram_gap
from ._cd_support import finish_and_consider, gram_finish, support_finish

__all__ = [
    "State", "gram_gap", "active_set", "kernel_cd", "plain_cd", "basis_pursuit", "smoothing", "support_finish",
    "gram_finish",
]

#: outcome codes of :func:`kernel_cd`'s inner runs
CONVERGED, MAX_SWEEPS, STALLED = 0, 1, 2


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
        if finish_and_consider(st, "support"):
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
            if finish_and_consider(st, "smoothing", u_mu):
                return True
            mu *= 0.1
    finally:
        st.mu_last = st.mu
        st.mu = 0.0
    return False
