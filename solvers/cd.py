r"""Gram-based coordinate descent for the LASSO and the (weighted) square-root LASSO.

The corrected Algorithm 1 of the thesis (ERRATA items 8–13), made exact in every regime:

* **Coordinate step.** The closed-form minimizer of
  :math:`x \mapsto \|\tilde b_i - c_i x\|_2 + \lambda_i|x|` with all its edge cases
  (:func:`coordinate_minimizer`, ERRATA item 11), applied cyclically with the
  incremental updates of η = ‖b − Aw‖² and ζ = Aᵀ(b − Aw) every time ``w_i`` changes
  (ERRATA items 12–13). For the LASSO it is soft-thresholding.
* **Stopping.** On the duality gap (ERRATA item 15, as in celer), never on ``max|Δw|``.
  η and ζ are recomputed from the Gram at every gap check.
* **Working sets** (celer/skglm): sweeps run on the support plus the worst KKT violators.
* **Support finish** (the converged Newton step on the support): with support ``S`` and
  signs ``s``, :math:`\min_{w_S} \|b - A_S w_S\| + (\lambda_S\odot s)^\top w_S` has the
  closed-form solution
  :math:`w_S = x_{LS} - \frac{\beta}{\sqrt{1-\nu^2}}\,G_{SS}^{-1}(\lambda_S\odot s)` with
  :math:`x_{LS} = G_{SS}^{-1}A_S^\top b`, :math:`\nu^2 = c^\top G_{SS}^{-1}c` and
  :math:`\beta = \|b - A_S x_{LS}\|` (for the LASSO: :math:`G_{SS}^{-1}(A_S^\top b - c/2)`).
  A step that would flip a sign is cut at the first zero crossing (a safeguarded line
  search: the objective is convex and decreasing along the segment up to there).
* **Zero residual** (``n ≤ p``, ``b ∈ range(A)``; ERRATA item 14). Plain cyclic CD stalls
  there above the optimum. The stall is detected (no decrease while the gap is large)
  and the solver switches to smoothing with continuation: ‖r‖ is replaced by
  :math:`\sqrt{\|r\|^2+\mu^2}` — the same closed form with ``α → α + μ²`` — and μ is
  decreased geometrically with warm starts. The smoothed dual point
  :math:`u_\mu = r/\sqrt{\|r\|^2+\mu^2}` and the interpolation dual
  :math:`v = A_S G_{SS}^{-1}(\lambda_S\odot s)` (plus the part of :math:`u_\mu`
  orthogonal to range(A_S)) are passed as ``info["dual"]`` so that the uniform
  certificate can certify an optimum with ``r = 0``.

Status ``optimal`` is returned only when the exact certificate
:func:`solvers.certificate` (evaluated on ``A`` itself) is ``≤ tol · objective(w)``
(a *relative* duality gap; default ``tol = 1e-10``). When the gap is above that but
below the rounding floor of the certificate itself (``16·eps·F·maxᵢ‖aᵢ‖/λᵢ``; only
reachable with tiny uniform λ on columns scaled over many orders) the status is
``optimal_inaccurate`` (``info["certificate_floor"]``). Otherwise the status is
``max_iter``, a :class:`~solvers.ConvergenceWarning` is issued and the best iterate is
returned.

References
----------
Thesis §4.3, eqs. (4.8)–(4.28), Algorithm 1; ERRATA items 8–15.
Massias, Gramfort, Salmon, "Celer: a fast solver for the Lasso with dual extrapolation", ICML 2018.
Bertrand et al., "Beyond L1: faster and better sparse models with skglm", NeurIPS 2022.
"""

from __future__ import annotations

import time
import warnings
from numbers import Integral, Real
from typing import Any

import numpy as np
import scipy.linalg as sla

from . import _cd_kernels as K
from ._base import BaseSolver
from ._certificate import certificate
from ._exceptions import ConvergenceWarning
from ._problems import Problem
from ._solution import Solution, Status

__all__ = ["CoordinateDescent", "coordinate_minimizer"]

_STRATEGIES = ("auto", "plain")
#: relative gap at which CD first hands over to the support finish (then ×1e-2 each retry)
_REL0 = 1e-3
#: sweeps of the first CD phase before the active-set finish is tried
_FIRST_BUDGET = 200
#: problems with at most this many columns try the active set after the first short phase
_AS_EARLY_MAX_P = 64


def _real(x, name):
    if isinstance(x, bool) or not isinstance(x, (Real, np.floating, np.integer)):
        raise TypeError(f"{name} must be a real number, got {type(x).__name__} {x!r}")
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return x


