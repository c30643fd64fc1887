r"""What the stages of :mod:`solvers.cd` share during one solve: :class:`State`, and the Gram gap.

:class:`State` holds the problem's Gram statistics (or, in residual mode, its columns), the
iterate, the budget and the best point certified so far; :func:`gram_gap` is the duality gap
from the Gram statistics, the formula of :func:`solvers._cd_jit.gram_gap` in numpy.
"""

from __future__ import annotations

import math

import numpy as np

from ._certificate import evaluate
from ._problems import Problem, column_squares

__all__ = ["State", "gram_gap", "column_stats"]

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


#: the arrays :meth:`State.source` passes for the data a mode does not read (one kernel type)
_EMPTY2, _EMPTY1 = _readonly(np.empty((0, 0))), _readonly(np.empty(0))


def column_stats(problem: Problem):
    """``(Aᵀb, bᵀb, column norms²)`` of a problem whose Gram is not formed (residual mode).

    Kept in the problem's :class:`~solvers.Precomputed` like the Gram, so that the problems of a
    path (which share it) compute it once.
    """
    def compute():
        A, b = problem.A, problem.b
        return (np.ascontiguousarray(A.T @ b), float(b @ b), np.ascontiguousarray(column_squares(problem)))

    return problem.precomputed.get("cd_column_stats", compute)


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
        # from columns of A on demand, ζ from the residual (the active set reads the columns
        # themselves, :meth:`source`; the compiled CD kernel forms the Gram through :attr:`G`)
        self.residual_mode = "gram" not in problem.precomputed.computed() and problem.p > 2 * problem.n
        self._G = None
        self._At = self._b = None  # Aᵀ (C-contiguous) and b for the active set in residual mode
        if self.residual_mode:
            Atb, self.bb, diag = column_stats(problem)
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

    def source(self):
        """``(G, At, b)`` as :func:`solvers._cd_jit.active_set_run` reads them: the Gram and two
        empty arrays, or (residual mode) an empty Gram, ``Aᵀ`` (p × n, C-contiguous: a column of
        ``A`` per row) and ``b``, all read-only."""
        if self._G is not None:
            return self._G, _EMPTY2, _EMPTY1
        if self._At is None:
            self._At = _readonly(np.ascontiguousarray(self.problem.A.T, dtype=np.float64))
            self._b = _readonly(np.ascontiguousarray(self.problem.b, dtype=np.float64))
        return _EMPTY2, self._At, self._b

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


