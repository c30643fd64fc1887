"""Active-set Newton polishing of an approximate minimizer.

Interior-point methods stop at a duality gap ε; where the optimum is smooth in the
active coordinates the objective grows quadratically away from it, so the iterate is
only :math:`O(\\sqrt{\\varepsilon})` accurate in ``w``. Polishing guesses the active set and the
signs from the iterate, solves the reduced *smooth* problem by (a few steps of) Newton's
method, and keeps the result only if it is verifiably better: sign-consistent, an
objective no higher, and a strictly smaller :func:`~solvers.certificate` (or a strictly
lower objective: at a zero residual without a dual point the certificate cannot tell). The same idea
as OSQP's solution polishing.

For ``n > p`` all of the search runs on the compressed problem of
:mod:`solvers._compress` (``A → [R; 0]``, ``b → [z; c]`` from a cached Householder QR of
``[A, b]``), which has the same objective, gradient and certificate for every ``w`` in
``p + 1`` rows: a Newton step costs ``O(p|S|² + |S|³)`` (one Cholesky factorization of the
reduced Hessian; the SVD least-squares solve only as a fallback for a numerically singular
Hessian) instead of ``O(n|S|²)``. The point finally chosen is verified on the original
problem (objective and certificate from ``A`` and ``b``) before it replaces ``w``.

Without a penalty (least squares, all weights 0; the minimizers are the same for the
squared and the norm loss) the candidate is not a Newton step on the normal equations,
which square the conditioning, but the least-squares solution itself: an SVD solve of
the compressed (or, for ``n ≤ p``, the original) system with columns equilibrated,
followed by two steps of iterative refinement with the residual computed from ``A`` and
``b``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from ._certificate import RANK_RTOL, certificate, certificate_scale
from ._compress import compress
from ._problems import Problem

__all__ = ["polish"]

_THRESHOLDS = (1e-10, 1e-8, 1e-6, 1e-4)


def _solve_sym(H: np.ndarray, g: np.ndarray) -> np.ndarray:
    """Solution of ``H x = g`` (``H`` symmetric positive semi-definite).

    Cholesky when it succeeds with a small residual; otherwise the minimum-norm
    least-squares solution (SVD, ``gelsd``) of the numerically singular system.
    """
    try:
        cf = scipy.linalg.cho_factor(H, lower=False, check_finite=False)
        x = scipy.linalg.cho_solve(cf, g, check_finite=False)
        if np.all(np.isfinite(x)):
            res = float(np.linalg.norm(H @ x - g))
            if res <= 1e-10 * (float(np.linalg.norm(H, 1)) * float(np.linalg.norm(x)) + float(np.linalg.norm(g))):
                return x
    except np.linalg.LinAlgError:
        pass
    x, *_ = scipy.linalg.lstsq(H, g, lapack_driver="gelsd", check_finite=False)
    return x


def _newton(
    problem: Problem, w0: np.ndarray, S: np.ndarray, sigma: np.ndarray, max_iter: int = 8, hess: Problem | None = None
) -> np.ndarray | None:
    """Minimize the objective restricted to ``w_i = 0`` (i ∉ S), ``sign(w_i) = σ_i`` (σ_i ≠ 0).

    ``hess`` (default ``problem``) is an equivalent problem, e.g. the compressed proxy, whose
    columns give the Gram block ``A_Sᵀ A_S`` of the Hessian more cheaply.
    """
    A, b, loss = problem.A, problem.b, problem.loss
    A_S = A[:, S]
    H_S = (hess if hess is not None else problem).A[:, S]
    G_S = H_S.T @ H_S
    G_S = 0.5 * (G_S + G_S.T)
    lin, quad = problem.penalty.orthant(S, sigma)  # the penalty is smooth on the orthant
    v = w0[S].copy()
    nb = float(np.linalg.norm(b)) or 1.0

    def f(v):
        return loss.value(b - A_S @ v) + float(lin @ v) + float(quad @ (v * v))

    fv = f(v)
    nonsmooth_at_zero = loss.degree == 1  # ‖r‖ is not differentiable at r = 0
    if nonsmooth_at_zero and float(np.linalg.norm(b - A_S @ v)) <= 1e-9 * nb:
        # zero residual (b in range(A)): the loss is not smooth here; the candidate is the
        # interpolating point on the guessed support, kept only if it fits b exactly.
        cand, *_ = scipy.linalg.lstsq(A_S, b, lapack_driver="gelsd", check_finite=False)
        if float(np.linalg.norm(b - A_S @ cand)) > 1e-12 * nb:
            return None
        out = np.zeros(problem.p)
        out[S] = cand
        return out
    for _ in range(max_iter):
        r = b - A_S @ v
        if nonsmooth_at_zero and float(np.linalg.norm(r)) <= 1e-9 * nb:
            return None
        g = -(A_S.T @ loss.gradient(r)) + lin + 2.0 * quad * v
        H = loss.hessian(A_S, G_S, r)
        if np.any(quad > 0):
            H = H + np.diag(2.0 * quad)
        step = _solve_sym(H, -g)
        if not np.all(np.isfinite(step)):
            return None
        t = 1.0
        while t > 1e-4:
            cand = v + t * step
            fc = f(cand)
            if fc <= fv + 1e-16 * abs(fv):
                break
            t *= 0.5
        else:
            break
        moved = float(np.max(np.abs(cand - v))) if cand.size else 0.0
        v, fv = cand, fc
        if moved <= 1e-15 * (1.0 + float(np.max(np.abs(v)))):
            break
    out = np.zeros(problem.p)
    out[S] = v
    return out


def _search(problem: Problem, w: np.ndarray, dual) -> tuple[np.ndarray, np.ndarray | None]:
    """The best verified candidate on ``problem`` (``w`` itself when none is better)."""
    f0 = problem.objective(w)
    l1 = bool(np.any(problem.penalty.l1 > 0))
    g0 = certificate(problem, w, dual=dual)
    best, best_gap, best_f, best_support = w, g0, f0, None
    lam = problem.penalty.l1
    scale = np.abs(w) * np.linalg.norm(problem.A, axis=0)
    top = float(scale.max()) if scale.size else 0.0
    seen = set()
    if l1 and np.all(lam > 0):
        # w = 0 is the optimum for λ ≥ λ_max, where the interior point converges slowly
        zero = np.zeros(problem.p)
        fz = problem.objective(zero)
        if fz <= best_f + 1e-14 * max(abs(best_f), 1.0):
            gz = certificate(problem, zero, dual=dual)
            if gz < best_gap:
                best, best_gap, best_f, best_support = zero, gz, fz, np.zeros(0, dtype=np.intp)
    for tau in _THRESHOLDS if l1 else (0.0,):
        if l1:
            S_mask = (lam <= 0) | (scale > tau * top)
        else:
            S_mask = np.ones(problem.p, dtype=bool)
        key = S_mask.tobytes()
        if key in seen or not S_mask.any():
            continue
        seen.add(key)
        S = np.flatnonzero(S_mask)
        sigma = np.where(lam[S] > 0, np.sign(w[S]), 0.0)
        try:
            cand = _newton(problem, w, S, sigma)
        except (np.linalg.LinAlgError, ValueError):
            cand = None
        if cand is None or not np.all(np.isfinite(cand)):
            continue
        pos = lam[S] > 0
        if np.any(np.sign(cand[S][pos]) * sigma[pos] < 0):
            continue  # left the orthant: the active-set guess was wrong
        fc = problem.objective(cand)
        if fc > best_f + 1e-14 * max(abs(best_f), 1.0):
            continue
        gc = certificate(problem, cand, dual=dual)
        # keep a strictly lower objective, or an equal one with a smaller certificate
        if gc < best_gap or fc < best_f - 1e-15 * abs(best_f):
            best, best_gap, best_f, best_support = cand, gc, fc, S
    return best, best_support


def _column_scale(M: np.ndarray) -> np.ndarray:
    """Powers of two ``dᵢ ≈ 1/‖mᵢ‖`` (1 for zero columns): ``M·diag(d)`` has unit columns, exactly."""
    norms = np.linalg.norm(M, axis=0)
    pos = norms > 0
    return np.where(pos, 2.0 ** -np.round(np.log2(np.where(pos, norms, 1.0))), 1.0)


def _lstsq(M: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A least-squares solution of ``M x ≈ y`` (SVD, columns equilibrated, rank tolerance of the certificate)."""
    d = _column_scale(M)
    x, *_ = scipy.linalg.lstsq(M * d, y, cond=RANK_RTOL * max(M.shape), lapack_driver="gelsd", check_finite=False)
    return d * x