def coordinate_minimizer(alpha, beta, g, lam):
    r"""Closed-form minimizer of one coordinate of the square-root LASSO (ERRATA item 11).

    .. math::
        \hat x = \arg\min_x \sqrt{\alpha - 2 g x + \beta x^2} + \lambda |x|,
        \qquad \alpha = \|\tilde b\|^2,\ \beta = \|c\|^2,\ g = c^\top \tilde b,

    i.e. :math:`\arg\min_x \|\tilde b - c x\|_2 + \lambda|x|` (thesis eqs. 4.13–4.20).

    Parameters
    ----------
    alpha, beta, g, lam : float or array_like
        ``α ≥ 0``, ``β ≥ 0``, ``g`` real, ``λ ≥ 0`` (arrays are broadcast together).
        By Cauchy–Schwarz ``g² ≤ αβ``; a slightly negative ``αβ − g²`` (round-off) is
        clipped at 0.

    Returns
    -------
    float or ndarray
        :math:`\hat x = \mathrm{sign}(g)\,\max\!\big(0,\ |g|/\beta - (\lambda/\beta)\sqrt{(\alpha\beta-g^2)/(\beta-\lambda^2)}\big)`,
        and 0 when :math:`\alpha\lambda^2 \ge g^2` (ERRATA item 10; this includes
        :math:`\beta \le \lambda^2`) or :math:`\beta = 0` (zero column).

    Raises
    ------
    TypeError
        A non-numeric argument.
    ValueError
        Non-finite values, or ``alpha``, ``beta`` or ``lam`` negative.

    Examples
    --------
    >>> round(coordinate_minimizer(5, 2, 3, 0.5), 10)
    1.3110177635
    >>> coordinate_minimizer(9, 1, 3, 0.5)   # exact fit: g/β
    3.0
    """
    names = ("alpha", "beta", "g", "lam")
    vals = (alpha, beta, g, lam)
    if all(np.ndim(v) == 0 for v in vals):
        a, b_, gg, l_ = (_real(v, n) for v, n in zip(vals, names))
        for v, n in ((a, "alpha"), (b_, "beta"), (l_, "lam")):
            if v < 0:
                raise ValueError(f"{n} must be >= 0, got {v!r}")
        return float(K.cmin_sqrt(a, b_, gg, l_))
    arrs = []
    for v, n in zip(vals, names):
        try:
            arr = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"{n} must be a real number or array, got {type(v).__name__}") from exc
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{n} must contain only finite values, got NaN/inf")
        if n != "g" and np.any(arr < 0):
            raise ValueError(f"{n} must be >= 0, got minimum {arr.min():g}")
        arrs.append(arr)
    try:
        bc = np.broadcast_arrays(*arrs)
    except ValueError as exc:
        raise ValueError(f"alpha, beta, g, lam must broadcast together, got shapes {[a.shape for a in arrs]}") from exc
    shape = bc[0].shape
    flat = [np.ascontiguousarray(x.ravel()) for x in bc]
    out = np.empty(flat[0].size)
    K.cmin_sqrt_array(*flat, out)
    return out.reshape(shape)


class CoordinateDescent(BaseSolver):
    r"""Compiled Gram coordinate descent (``"cd"``) for ``lasso``, ``sqrt-lasso``, ``wsqrt-lasso``.

    Parameters
    ----------
    tol : float, default 1e-10
        Relative duality-gap tolerance: ``optimal`` means
        ``certificate(problem, w) ≤ tol · objective(w)`` (hence
        ``objective(w) − objective(w*) ≤ tol/(1 − tol) · objective(w*)``).
    max_iter : int, default 10000
        Budget of coordinate sweeps (a sweep = one pass over the current working set).
    strategy : {"auto", "plain"}, default "auto"
        ``"auto"``: working sets, support finish and smoothing continuation (exact in every
        regime). ``"plain"``: the corrected Algorithm 1 only — full cyclic sweeps stopped
        on the duality gap. It is kept to demonstrate ERRATA item 14: at a zero residual
        it stalls above the optimum and honestly reports ``max_iter``.
    fallback : bool, default True
        Last resort when CD (with smoothing) stalls without a certificate: one Clarabel
        solve of the compressed problem (``A`` replaced by ``R`` of a thin QR when
        n > p), followed by the exact support finish. When it ran,
        ``solution.info["fallback"]`` is ``"clarabel-compressed"`` (the
        :class:`~solvers.reference.ClarabelSolver` compressed formulation, its warnings
        silenced: the point is certified here); it is never used when ``max_iter`` runs out.
    verbose : bool, default False
        Print one line per phase.

    Every option can also be given per call: ``solvers.solve(p, "cd", tol=1e-8)``.

    Notes
    -----
    Square-root kinds:

    .. math:: \min_w \|b - Aw\|_2 + \sum_i \lambda_i |w_i|

    LASSO: :math:`\min_w \|b - Aw\|_2^2 + \sum_i \lambda_i|w_i|`. Only the cached Gram
    statistics of :attr:`Problem.gram` enter the sweeps; ``A`` itself is used a few times
    per solve (matrix-vector products) for the support finish and the final certificate,
    where the Gram's cancellation ``bb − 2wᵀAtb + wᵀGw`` would limit the accuracy to
    about √eps·‖b‖ when the residual is small.

    ``solution.info`` holds ``phase`` (which step certified the optimum: ``"cd"``,
    ``"support"`` or ``"smoothing"``), ``mu`` (last smoothing level, 0 if none),
    ``sweeps``, ``support_size``, ``dual`` (the certifying dual point, if not the
    residual-based one) and ``history``.
    """

    name = "cd"
    kinds = frozenset({"lasso", "sqrt-lasso", "wsqrt-lasso"})

    def __init__(
        self, *, tol: float = 1e-10, max_iter: int = 10000, strategy: str = "auto", fallback: bool = True, verbose: bool = False
    ):
        self.options = self._validate(
            dict(tol=tol, max_iter=max_iter, strategy=strategy, fallback=fallback, verbose=verbose)
        )

    # -- options ------------------------------------------------------------------------
    @staticmethod
    def _validate(opts: dict[str, Any]) -> dict[str, Any]:
        tol = opts["tol"]
        if isinstance(tol, bool) or not isinstance(tol, (Real, np.floating)):
            raise TypeError(f"tol must be a float, got {type(tol).__name__} {tol!r}")
        if not (0 < float(tol) < 1):
            raise ValueError(f"tol must be in (0, 1), got {tol!r}")
        mi = opts["max_iter"]
        if isinstance(mi, bool) or not isinstance(mi, (Integral, np.integer)):
            raise TypeError(f"max_iter must be an int, got {type(mi).__name__} {mi!r}")
        if mi < 1:
            raise ValueError(f"max_iter must be >= 1, got {mi!r}")
        if opts["strategy"] not in _STRATEGIES:
            raise ValueError(f"strategy must be one of {_STRATEGIES}, got {opts['strategy']!r}")
        for key in ("verbose", "fallback"):
            if not isinstance(opts[key], (bool, np.bool_)):
                raise TypeError(f"{key} must be a bool, got {type(opts[key]).__name__}")
        return dict(
            tol=float(tol), max_iter=int(mi), strategy=opts["strategy"], fallback=bool(opts["fallback"]),
            verbose=bool(opts["verbose"]),
        )

    def __repr__(self) -> str:
        o = self.options
        return f"CoordinateDescent(tol={o['tol']:g}, max_iter={o['max_iter']}, strategy={o['strategy']!r})"

    # -- solve --------------------------------------------------------------------------
    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        """Solve ``problem``; see the class docstring for the options and the statuses."""
        unknown = set(options) - set(self.options)
        if unknown:
            raise TypeError(f"unknown option(s) {sorted(unknown)} for solver 'cd'; expected some of {sorted(self.options)}")
        if not isinstance(problem, Problem):
            raise TypeError(f"problem must be a solvers.Problem, got {type(problem).__name__}")
        if not self.supports(problem):
            raise ValueError(f"solver 'cd' supports {sorted(self.kinds)} problems, got {problem.kind!r}")
        opts = self._validate({**self.options, **options})
        t0 = time.perf_counter()
        run = _Run(problem, warm_start, opts)
        sol = run.solve()
        return Solution(
            w=sol["w"],
            objective=sol["objective"],
            status=sol["status"],
            solver=self.name,
            iterations=sol["sweeps"],
            gap=sol["gap"],
            solve_time=time.perf_counter() - t0,
            raw_status=sol["raw_status"],
            info=sol["info"],
        )


