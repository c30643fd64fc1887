r"""Reference solvers: cvxpy with any backend, and Clarabel at tight tolerances.

``ClarabelSolver`` (registry name ``"clarabel"``) is the reference every fast solver is
cross-validated against. Two exact formulations are offered:

``formulation="stated"``
    :meth:`Problem.to_cvxpy` as is, solved by cvxpy + Clarabel — the reference of record.
``formulation="compressed"`` (default)
    The same problem stated directly to Clarabel's own API after compressing ``A``.
    For ``n > p`` a thin QR factorization ``A = QR`` gives, for every ``w``,

    .. math:: \|b - Aw\|_2^2 = \|Rw - z\|_2^2 + c^2, \qquad z = Q^\top b,\; c = \|b - Qz\|_2,

    so the loss only needs ``p + 1`` rows instead of ``n`` (a second-order cone of
    dimension ``p + 2`` for the square-root kinds; ``p`` equality rows ``Rw − y = z`` and
    the objective ``‖y‖² + c²`` for the QP kinds). For ``n ≤ p`` the factor is ``A`` itself.
    The QR factor (not the Gram matrix) is used so that the conditioning is not squared.
    On tall designs this is many times faster than the stated form (``cvxlspi bench
    solvers`` measures both), and the tests (``tests/test_solvers_reference.py``) prove both
    forms give the same optimum.
    It also returns Clarabel's dual point of the loss cone, which certifies optima with a
    zero residual (``b`` in the range of ``A``) where the residual-based dual point of
    :func:`solvers.certificate` is ``u = 0`` (docs/errata.md item 15).

Both are followed (``polish=True``, default) by an active-set Newton polish that is kept
only if it lowers the certificate (see :mod:`solvers._polish`): the interior point stops
at a duality gap ε and is then only :math:`O(\sqrt\varepsilon)` accurate in ``w``.

Before Clarabel runs, three exact reductions (``info["reduction"]``, also used by
:mod:`solvers.osqp_solver`) take out what interior points handle badly: ``λ ≥ λ_max``
gives ``w = 0`` directly (the subgradient condition at 0, a zero duality gap); ``n < p``
without L1 part is solved on ``range(Aᵀ)`` (``n`` variables, the minimum-norm
minimizer); coordinates proven zero by a safe screening rule (``λᵢ > 2‖aᵢ‖‖b‖`` for the
LASSO, ``λᵢ > ‖aᵢ‖`` for the square-root kinds) are left out, which is what keeps
column-scaled LASSO problems (L1 weights over many orders after equilibration) from
ending ``DualInfeasible``. Where Clarabel still reports infeasibility for these always
feasible problems, the :class:`~solvers.SolverError` says so and names the solver to use.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._base import BaseSolver
from ._compress import compress as _compress_cached
from ._exceptions import ConvergenceWarning, SolverError
from ._polish import polish as _polish
from ._model import KINDS
from ._problems import Problem, _ModelProblem
from ._solution import Solution, Status
from ._validation import check_options

__all__ = ["CvxpySolver", "ClarabelSolver", "CLARABEL_TIGHT", "CVXPY_TOL"]

#: Declared relative tolerances of ``"cvxpy:NAME"`` at the backend's default settings
#: (the worst certificate over the conformance fixtures, ×5 or more).
CVXPY_TOL: dict[str, float] = {"CLARABEL": 1e-6, "ECOS": 1e-6, "SCS": 1e-3, "OSQP": 1e-3}


def _check_tol(tol) -> float:
    if isinstance(tol, bool) or not isinstance(tol, (int, float, np.floating)) or not (0 < float(tol) < 1):
        raise ValueError(f"tol must be a float in (0, 1), got {tol!r}")
    return float(tol)

ALL_KINDS = frozenset(KINDS)

#: Clarabel settings of the reference. 1e-10 is the tightest value at which Clarabel
#: still reports ``Solved`` on the fixed instance of docs/errata.md (1e-12 ends ``AlmostSolved``).
CLARABEL_TIGHT: dict[str, Any] = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
    "max_iter": 500,
}


def _cvxpy_status_map():
    import cvxpy as cp

    return {
        cp.OPTIMAL: Status.OPTIMAL,
        cp.OPTIMAL_INACCURATE: Status.OPTIMAL_INACCURATE,
        cp.USER_LIMIT: Status.MAX_ITER,
    }


def _warn(solver: str, status: Status, raw: str, hint: str) -> None:
    warnings.warn(
        f"[{solver}] stopped with status {status.value!r} (backend status {raw!r}); "
        f"the best iterate is returned. {hint}",
        ConvergenceWarning,
        stacklevel=4,
    )


def _cvxpy_dual(problem: Problem, prob):
    """The loss dual ``u`` of an epigraph statement (:meth:`Problem.to_cvxpy` with ``epigraph=True``), or None."""
    if not (problem.sqrt_loss and prob.constraints):
        return None
    val = prob.constraints[0].dual_value
    try:
        u = -np.asarray(val[1], dtype=np.float64).reshape(problem.n)
    except (TypeError, ValueError, IndexError):
        return None
    return u if np.all(np.isfinite(u)) else None


def _run_cvxpy(prob, backend: str, options: dict, name: str, what: str) -> None:
    """``prob.solve(solver=backend, **options)`` with cvxpy's failures mapped to :class:`SolverError`.

    cvxpy's own "Solution may be inaccurate" UserWarning is silenced: the callers map the
    status and issue a :class:`ConvergenceWarning` themselves.
    """
    import cvxpy as cp

    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            prob.solve(solver=backend, **options)
    except cp.error.SolverError as exc:
        raise SolverError(f"{what} failed: {exc}", solver=name, raw_status="solver_error") from exc


class CvxpySolver(BaseSolver):
    """Solve :meth:`Problem.to_cvxpy` with any installed cvxpy backend.

    Parameters
    ----------
    backend : str
        A cvxpy solver name (``cvxpy.installed_solvers()``), e.g. ``"SCS"``, ``"ECOS"``,
        ``"CLARABEL"``. Case-insensitive.
    tol : float, optional
        The declared relative tolerance of the certificate (see :class:`~solvers.Solver`).
        Default: :data:`CVXPY_TOL` for the backend (measured on the conformance fixtures
        at the backend's default settings, with margin), else 1e-4.
    **defaults
        Default keyword arguments of ``cvxpy.Problem.solve`` (overridden per call).

    Notes
    -----
    Status map: cvxpy ``optimal`` → ``optimal``; ``optimal_inaccurate`` →
    ``optimal_inaccurate`` and ``user_limit`` (iteration/time limit) → ``max_iter``, both
    with a :class:`~solvers.ConvergenceWarning`; ``infeasible``/``unbounded`` (these
    problems are always feasible and bounded, so this is a backend failure), a cvxpy
    ``SolverError`` or no solution → :class:`~solvers.SolverError` with the raw status.
    ``warm_start`` is passed to cvxpy (used by backends that support it, e.g. SCS, OSQP).
    """

    kinds = ALL_KINDS

    def __init__(self, backend: str, tol: float | None = None, **defaults: Any):
        if not isinstance(backend, str) or not backend:
            raise TypeError(f"backend must be a non-empty str (a cvxpy solver name), got {backend!r}")
        self.backend = backend.upper()
        self.name = f"cvxpy:{self.backend}"
        self.tol = _check_tol(CVXPY_TOL.get(self.backend, 1e-4) if tol is None else tol)
        self.defaults = dict(defaults)

    def _check_installed(self) -> None:
        import cvxpy as cp

        installed = cp.installed_solvers()
        if self.backend not in installed:
            raise ValueError(f"backend must be an installed cvxpy solver, one of {installed}, got {self.backend!r}")

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        self._check_installed()
        opts = {**self.defaults, **options}
        t0 = time.perf_counter()
        prob, w = problem.to_cvxpy(epigraph=True)
        if warm_start is not None:
            w.value = np.asarray(warm_start, dtype=np.float64)
            opts.setdefault("warm_start", True)
        try:
            _run_cvxpy(prob, self.backend, opts, self.name, f"cvxpy backend {self.backend}")
        except TypeError as exc:  # an unknown option reaches the backend
            raise TypeError(f"options for {self.name} were rejected by the backend: {exc}") from exc
        elapsed = time.perf_counter() - t0
        raw = str(prob.status)
        status = _cvxpy_status_map().get(raw)
        if status is None or w.value is None or not np.all(np.isfinite(w.value)):
            raise SolverError(f"cvxpy backend {self.backend} returned no usable solution", solver=self.name, raw_status=raw)
        if status is not Status.OPTIMAL:
            _warn(self.name, status, raw, "Increase the iteration limit or loosen the tolerances.")
        stats = prob.solver_stats
        iters = int(stats.num_iters) if stats is not None and stats.num_iters is not None else 0
        return Solution(
            w=np.array(w.value, dtype=np.float64).reshape(problem.p),
            objective=float(problem.objective(np.asarray(w.value).reshape(problem.p))),
            status=status,
            solver=self.name,
            iterations=iters,
            gap=float("nan"),
            solve_time=elapsed,
            raw_status=raw,
            info=self._info(problem, prob, warm_start),
        )

    def _info(self, problem: Problem, prob, warm_start) -> dict:
        info = {"backend": self.backend, "warm_start": warm_start is not None}
        dual = _cvxpy_dual(problem, prob)
        if dual is not None:
            info["dual"] = dual
        return info

    def __repr__(self) -> str:
        return f"CvxpySolver(backend={self.backend!r})"


# --------------------------------------------------------------------------------------
# Clarabel


_CLARABEL_STATUS = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.OPTIMAL_INACCURATE,
    "InsufficientProgress": Status.OPTIMAL_INACCURATE,
    "MaxIterations": Status.MAX_ITER,
    "MaxTime": Status.MAX_ITER,
}


def _pow2(x: np.ndarray) -> np.ndarray:
    """The power of two nearest to ``x`` (> 0): scaling by it is exact in floating point."""
    return np.exp2(np.round(np.log2(x)))


def equilibration(problem: Problem) -> tuple[np.ndarray, float]:
    r"""Exact scaling ``w = β·diag(d)·v`` that gives the columns of ``A·diag(d)`` and ``b/β`` unit norm.

    ``dᵢ`` and ``β`` are powers of two (zero columns and ``b = 0`` keep 1), so the
    scaled problem

    .. math:: \min_v\; L(b/eta - A\,\mathrm{diag}(d)\,v) + R'(v), \qquad
              P(w) = eta^{k} P'(v)

    (``k`` the loss's degree, ``R'`` from :meth:`Penalty.transformed`) is the original one
    up to no rounding at all, and its dual points map back as ``u = β^{k−1} u'``.
    """
    norms = np.linalg.norm(problem.A, axis=0)
    d = np.ones_like(norms)
    pos = norms > 0
    d[pos] = 1.0 / _pow2(norms[pos])
    nb = float(np.linalg.norm(problem.b))
    beta = float(_pow2(np.array(nb))) if nb > 0 else 1.0
    return d, beta


def _clarabel_tol(settings: dict) -> float:
    # Clarabel stops on the gap of its own conic form; measured on the original problem
    # the certificate is up to ~30x that (conformance fixtures): declare 100x
    return min(100.0 * max(float(settings["tol_gap_rel"]), float(settings["tol_gap_abs"])), 0.5)


def _failure_hint(raw: str, problem: Problem, pen, backend: str = "the interior point") -> str:
    """Why a backend failed on an always-feasible, bounded problem, and what to use instead."""
    if "Infeasible" not in raw and "infeasible" not in raw and "non convex" not in raw:
        return ""
    lam = pen.l1[pen.l1 > 0]
    spread = f"; its L1 weights span {float(lam.max() / lam.min()):.1e} after equilibration" if lam.size else ""
    use = "solver='cd' or 'cd+clarabel'" if np.any(pen.l1 > 0) else "solver='closed-form'"
    return (
        f": {raw!r} on a problem that is always feasible and bounded is a numerical failure of {backend} "
        f"(columns of A over many orders of magnitude, or a numerically rank-deficient A{spread}); use {use}"
    )


def _range_basis(problem: Problem):
    """``(Q, R)`` with ``Aᵀ = QR`` (``Q`` of shape (p, n)): ``A = RᵀQᵀ``, ``range(Aᵀ) = range(Q)``."""
    import scipy.linalg

    Q, R = scipy.linalg.qr(problem.A.T, mode="economic", check_finite=False)
    return Q, R


def _reduce(problem: Problem):
    r"""An exact reduction of ``problem``, or None: ``(how, sub, lift)`` with ``w = lift(v)`` for ``v`` solving ``sub``.

    * ``λ ≥ λ_max`` (:func:`solvers._certificate.zero_is_optimal`): ``w = 0`` is a
      minimizer (``sub`` is None) — interior points stall or fail on such problems, where
      the penalty dwarfs the loss.
    * ``n < p`` without L1 part and with a uniform ridge weight (least squares, ridge,
      ``lam = 0``): with ``Aᵀ = QR`` (Householder, ``Q`` of shape (p, n)) every minimizer's
      part in ``range(Aᵀ)`` is ``w = Qy`` with ``y`` minimizing
      :math:`L(b - R^\top y) + \rho\|y\|^2` (``‖Qy‖ = ‖y‖``; the part orthogonal to
      ``range(Aᵀ)`` only adds ``ρ‖·‖²``): ``n`` variables instead of ``p``, and the
      minimum-norm minimizer.
    * L1 weights that prove ``w*ᵢ = 0`` (:func:`solvers._certificate.screened_zeros`):
      the problem on the other columns (columns far smaller than ``λ/‖b‖``, which give
      Clarabel weights over many orders after equilibration).
    """
    from ._certificate import screened_zeros, zero_is_optimal
    from ._model import L1Penalty, NoPenalty, RidgePenalty

    pen = problem.penalty
    n, p = problem.shape
    if zero_is_optimal(problem):
        return "w = 0 (lam >= lam_max)", None, None
    rho = pen.ridge
    if n < p and not np.any(pen.l1 != 0) and np.all(rho == rho[0]):
        Q, R = _range_basis(problem)
        sub_pen = RidgePenalty(n, float(rho[0])) if rho[0] > 0 else NoPenalty(n)
        sub = _ModelProblem(np.ascontiguousarray(R.T), problem.b, problem.loss, sub_pen)
        return "range(A^T)", sub, lambda v: Q @ v
    zero = screened_zeros(problem)
    if np.any(zero):
        keep = np.flatnonzero(~zero)
        if keep.size == 0:
            return "w = 0 (every coordinate screened)", None, None
        sub = _ModelProblem(np.ascontiguousarray(problem.A[:, keep]), problem.b, problem.loss, L1Penalty(keep.size, pen.l1[keep]))

        def lift(v):
            w = np.zeros(p)
            w[keep] = v
            return w

        return f"screened {int(zero.sum())} of {p} coordinates (w_i = 0 proven)", sub, lift
    return None


def _zero_solution(problem: Problem, name: str, how: str, t0: float, *, tol: float, warm_start) -> Solution:
    w = np.zeros(problem.p)
    return Solution(
        w=w, objective=problem.objective(w), status=Status.OPTIMAL, solver=name, iterations=0, gap=float("nan"),
        solve_time=time.perf_counter() - t0, raw_status=how,
        info={"tol": tol, "reduction": how, "polished": False, "warm_start": "ignored" if warm_start is not None else None},
    )


def _lifted(problem: Problem, inner: Solution, how: str, lift, t0: float, warm_start) -> Solution:
    """``inner`` (a solution of the reduced problem) mapped back to ``problem``."""
    import dataclasses

    w = lift(inner.w)
    info = {**inner.info, "reduction": how, "warm_start": "ignored" if warm_start is not None else None}
    if "ipm_w" in info:
        info["ipm_w"] = lift(info["ipm_w"])
    return dataclasses.replace(inner, w=w, objective=problem.objective(w), solve_time=time.perf_counter() - t0, info=info)


class ClarabelSolver(BaseSolver):
    """The reference solver: Clarabel at tight tolerances (registry name ``"clarabel"``).

    Parameters
    ----------
    formulation : {"compressed", "stated"}, default "compressed"
        See the module docstring. ``"stated"`` solves :meth:`Problem.to_cvxpy` through
        cvxpy; ``"compressed"`` states the equivalent ``(p+1)``-row problem directly to
        ``clarabel.DefaultSolver``.
    polish : bool, default True
        Run the active-set Newton polish (kept only when it lowers the certificate).
    **settings
        Clarabel settings overriding :data:`CLARABEL_TIGHT` (``tol_gap_abs``,
        ``tol_gap_rel``, ``tol_feas``, ``max_iter``, ``verbose``, ...).

    Notes
    -----
    Every option can also be given per call: ``solve(p, "clarabel", formulation="stated",
    tol_gap_abs=1e-8)``. Clarabel has no warm start; ``warm_start`` is ignored (recorded
    in ``info["warm_start"]``). Status map: ``Solved`` → optimal; ``AlmostSolved`` and
    ``InsufficientProgress`` → optimal_inaccurate, ``MaxIterations``/``MaxTime`` →
    max_iter (both with a :class:`~solvers.ConvergenceWarning`) — except that an
    ``AlmostSolved`` point whose polished duality gap meets Clarabel's own tight
    criterion (``gap ≤ tol_gap_abs + tol_gap_rel·|f|``) is reported ``optimal``
    (``info["status_certified_by_polish"]``, ``raw_status`` unchanged); anything else (numerical
    error, infeasibility, which these always-feasible problems cannot have) →
    :class:`~solvers.SolverError` with Clarabel's raw status.
    ``info`` holds ``formulation``, ``polished``, ``gap_before_polish``, ``ipm_w`` (the raw
    interior-point iterate) and, for the compressed square-root kinds, ``dual``.
    """

    name = "clarabel"
    kinds = ALL_KINDS

    def __init__(self, formulation: str = "compressed", polish: bool = True, **settings: Any):
        self.formulation = self._check_formulation(formulation)
        if not isinstance(polish, bool):
            raise TypeError(f"polish must be a bool, got {type(polish).__name__}")
        self.polish = polish
        self.settings = {**CLARABEL_TIGHT, **settings}
        self._check_settings(self.settings)

    @staticmethod
    def _check_formulation(formulation) -> str:
        if formulation not in ("compressed", "stated"):
            raise ValueError(f"formulation must be 'compressed' or 'stated', got {formulation!r}")
        return formulation

    @staticmethod
    def _check_settings(settings: dict) -> None:
        import clarabel

        known = clarabel.DefaultSettings()
        bad = sorted(k for k in settings if not hasattr(known, k))
        if bad:
            raise ValueError(f"unknown Clarabel settings {bad}; valid names are the attributes of clarabel.DefaultSettings()")
        spec = {}
        for key in settings:
            default = getattr(known, key)
            if isinstance(default, bool):
                spec[key] = ("bool", None, None)
            elif isinstance(default, int):
                spec[key] = ("int", (">=", 1 if key == "max_iter" else 0), ("<=", 2**32 - 1))
            elif isinstance(default, float):
                hi = ("<=", math.inf) if key == "time_limit" else None
                lo = (">", 0.0) if key.startswith(("tol_", "reduced_tol_")) or key == "time_limit" else (">=", 0.0)
                spec[key] = ("float", lo, hi)
        check_options("clarabel", settings, spec)

    # -- public -------------------------------------------------------------------------
    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        formulation = self._check_formulation(options.pop("formulation", self.formulation))
        polish = options.pop("polish", self.polish)
        if not isinstance(polish, bool):
            raise TypeError(f"polish must be a bool, got {type(polish).__name__}")
        settings = {**self.settings, **options}
        self._check_settings(settings)
        return self._solve(problem, formulation, polish, settings, warm_start, time.perf_counter())

    def _solve(self, problem: Problem, formulation: str, polish: bool, settings: dict, warm_start, t0: float) -> Solution:
        """The exact reductions of :func:`_reduce` first, then Clarabel on what is left."""
        reduced = _reduce(problem)
        if reduced is None:
            return self._solve_clarabel(problem, formulation, polish, settings, warm_start, t0)
        how, sub, lift = reduced
        if sub is None:
            return _zero_solution(problem, self.name, how, t0, tol=_clarabel_tol(settings), warm_start=warm_start)
        inner = self._solve(sub, formulation, polish, settings, None, t0)
        return _lifted(problem, inner, how, lift, t0, warm_start)

    def _solve_clarabel(self, problem: Problem, formulation: str, polish: bool, settings: dict, warm_start, t0: float):
        d, beta = equilibration(problem)
        k = problem.loss.degree
        w, raw, iters, dual = self._run(problem, formulation, settings, d, beta)
        f_scaled = problem.objective(w) / beta**k
        if problem.penalty.has_gap and 1e-12 < f_scaled < 0.5:
            # Clarabel's gap tolerances are absolute below an objective of 1: an optimum far
            # below ‖b‖ (b nearly in range(A)) is re-solved with b scaled to put it near 1
            beta2 = beta * float(_pow2(np.array(f_scaled ** (1.0 / k))))
            w2, raw2, iters2, dual2 = self._run(problem, formulation, settings, d, beta2)
            if _CLARABEL_STATUS.get(raw2) is Status.OPTIMAL or _CLARABEL_STATUS[raw] is not Status.OPTIMAL:
                if problem.objective(w2) <= problem.objective(w) or _CLARABEL_STATUS[raw] is not Status.OPTIMAL:
                    w, raw, dual, beta = w2, raw2, dual2, beta2
            iters += iters2
        ipm_w = w
        report = {"polished": False, "gap_before": float("nan"), "gap_after": float("nan"), "support": None}
        if polish:
            w, report = _polish(problem, w, dual=dual)
        elapsed = time.perf_counter() - t0
        status = _CLARABEL_STATUS[raw]
        upgraded = False
        if status is Status.OPTIMAL_INACCURATE and report["polished"] and problem.penalty.has_gap:
            # the polished point carries its own proof: a duality gap within Clarabel's
            # own tight criterion (gap ≤ tol_gap_abs + tol_gap_rel·|f|, on the scaled problem)
            f = problem.objective(w) / beta**k
            if report["gap_after"] / beta**k <= settings["tol_gap_abs"] + settings["tol_gap_rel"] * abs(f):
                status, upgraded = Status.OPTIMAL, True
        if status is not Status.OPTIMAL:
            _warn(self.name, status, raw, "Loosen tol_gap_abs/tol_gap_rel/tol_feas or raise max_iter.")
        info: dict[str, Any] = {
            # Clarabel stops on the gap of its own conic form; measured on the original
            # problem the certificate is up to ~30x that (conformance fixtures): declare 100x
            "tol": _clarabel_tol(settings),
            "formulation": formulation,
            "equilibration": {"column_scale_range": (float(d.min()), float(d.max())), "b_scale": beta},
            "polished": report["polished"],
            "gap_before_polish": report["gap_before"],
            "status_certified_by_polish": upgraded,
            "ipm_w": ipm_w,
            "warm_start": "ignored" if warm_start is not None else None,
        }
        if dual is not None:
            info["dual"] = dual
        return Solution(
            w=w,
            objective=problem.objective(w),
            status=status,
            solver=self.name,
            iterations=iters,
            gap=float("nan"),
            solve_time=elapsed,
            raw_status=raw,
            info=info,
        )

    # -- formulations -------------------------------------------------------------------
    def _run(self, problem: Problem, formulation: str, settings: dict, d: np.ndarray, beta: float):
        """One Clarabel solve of the problem scaled by ``w = β·diag(d)·v``; returns ``w`` and the dual in original units."""
        k = problem.loss.degree
        scaled_pen = problem.penalty.transformed(d, beta, k)
        if formulation == "stated":
            scaled = _ModelProblem(problem.A * d, problem.b / beta, problem.loss, scaled_pen)
            v, raw, iters, dual = self._solve_stated(scaled, settings)
        else:
            v, raw, iters, dual = self._solve_compressed(problem, settings, d, beta, scaled_pen)
        return beta * d * v, raw, iters, (None if dual is None else beta ** (k - 1) * dual)

    def _solve_stated(self, problem: Problem, settings: dict):
        import cvxpy as cp

        prob, w = problem.to_cvxpy(epigraph=True)
        _run_cvxpy(prob, cp.CLARABEL, settings, self.name, "cvxpy + Clarabel")
        raw_cvx = str(prob.status)
        # recover Clarabel's own status word for an honest raw_status
        extra = getattr(prob.solver_stats, "extra_stats", None)
        raw = str(getattr(extra, "status", "")) if extra is not None else ""
        if raw not in _CLARABEL_STATUS:
            raw = {cp.OPTIMAL: "Solved", cp.OPTIMAL_INACCURATE: "AlmostSolved", cp.USER_LIMIT: "MaxIterations"}.get(raw_cvx, raw or raw_cvx)
        if raw not in _CLARABEL_STATUS or w.value is None or not np.all(np.isfinite(w.value)):
            raise SolverError(f"cvxpy + Clarabel returned no usable solution{_failure_hint(raw or raw_cvx, problem, problem.penalty)}",
                              solver=self.name, raw_status=raw or raw_cvx)
        iters = int(prob.solver_stats.num_iters or 0)
        return np.array(w.value, dtype=np.float64).reshape(problem.p), raw, iters, _cvxpy_dual(problem, prob)

    def _solve_compressed(self, problem: Problem, settings: dict, d, beta, pen):
        """Clarabel on the compressed loss of the equilibrated problem: ``M·diag(d)``, ``z/β``, ``c/β``."""
        import clarabel

        comp = _compress_cached(problem)
        M, z, c = comp.M * d, comp.z / beta, comp.c / beta
        k, p = M.shape
        lam, rho = pen.l1, pen.ridge
        l1 = bool(np.any(lam > 0))
        norm_loss = problem.loss.degree == 1
        Ms = sp.csc_matrix(M)
        Ip = sp.identity(p, format="csc")
        blocks_A, blocks_b, cones = [], [], []
        if norm_loss:
            # x = [w (p), s (p, if l1), t]; min t + λᵀs + Σρw² ; (t, z − Mw, c) ∈ SOC ; |w| ≤ s
            ns = p if l1 else 0
            nx = p + ns + 1
            q = np.zeros(nx)
            q[-1] = 1.0
            if l1:
                q[p : p + ns] = lam
            P = sp.diags(np.concatenate([2.0 * rho, np.zeros(nx - p)]), format="csc")
            soc_rows = [sp.csc_matrix(([-1.0], ([0], [nx - 1])), shape=(1, nx)), sp.hstack([Ms, sp.csc_matrix((k, nx - p))])]
            soc_b = [np.zeros(1), z]
            if c > 0:
                soc_rows.append(sp.csc_matrix((1, nx)))
                soc_b.append(np.array([c]))
        else:
            # x = [w (p), y (k), s (p, if l1)]; min ‖y‖² + Σρw² + λᵀs ; Mw − y = z ; |w| ≤ s
            ns = p if l1 else 0
            nx = p + k + ns
            q = np.zeros(nx)
            if l1:
                q[p + k :] = lam
            diag = np.concatenate([2.0 * rho, np.full(k, 2.0), np.zeros(ns)])
            P = sp.diags(diag, format="csc")
            blocks_A.append(sp.hstack([Ms, -sp.identity(k), sp.csc_matrix((k, ns))]))
            blocks_b.append(z)
            cones.append(clarabel.ZeroConeT(k))
        if l1:
            off = nx - ns - (1 if norm_loss else 0)
            left = sp.csc_matrix((p, off - p))
            right = sp.csc_matrix((p, nx - off - ns))
            # w − s ≤ 0 and −w − s ≤ 0, as Ax + slack = 0, slack ≥ 0
            blocks_A.append(sp.hstack([Ip, left, -Ip, right]))
            blocks_A.append(sp.hstack([-Ip, left, -Ip, right]))
            blocks_b += [np.zeros(p), np.zeros(p)]
            cones.append(clarabel.NonnegativeConeT(2 * p))
        if norm_loss:
            blocks_A += soc_rows
            blocks_b += soc_b
            cones.append(clarabel.SecondOrderConeT(1 + k + (1 if c > 0 else 0)))
        Acon = sp.vstack(blocks_A, format="csc")
        bcon = np.concatenate(blocks_b)
        cs = clarabel.DefaultSettings()
        cs.verbose = False
        for key, val in settings.items():
            try:
                setattr(cs, key, val)
            except (TypeError, ValueError, OverflowError) as exc:
                raise ValueError(f"[clarabel] option {key} was rejected by Clarabel: {exc}; got {val!r}") from exc
        try:
            res = clarabel.DefaultSolver(sp.triu(P, format="csc"), q, Acon, bcon, cones, cs).solve()
        except Exception as exc:  # Clarabel raises plain exceptions on bad data
            raise SolverError(f"Clarabel failed: {exc}", solver=self.name, raw_status="exception") from exc
        raw = str(res.status)
        x = np.asarray(res.x, dtype=np.float64)
        if raw not in _CLARABEL_STATUS or x.size != nx or not np.all(np.isfinite(x)):
            raise SolverError(f"Clarabel returned no usable solution{_failure_hint(raw, problem, pen)}", solver=self.name,
                              raw_status=raw)
        dual = None
        if norm_loss:
            zd = np.asarray(res.z, dtype=np.float64)[-(1 + k + (1 if c > 0 else 0)) :]
            # Clarabel's dual of the cone slack (t, z − Mw, c) is (1, −u_k, −u_c) (Aᵀy + q = 0
            # with the slack rows −t and +Mw); in the original space u = Q u_k + e⊥ u_c.
            zd = -zd
            dual = comp.to_original(zd[1 : 1 + k], zd[-1] if c > 0 else 0.0)
        return x[:p].copy(), raw, int(res.iterations), dual

    def __repr__(self) -> str:
        return f"ClarabelSolver(formulation={self.formulation!r}, polish={self.polish})"