def least_squares(problem: Problem) -> np.ndarray | None:
    """The minimizer of ``‖b − Aw‖`` (no penalty), refined twice with the residual of ``A`` and ``b``."""
    A, b = problem.A, problem.b
    comp = None
    if problem.n > problem.p:
        try:
            comp = compress(problem)
        except (np.linalg.LinAlgError, ValueError):
            comp = None
    try:
        if comp is not None and comp.reduced:
            R = np.asarray(comp.M)
            w = _lstsq(R, np.asarray(comp.z))
            for _ in range(2):
                w = w + _lstsq(R, comp.from_original(b - A @ w)[0])
        else:
            w = _lstsq(A, b)
            for _ in range(2):
                w = w + _lstsq(A, b - A @ w)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return w if np.all(np.isfinite(w)) else None


def polish(problem: Problem, w, dual=None) -> tuple[np.ndarray, dict]:
    """Polish ``w``; return the better point and a small report.

    Parameters
    ----------
    problem : Problem
    w : ndarray of shape (p,)
        Approximate minimizer (e.g. from an interior-point method).
    dual : ndarray of shape (n,), optional
        A dual point offered by the solver, passed to :func:`~solvers.certificate`
        (needed to certify optima with a zero residual).

    Returns
    -------
    w : ndarray of shape (p,)
        The polished point if it was accepted, else ``w`` unchanged.
    report : dict
        ``{"polished": bool, "gap_before": float, "gap_after": float, "support": int}``.
    """
    w = np.asarray(w, dtype=np.float64)
    d = dual if problem.penalty.has_gap else None
    f0 = problem.objective(w)
    g0 = certificate(problem, w, dual=d)
    pen = problem.penalty
    if not np.any(pen.l1 != 0) and not np.any(pen.ridge != 0):
        # below 1e-12 of the status scale no solver's declared tolerance asks for more
        if g0 > 1e-12 * certificate_scale(problem, f0):
            with np.errstate(over="ignore", invalid="ignore"):
                cand = least_squares(problem)
            if cand is not None:
                fc = problem.objective(cand)
                gc = certificate(problem, cand)
                if gc < g0 and fc <= f0 + 1e-14 * max(abs(f0), 1.0) or fc < f0 - 1e-15 * abs(f0) and gc <= g0:
                    return cand, {"polished": True, "gap_before": float(g0), "gap_after": float(gc), "support": problem.p}
        return w, {"polished": False, "gap_before": float(g0), "gap_after": float(g0), "support": None}
    tries = []
    if problem.n > problem.p:
        try:
            comp = compress(problem)
            work = comp.proxy(problem)
        except (np.linalg.LinAlgError, ValueError):
            work = problem
        if work is not problem:
            wdual = None if d is None else np.append(*comp.from_original(d))
            tries.append((work, wdual))
    tries.append((problem, d))  # the original problem: only if a compressed candidate fails the check
    for work, wdual in tries:
        with np.errstate(over="ignore", invalid="ignore"):  # a wild Newton step is rejected, not reported
            cand, S = _search(work, w, wdual)
        if cand is w:
            break  # nothing better on the guessed supports
        if work is not problem and S.size:
            # iterative refinement: Newton steps with the gradient from A and b (O(n|S|) each)
            # and the Hessian block from the compressed factor
            sigma = np.where(problem.penalty.l1[S] > 0, np.sign(cand[S]), 0.0)
            try:
                ref = _newton(problem, cand, S, sigma, max_iter=2, hess=work)
            except (np.linalg.LinAlgError, ValueError):
                ref = None
            pos = problem.penalty.l1[S] > 0
            if ref is not None and np.all(np.isfinite(ref)) and not np.any(np.sign(ref[S][pos]) * sigma[pos] < 0):
                cand = ref
        support = int(S.size)
        # verify on the original problem (objective and certificate from A and b)
        fc = problem.objective(cand)
        if fc <= f0 + 1e-14 * max(abs(f0), 1.0):
            gc = certificate(problem, cand, dual=d)
            if gc < g0 or fc < f0 - 1e-15 * abs(f0):
                return cand, {"polished": True, "gap_before": float(g0), "gap_after": float(gc), "support": support}
    return w, {"polished": False, "gap_before": float(g0), "gap_after": float(g0), "support": None}