class _Run:
    """State of one solve (kept out of the solver object, which is shared)."""

    def __init__(self, problem: Problem, warm_start, opts):
        self.problem = problem
        self.opts = opts
        self.tol = opts["tol"]
        self.sqrt = bool(problem.sqrt_loss)
        gram = problem.gram
        self.G = gram.G if gram.G.flags.c_contiguous else np.ascontiguousarray(gram.G)
        self.Atb = np.ascontiguousarray(gram.Atb, dtype=np.float64)
        self.bb = float(gram.bb)
        self.lam = np.ascontiguousarray(problem.weights, dtype=np.float64)
        self.diag = np.ascontiguousarray(np.diag(self.G), dtype=np.float64)
        self.zero_col = self.diag <= 0.0
        p = problem.p
        w = np.zeros(p) if warm_start is None else np.array(problem._check_w(warm_start, "warm_start"), dtype=np.float64)
        w[self.zero_col] = 0.0
        self.w = w
        self.zeta = np.empty(p)
        self.sweeps = 0
        self.history: list[dict[str, Any]] = []
        self.any_zero_weight = bool(np.any(self.lam <= 0))
        self.best = None  # (objective, w, dual, gap, phase)
        self.fallback = opts["fallback"]
        self.used_fallback = None
        self._cols = None  # (support bytes, A[:, S])
        self._last_nr = None  # (w, ‖b − Aw‖)

    # -- helpers ------------------------------------------------------------------------
    def log(self, msg):
        if self.opts["verbose"]:
            print(f"[cd] {msg}")

    def cd(self, mu, tol_rel, use_ws=True, budget=None, stall_rel=1e-13):
        budget = self.opts["max_iter"] - self.sweeps if budget is None else budget
        sweeps, eta, gap, F, code = K.cd_run(
            self.G, self.Atb, self.bb, self.diag, self.lam, self.w, self.zeta, mu * mu, self.sqrt,
            tol_rel, max(budget, 0), use_ws, 200, stall_rel,
        )
        self.sweeps += int(sweeps)
        rec = dict(phase="cd", mu=mu, sweeps=int(sweeps), gram_gap=float(gap), objective=float(F), code=int(code))
        self.history.append(rec)
        self.log(f"CD mu={mu:.3g}: {sweeps} sweeps, gram gap {gap:.3e}, F {F:.12g}, code {code}")
        return code, float(eta)

    def _columns(self, S):
        """``A[:, S]`` as a contiguous block, cached for the last support (the support
        finish, its polish and the certificate of its candidate share it)."""
        key = S.tobytes()
        if self._cols is not None and self._cols[0] == key:
            return self._cols[1]
        AS = np.ascontiguousarray(self.problem.A[:, S])
        self._cols = (key, AS)
        return AS

    def _Aw(self, w):
        """``A @ w`` through the cached column block when ``w`` lives on the cached support."""
        if self._cols is not None:
            S = np.flatnonzero(w)
            if S.tobytes() == self._cols[0] or (S.size and np.all(np.isin(S, np.frombuffer(self._cols[0], dtype=S.dtype)))):
                cols = np.frombuffer(self._cols[0], dtype=S.dtype)
                return self._cols[1] @ w[cols]
        return self.problem.A @ w

    def _residual_norm(self, w):
        """``‖b − Aw‖`` (remembered for the last ``w``: the certificate floor reuses it)."""
        if self._last_nr is not None and np.array_equal(self._last_nr[0], w):
            return self._last_nr[1]
        nr = float(np.linalg.norm(self.problem.b - self._Aw(w)))
        self._last_nr = (w.copy(), nr)
        return nr

    def exact_gap(self, w, dual=None):
        """The certificate of :func:`solvers.certificate`, with as few products with A as possible."""
        pr = self.problem
        if self.any_zero_weight:
            F = pr.objective(w)
            return certificate(pr, w, dual=dual), F
        A, b, lam = pr.A, pr.b, self.lam
        r = b - self._Aw(w)
        pen = float(lam @ np.abs(w))
        nr = float(np.linalg.norm(r))
        self._last_nr = (w.copy(), nr)
        F = (nr if self.sqrt else nr * nr) + pen
        ratio = float(np.max(np.abs(A.T @ r) / lam))
        if self.sqrt:
            scale = max(nr, ratio)
            gap = F - (float(b @ r) / scale if scale > 0 else 0.0)
        else:
            th = 2.0 * min(1.0, 1.0 / (2.0 * ratio)) if ratio > 0 else 2.0
            gap = F - (th * float(b @ r) - 0.25 * th * th * nr * nr)
        gap = max(gap, 0.0)
        if dual is not None:
            u = dual
            ratio_u = float(np.max(np.abs(A.T @ u) / lam))
            if self.sqrt:
                scale = max(1.0, float(np.linalg.norm(u)), ratio_u)
                gap = min(gap, max(F - float(b @ u) / scale, 0.0))
            else:
                u = u / max(1.0, ratio_u)
                gap = min(gap, max(F - float(b @ u - 0.25 * (u @ u)), 0.0))
        return gap, F

    def consider(self, w, dual, phase):
        """Certify ``w`` exactly; remember the best point. Returns True if certified optimal."""
        duals = dual if isinstance(dual, list) else [dual]
        best_gap, best_dual, F = np.inf, None, None
        for u in duals:
            gap, F = self.exact_gap(w, u)
            if gap < best_gap:
                best_gap, best_dual = gap, u
        self.history.append(dict(phase=phase, objective=F, gap=best_gap))
        self.log(f"{phase}: exact objective {F:.14g}, certificate {best_gap:.3e} (need <= {self.tol * F:.3e})")
        if self.best is None or (best_gap <= self.tol * F, -F) > (self.best[3] <= self.tol * self.best[0], -self.best[0]):
            self.best = (F, w.copy(), best_dual, best_gap, phase)
        return best_gap <= self.tol * F

    # -- support finish -----------------------------------------------------------------
    def support_finish(self, u_mu=None):
        """Exact minimizer on the current support and signs (see module docstring).

        Returns ``(w_candidate, duals, truncated)``, or None if the support system is
        singular / unbounded. ``truncated``: a sign would flip, so the candidate is the
        point where the segment from ``w`` first crosses zero.
        """
        w = self.w
        S = np.flatnonzero(w)
        if S.size == 0:
            return None
        A, b = self.problem.A, self.problem.b
        p = w.size
        sgn = np.sign(w[S])
        c = self.lam[S] * sgn
        try:
            cf = sla.cho_factor(self.G[np.ix_(S, S)], lower=False, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            return None
        R = cf[0]
        d = np.abs(np.diag(R))
        if d.min() <= 1e-7 * d.max():  # numerically rank deficient support (duplicates)
            return None
        AS = self._columns(S)

        def A_S(x):
            return AS @ x

        duals: list = [None]
        if self.sqrt:
            x_ls = sla.cho_solve(cf, self.Atb[S], check_finite=False)
            # one step of iterative refinement on A itself: β = ‖b − A_S x_LS‖ must not
            # come from the Gram's cancellation
            r0 = b - A_S(x_ls)
            x_ls += sla.cho_solve(cf, AS.T @ r0, check_finite=False)
            r0 = b - A_S(x_ls)
            beta = float(np.linalg.norm(r0))
            z = sla.cho_solve(cf, c, check_finite=False)
            nu2 = float(c @ z)
            if not (nu2 < 1.0):
                return None
            t = beta / np.sqrt(1.0 - nu2)
            x = x_ls - t * z
            if beta > 1e-6 * np.sqrt(self.bb):
                x = self._newton_polish(cf, AS, x, c)
            if beta <= 1e-6 * np.sqrt(self.bb):
                # (near) interpolation: offer the dual points that survive r → 0
                v = A_S(z)
                duals.append(v)
                if beta > 0:
                    duals.append(v + np.sqrt(1.0 - nu2) * r0 / beta)
                if u_mu is not None:
                    y = sla.cho_solve(cf, AS.T @ u_mu, check_finite=False)
                    duals.append(v + (u_mu - A_S(y)))
        else:
            x = sla.cho_solve(cf, self.Atb[S] - 0.5 * c, check_finite=False)
            for _ in range(2):  # iterative refinement with residuals from A
                r0 = b - A_S(x)
                x += sla.cho_solve(cf, AS.T @ r0 - 0.5 * c, check_finite=False)
        bad = x * sgn <= 0
        truncated = bool(np.any(bad))
        wS = w[S]
        if truncated:
            # safeguarded step: go from w_S towards x until the first sign change
            steps = wS[bad] / (wS[bad] - x[bad])
            tmax = float(np.min(steps))
            x = wS + tmax * (x - wS)
            hit = np.flatnonzero(bad)[steps <= tmax * (1 + 1e-12)]
            x[hit] = 0.0
            x[x * sgn < 0] = 0.0
        cand = np.zeros(p)
        cand[S] = x
        return cand, duals, truncated

    def _newton_polish(self, cf, AS, x, c, steps=2):
        """Newton steps on the support with residuals from ``A`` (accuracy beyond the Gram).

        Gradient ``−A_Sᵀr/‖r‖ + c``, Hessian ``(G_SS − ζζᵀ/‖r‖²)/‖r‖`` inverted by
        Sherman–Morrison on the Cholesky factor of ``G_SS``; a step is kept only if the
        exact objective decreases.
        """
        b = self.problem.b

        def F(xx):
            r = b - AS @ xx
            return float(np.linalg.norm(r)) + float(c @ xx), r

        f0, r = F(x)
        for _ in range(steps):
            rho = float(np.linalg.norm(r))
            if rho <= 0:
                break
            zeta = AS.T @ r
            grad = -zeta / rho + c
            q = zeta / rho
            Gi_g = sla.cho_solve(cf, grad, check_finite=False)
            Gi_q = sla.cho_solve(cf, q, check_finite=False)
            den = 1.0 - float(q @ Gi_q)
            if not (den > 1e-14):
                break
            step = rho * (Gi_g + Gi_q * (float(q @ Gi_g) / den))
            x_new = x - step
            f1, r1 = F(x_new)
            if not (f1 < f0):
                break
            x, f0, r = x_new, f1, r1
        return x

    # -- active set ---------------------------------------------------------------------
    def _restricted_gram(self, S, sgn):
        """Minimizer of the smooth problem on ``(S, sgn)`` from the Gram only, or None."""
        L, ok = K.chol(np.ascontiguousarray(self.G[np.ix_(S, S)]))
        if not ok:
            return None
        d = np.diag(L)
        if d.min() <= 1e-7 * d.max():
            return None
        c = self.lam[S] * sgn
        if not self.sqrt:
            return K.chol_solve(L, self.Atb[S] - 0.5 * c)
        x_ls = K.chol_solve(L, np.ascontiguousarray(self.Atb[S]))
        beta2 = self.bb - float(self.Atb[S] @ x_ls)
        z = K.chol_solve(L, c)
        nu2 = float(c @ z)
        if not (nu2 < 1.0) or not (beta2 > 1e-12 * self.bb):
            return None  # unbounded on the orthant's span, or (near) interpolation
        return x_ls - np.sqrt(beta2 / (1.0 - nu2)) * z

    def early_handover(self):
        """CD in short stages (relative Gram gap 1e-1 → :data:`_REL0`, ×0.7 each), trying
        :meth:`gram_finish` after every stage.

        A candidate is certified on ``A`` only once its Gram gap is below ``tol/2``
        (screening costs p·|S| flops, no product with ``A``). Each restart of the kernel
        also re-selects the working set, which alone saves sweeps on the ill-conditioned
        Laplace Grams. Returns True if certified optimal; otherwise ``self.w`` is the CD
        iterate at relative gap ≈ :data:`_REL0` and the driver continues as before.
        """
        p = self.w.size
        idx = np.arange(p)
        z = np.empty(p)
        rel = 1e-1
        while rel > _REL0:
            budget = min(4 * 500, self.opts["max_iter"] - self.sweeps)
            if budget <= 0:
                return False
            code, _ = self.cd(0.0, rel, budget=budget)
            if code != K.CONVERGED:
                return False
            cand = self.gram_finish()
            if cand is not None:
                eta = K.gram_state(self.G, self.Atb, self.bb, cand, z)
                gap, F = K.gram_gap(eta, z, cand, self.lam, 0.0, True, idx, p)
                if gap <= 0.5 * self.tol * F and self.consider(cand, None, "support"):
                    return True
            rel *= 0.7
        return False

    def gram_finish(self, steps=2):
        r"""The support finish computed from the Gram only, or None.

        The closed form on the current support and signs (:meth:`_restricted_gram`), then
        up to ``steps`` Newton steps on the smooth objective
        :math:`\sqrt{bb - 2x^\top A_S^\top b + x^\top G_{SS}x} + c^\top x` (same
        Sherman–Morrison Hessian as :meth:`_newton_polish`), kept only while the Gram
        objective decreases. None when a sign would flip, the support system is singular,
        or the optimum (nearly) interpolates — there the Gram's cancellation is too coarse
        and :meth:`support_finish` refines on ``A``. The candidate is never trusted: the
        caller certifies it on ``A``.
        """
        w = self.w
        S = np.flatnonzero(w)
        if S.size == 0 or not self.sqrt:
            return None
        sgn = np.sign(w[S])
        x = self._restricted_gram(S, sgn)
        if x is None or np.any(x * sgn <= 0):
            return None
        GS = np.ascontiguousarray(self.G[np.ix_(S, S)])
        L, ok = K.chol(GS)
        if not ok:
            return None
        AtbS = self.Atb[S]
        c = self.lam[S] * sgn

        def F(xx):
            zeta = AtbS - GS @ xx
            eta = max(self.bb - float(xx @ (AtbS + zeta)), 0.0)
            return np.sqrt(eta) + float(c @ xx), zeta, eta

        f0, zeta, eta = F(x)
        for _ in range(steps):
            rho = np.sqrt(eta)
            if not rho > 1e-6 * np.sqrt(self.bb):
                return None
            q = zeta / rho
            grad = c - q
            Gi_g = K.chol_solve(L, grad)
            Gi_q = K.chol_solve(L, q)
            den = 1.0 - float(q @ Gi_q)
            if not (den > 1e-14):
                break
            x_new = x - rho * (Gi_g + Gi_q * (float(q @ Gi_g) / den))
            if np.any(x_new * sgn <= 0):
                break
            f1, z1, e1 = F(x_new)
            if not (f1 < f0):
                break
            x, f0, zeta, eta = x_new, f1, z1, e1
        cand = np.zeros(w.size)
        cand[S] = x
        return cand

    def _gram_objective(self, S, x):
        GS = self.G[np.ix_(S, S)]
        eta = max(self.bb - 2.0 * float(self.Atb[S] @ x) + float(x @ GS @ x), 0.0)
        return (np.sqrt(eta) if self.sqrt else eta) + float(self.lam[S] @ np.abs(x))

    def active_set(self, max_steps=None, add_max=None):
        r"""Primal active-set (feature-sign) iterations on the Gram, from ``self.w``.

        Repeat: minimize the smooth objective on the current support ``S`` with its signs
        fixed (a Cholesky solve on :math:`G_{SS}`); if a sign would flip, stop at the first
        zero crossing (the objective decreases strictly along the segment up to there) and
        drop the zeroed coordinates; otherwise add the worst KKT violators
        :math:`|\zeta_i| > \rho\lambda_i` (ρ = ‖r‖, or 1/2 for the LASSO) with the sign of
        :math:`\zeta_i`. Every untruncated step is the exact minimum on a distinct
        ``(S, sign)`` pair with a strictly lower objective, so the iteration is finite
        (Lee, Battle, Raina, Ng, "Efficient sparse coding algorithms", NIPS 2006). It is
        exact and fast whenever the supports' Grams are well conditioned, where cyclic CD
        crawls (an ill-conditioned small LASSO needs thousands of sweeps). The final
        candidate is certified by :meth:`support_finish` (refined on ``A``). Each step
        counts as one sweep against ``max_iter``. Returns True if certified optimal.
        """
        p = self.w.size
        default = 4 * min(p, 200) + 20
        max_steps = default if max_steps is None else max(0, min(max_steps, default))
        w = self.w.copy()
        banned = np.zeros(p, dtype=bool)
        at_min = False  # w is the exact minimum on its own (support, signs)
        for step in range(max_steps):
            self.sweeps += 1  # an active-set step counts against max_iter like a sweep
            S = np.flatnonzero(w)
            zeta = self.Atb - self.G[:, S] @ w[S] if S.size else self.Atb.copy()
            if S.size:
                eta = max(self.bb - float(w[S] @ (self.Atb[S] + zeta[S])), 0.0)
            else:
                eta = self.bb
            rho = np.sqrt(eta) if self.sqrt else 0.5
            viol = (np.abs(zeta) - rho * self.lam * (1.0 + 1e-9)) / np.sqrt(np.maximum(self.diag, 1e-300))
            viol[w != 0] = -np.inf
            viol[self.zero_col | banned] = -np.inf
            order = np.argsort(-viol)
            k_add = add_max if add_max is not None else max(1, S.size // 4)
            new = order[:k_add]
            new = new[viol[new] > 0]
            if new.size == 0 and at_min:
                # KKT on the zeros holds (to the Gram's accuracy): certify on A
                self.w[:] = w
                fin = self.support_finish()
                if fin is None:
                    return False
                cand, duals, truncated = fin
                ok = self.consider(cand, duals if not truncated else [None], "active-set")
                if ok or self.problem.objective(cand) <= self.problem.objective(w):
                    self.w[:] = cand
                return ok
            S2 = np.union1d(S, new)
            if S2.size == 0:
                self.w[:] = 0.0
                return self.consider(self.w.copy(), None, "active-set")
            sgn = np.sign(w[S2])
            is_new = sgn == 0
            sgn[is_new] = np.sign(zeta[S2][is_new])
            x = self._restricted_gram(S2, sgn)
            if x is None:
                self.w[:] = w
                return False
            wS = w[S2]
            bad = (x * sgn <= 0)
            if not np.any(bad):
                w[S2] = x
                banned[:] = False
                at_min = True
                continue
            old_bad = bad & ~is_new
            if np.any(old_bad):
                steps = wS[old_bad] / (wS[old_bad] - x[old_bad])
                tmax = float(np.min(steps))
            else:
                tmax = 1.0
            y = wS + tmax * (x - wS)
            y[y * sgn <= 0] = 0.0  # the crossing coordinates and new ones pointing the wrong way
            if old_bad.any():
                y[np.flatnonzero(old_bad)[steps <= tmax * (1 + 1e-12)]] = 0.0
            f_old = self._gram_objective(S2, wS)
            f_new = self._gram_objective(S2, y)
            if not (f_new < f_old) and not np.any(y[~is_new] != wS[~is_new]):
                banned[S2[is_new]] = True  # no progress with these additions: try others
                continue
            if not (f_new <= f_old):
                banned[S2[is_new]] = True
                continue
            w[S2] = y
            at_min = False
        self.w[:] = w
        return False

    # -- last resort --------------------------------------------------------------------
    def clarabel_fallback(self):
        """Compressed Clarabel solve (:class:`solvers.reference.ClarabelSolver`, A → R of a
        thin QR when n > p, no cvxpy); returns ``(w, dual or None)``.

        Its point is certified below, never trusted: its warnings are silenced here.
        """
        from .reference import ClarabelSolver

        impl = ClarabelSolver(formulation="compressed", polish=False, tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                              tol_feas=1e-12, max_iter=500)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = impl.solve(self.problem)
        except Exception as exc:  # noqa: BLE001 - a backend failure must not hide the CD result
            self.log(f"clarabel fallback failed: {exc}")
            return None, None
        self.history.append(dict(phase="fallback", status=str(sol.raw_status)))
        return np.asarray(sol.w, dtype=np.float64), sol.info.get("dual")

    def run_fallback(self):
        """Clarabel, then the exact support finish from its (thresholded) point."""
        w_c, dual = self.clarabel_fallback()
        if w_c is None:
            return False
        self.used_fallback = "clarabel-compressed"
        w_c = w_c.copy()
        w_c[self.zero_col] = 0.0
        if self.consider(w_c, [dual], "fallback"):
            return True
        # an interior-point point has no exact zeros: try a few scale-free thresholds for
        # the support, then the exact support finish
        mag = np.abs(w_c) * np.sqrt(np.maximum(self.diag, 0.0))
        top = max(float(mag.max()), 1e-300)
        for thr in (1e-9, 1e-7, 1e-5, 1e-3):
            self.w[:] = np.where(mag > thr * top, w_c, 0.0)
            fin = self.support_finish(dual)
            if fin is not None:
                cand, duals, truncated = fin
                if not truncated and self.consider(cand, duals + [dual], "fallback"):
                    return True
        self.w[:] = w_c
        return False

    # -- driver -------------------------------------------------------------------------
    def solve(self) -> dict[str, Any]:
        pr, opts = self.problem, self.opts
        if self.bb == 0.0:
            w = np.zeros(pr.p)
            return self.result(w, 0.0, 0.0, None, Status.OPTIMAL, "b = 0", "trivial")
        if opts["strategy"] == "plain":
            code, _ = self.cd(0.0, self.tol, use_ws=False, stall_rel=1e-16)
            self.consider(self.w, None, "cd")
            return self.finish(code)

        rel = _REL0
        mu = 0.0
        mu_min = 1e-9 * np.sqrt(self.bb)
        level_budget = 500  # sweeps per smoothing level before giving up on smoothing
        code = K.CONVERGED
        # small problems: a short CD phase, then the active set (exact in a few Cholesky
        # solves where badly scaled columns make CD crawl); larger ones try it before the fallback
        tried_active_set = pr.p > _AS_EARLY_MAX_P
        if self.sqrt and tried_active_set and self.early_handover():
            return self.finish(K.CONVERGED)
        while True:
            # a phase that crawls (ill-conditioned or LP-like, ERRATA item 14) gives up after
            # its own budget; only the global max_iter ends the solve without the fallback
            budget = level_budget if mu > 0 else 4 * level_budget
            if not tried_active_set:
                budget = _FIRST_BUDGET  # a crawl shows early: hand over to the active set
            budget = min(budget, opts["max_iter"] - self.sweeps)
            code, eta = self.cd(mu, max(rel, self.tol), budget=budget)
            first_phase = not tried_active_set
            u_mu = None
            if self.sqrt and mu > 0:
                u_mu = (pr.b - pr.A @ self.w) / np.sqrt(eta + mu * mu)
            if (mu == 0.0 and rel <= self.tol) or code == K.MAX_SWEEPS:
                if self.consider(self.w, [u_mu], "cd"):
                    return self.finish(code)
            if mu == 0.0:
                # the support finish from the Gram alone (no product with A): certified
                # once on A; the A-refined finish below runs only if this one fails
                cand = self.gram_finish()
                if cand is not None and self.consider(cand, None, "support"):
                    return self.finish(code)
            fin = self.support_finish(u_mu)
            if fin is not None:
                cand, duals, truncated = fin
                phase = "smoothing" if mu > 0 else "support"
                if self.consider(cand, duals if not truncated else [None], phase):
                    return self.finish(code)
                if pr.objective(cand) <= pr.objective(self.w):
                    self.w[:] = cand
            if mu == 0.0 and not tried_active_set:
                tried_active_set = True
                if self.active_set(max_steps=self.opts["max_iter"] - self.sweeps):
                    return self.finish(K.CONVERGED)
                if self.best is not None and self.best[3] <= self.certificate_floor(self.best[1], self.best[0]):
                    # an exact finish whose gap is at the certificate's own rounding floor
                    return self.finish(K.CONVERGED)
            if self.sweeps >= opts["max_iter"]:
                return self.finish(K.MAX_SWEEPS)
            if code == K.MAX_SWEEPS:  # this phase did not converge within its budget
                if first_phase:
                    continue  # the active set did not certify: CD again, with the full budget
                break
            if mu > 0:
                mu *= 0.1
                if mu < mu_min:
                    break
            elif code == K.STALLED:
                if not self.sqrt:
                    break
                mu = 1e-2 * np.sqrt(self.bb)
                self.log(f"stall at residual {np.sqrt(eta):.3e}: smoothing with continuation from mu={mu:.3g}")
            elif rel > self.tol:
                rel = max(rel * 1e-2, self.tol)
            else:
                break
        self.consider(self.w, None, "cd")
        if not tried_active_set or pr.p > _AS_EARLY_MAX_P:
            if self.active_set(max_steps=self.opts["max_iter"] - self.sweeps):
                return self.finish(K.CONVERGED)
        if self.fallback and self.run_fallback():
            return self.finish(K.CONVERGED)
        return self.finish(K.STALLED)

    def certificate_floor(self, w, F) -> float:
        """Rounding floor of the certificate itself (≈ what it cannot resolve below).

        The dual point is scaled by ``ratio = maxᵢ |aᵢᵀr|/λᵢ``. In floating point
        ``r = b − Aw`` carries an error of about ``eps·(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)`` (this includes
        the representation of ``w`` itself: one ulp of a large coefficient), so
        ``aᵢᵀr`` is off by ``δᵢ ≈ eps·‖aᵢ‖(‖b‖ + Σⱼ|wⱼ|‖aⱼ‖)`` and the ratio by
        ``maxᵢ δᵢ/λᵢ`` — relative to its optimal value ``‖r‖`` (square-root kinds) or
        ``1/2`` (LASSO). The gap moves by the dual value times that relative error. For
        SPICE weights and a residual that is not tiny this is ~eps·√n — negligible; it is
        not for a tiny uniform λ on columns over many orders, or for a LASSO whose optimum
        nearly interpolates (the 4 × 4 LQR LSTD-Q system of the exact quadratic basis:
        one ulp of ``w`` moves the gap by 3e-10 relative).
        """
        lam = self.lam
        pos = lam > 0
        if not np.any(pos):
            return 0.0
        eps = np.finfo(float).eps
        norms = np.sqrt(np.maximum(self.diag, 0.0))
        pr = self.problem
        nr = self._residual_norm(w)
        r_err = np.sqrt(self.bb) + float(norms @ np.abs(w))
        q = float(np.max(norms[pos] / lam[pos])) * r_err
        if self.sqrt and not nr > 1e-6 * np.sqrt(self.bb):
            # (near) interpolation: the certificate comes from a dual point, not from r
            return 16.0 * eps * F * max(1.0, float(np.max(norms[pos] / lam[pos])))
        scale = nr if self.sqrt else 0.5
        return 4.0 * F * max(eps * q / scale, 4.0 * eps)

    def finish(self, code) -> dict[str, Any]:
        F, w, dual, gap, phase = self.best
        ok = gap <= self.tol * F
        floor = self.certificate_floor(w, F)
        self.floor = floor
        if ok:
            status, raw = Status.OPTIMAL, "converged"
        elif gap <= floor:
            # not certified to tol, but below what the certificate itself can resolve
            status, raw = Status.OPTIMAL_INACCURATE, "certificate_floor"
        else:
            status, raw = Status.MAX_ITER, {K.MAX_SWEEPS: "max_iter", K.STALLED: "stalled"}.get(code, "not_certified")
            hint = (
                "the residual is (nearly) zero — plain cyclic CD stalls there (ERRATA item 14); use strategy='auto'"
                if self.opts["strategy"] == "plain"
                else "increase max_iter, loosen tol, or cross-check with solver='clarabel'"
            )
            warnings.warn(
                f"CoordinateDescent did not certify optimality: relative duality gap {gap / max(F, 1e-300):.2e} > "
                f"tol={self.tol:g} after {self.sweeps} sweeps (max_iter={self.opts['max_iter']}); "
                f"returning the best iterate ({hint})",
                ConvergenceWarning,
                stacklevel=4,
            )
        return self.result(w, F, gap, dual, status, raw, phase)

    def result(self, w, F, gap, dual, status, raw, phase):
        info = dict(
            phase=phase,
            mu=min((h["mu"] for h in self.history if h.get("mu", 0.0) > 0), default=0.0),
            sweeps=self.sweeps,
            support_size=int(np.count_nonzero(w)),
            history=self.history,
            strategy=self.opts["strategy"],
            fallback=self.used_fallback,
            certificate_floor=getattr(self, "floor", 0.0),
            tol=self.tol,  # declared tolerance, judged by solvers.solve()
        )
        if dual is not None:
            info["dual"] = dual
        return dict(w=w, objective=F, gap=gap, status=status, raw_status=raw, sweeps=self.sweeps, info=info)
