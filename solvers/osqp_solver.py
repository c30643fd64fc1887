r"""OSQP for the QP kinds (registry name ``"osqp"``): least squares, ridge, lasso.

The QP is stated on the Gram matrix (``G = AᵀA``, ``Atb = Aᵀb`` from
:attr:`Problem.gram`), after an exact diagonal column scaling ``w = D v`` with
``D = diag(1/‖aᵢ‖)`` (zero columns keep ``dᵢ = 1``) so that ``DGD`` has a unit diagonal,
and ``b`` scaled to unit norm by a power of two ``β`` (``w = β D v``; the weights become
``λᵢdᵢ/β``), without which OSQP's own scaling fails when ``‖b‖`` is many orders from 1:

.. math::

    \min_{v,\,s}\; v^\top (DGD + \lambda_2 D^2) v - 2 (D A^\top b)^\top v
    + \sum_i \lambda_i d_i s_i \quad\text{s.t.}\quad -s \le v \le s

(the ``s`` block and the constraints only for the lasso; ``λ₂`` is the ridge
coefficient). The constant ``bᵀb`` is dropped. ``P`` is passed as a sparse CSC upper
triangle, polishing is on, and ``eps_abs = eps_rel = 1e-9`` by default.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ._base import BaseSolver
from ._exceptions import ConvergenceWarning, SolverError
from ._model import Kind
from ._polish import polish as _polish
from ._problems import Problem
from ._solution import Solution, Status
from ._validation import check_options

__all__ = ["OSQPSolver"]

_STATUS = {
    "solved": Status.OPTIMAL,
    "solved inaccurate": Status.OPTIMAL_INACCURATE,
    "maximum iterations reached": Status.MAX_ITER,
    "run time limit reached": Status.MAX_ITER,
}


#: how a failure message names the backend (see solvers.reference._failure_hint)
_BACKEND = "OSQP on the Gram matrix AᵀA (its conditioning squared)"


def _raw(exc: Exception) -> str:
    """The backend's raw status of an exception: its code/args as text."""
    return f"{type(exc).__name__}: {exc}"


class OSQPSolver(BaseSolver):
    """OSQP on the Gram-compressed QP of ``LeastSquares``, ``Ridge`` and ``Lasso``.

    Parameters
    ----------
    **settings
        OSQP settings overriding :attr:`DEFAULTS` (``eps_abs``, ``eps_rel``,
        ``max_iter``, ``polishing``, ``time_limit``, ...); also accepted per call.

    Attributes
    ----------
    tolerance : float
        Relative objective accuracy this solver promises at its default settings
        (``|f − f*| ≤ tolerance·max(|f*|, 1)``); the cross-validation tests use it.
    tol : float
        The declared certificate tolerance at the default settings (see
        :class:`~solvers.Solver`); per solve it is ``max(tol, 1e3·max(eps_abs, eps_rel))``
        (``info["tol"]``), and :attr:`LS_TOL` without a penalty.

    Notes
    -----
    ``warm_start`` sets the primal start ``x = [w/d, |w/d|]`` (OSQP ``warm_start``);
    the duals are not warm started. Status map: ``solved`` → optimal; ``solved
    inaccurate`` → optimal_inaccurate; ``maximum iterations reached``/``run time limit
    reached`` → max_iter (both with a :class:`~solvers.ConvergenceWarning`, the last
    iterate is returned); infeasible, non-convex, interrupted or unsolved →
    :class:`~solvers.SolverError` with OSQP's raw status. ``info["polish"]`` is OSQP's
    polish status (1 = polished, 0 = not attempted, −1 = polishing failed). Without a
    penalty (least squares, ``lam = 0``) the point is then polished by the least-squares
    solve of :func:`solvers._polish.polish` (``info["ls_polished"]``): the Gram QP squares
    the conditioning of ``A``.
    """

    name = "osqp"
    kinds = frozenset({Kind.LEAST_SQUARES.value, Kind.RIDGE.value, Kind.LASSO.value})
    tolerance = 1e-6
    tol = 1e-6
    #: The declared tolerance without a penalty (least squares, all weights 0), where the
    #: certificate is the exact excess objective of the least-squares polish's point
    LS_TOL = 1e-8
    DEFAULTS: dict[str, Any] = {
        "eps_abs": 1e-9,
        "eps_rel": 1e-9,
        "max_iter": 200_000,
        "polishing": True,
        "polish_refine_iter": 10,
        "verbose": False,
    }

    #: Bounds of the numeric and boolean settings (checked by name before OSQP sees them).
    SPEC: dict[str, tuple] = {
        "eps_abs": ("float", (">=", 0.0), None),
        "eps_rel": ("float", (">=", 0.0), None),
        "eps_prim_inf": ("float", (">", 0.0), None),
        "eps_dual_inf": ("float", (">", 0.0), None),
        "rho": ("float", (">", 0.0), None),
        "sigma": ("float", (">", 0.0), None),
        "alpha": ("float", (">", 0.0), ("<", 2.0)),
        "delta": ("float", (">", 0.0), None),
        "time_limit": ("float", (">=", 0.0), ("<=", float("inf"))),
        "max_iter": ("int", (">=", 1), None),
        "polish_refine_iter": ("int", (">=", 0), None),
        "scaling": ("int", (">=", 0), None),
        "check_termination": ("int", (">=", 0), None),
        "polishing": ("bool", None, None),
        "verbose": ("bool", None, None),
        "warm_starting": ("bool", None, None),
        "scaled_termination": ("bool", None, None),
    }

    def __init__(self, **settings: Any):
        self.settings = {**self.DEFAULTS, **settings}
        check_options(self.name, self.settings, self.SPEC)

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        if not self.supports(problem):
            raise ValueError(f"osqp supports {sorted(self.kinds)}, got a {problem.kind!r} problem")
        settings = {**self.settings, **options}
        check_options(self.name, settings, self.SPEC)
        return self._solve(problem, settings, warm_start, time.perf_counter())

    def _solve(self, problem: Problem, settings: dict, warm_start, t0: float) -> Solution:
        """The exact reductions of :func:`solvers.reference._reduce` first, then OSQP on what is left."""
        from .reference import _lifted, _reduce, _zero_solution

        reduced = _reduce(problem)
        if reduced is None:
            return self._solve_osqp(problem, settings, warm_start, t0)
        how, sub, lift = reduced
        tol = self._tol(settings)
        if sub is None:
            return _zero_solution(problem, self.name, how, t0, tol=tol, warm_start=warm_start)
        inner = self._solve(sub, dict(settings), None, t0)
        sol = _lifted(problem, inner, how, lift, t0, warm_start)
        if not problem.penalty.has_gap:
            # w = Qy rounds y's digits away where y is huge: the least-squares polish on the original
            w, report = _polish(problem, sol.w)
            if report["polished"]:
                sol = dataclasses.replace(sol, w=w, objective=problem.objective(w), info={**sol.info, "ls_polished": True})
        return sol

    def _tol(self, settings: dict) -> float:
        return min(max(self.tol, 1e3 * max(float(settings["eps_abs"]), float(settings["eps_rel"]))), 0.5)

    def _solve_osqp(self, problem: Problem, settings: dict, warm_start, t0: float) -> Solution:
        import osqp

        from .reference import _failure_hint

        g = problem.gram
        p = problem.p
        norms = np.sqrt(np.maximum(np.diag(g.G), 0.0))
        d = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 1.0)
        # b scaled to unit norm too (a power of two: exact), w = β·D·v: OSQP's own scaling
        # fails ("problem non convex") when q = −2DAᵀb is many orders above P
        nb = float(np.sqrt(g.bb))
        beta = float(2.0 ** round(np.log2(nb))) if nb > 0 else 1.0
        pen = problem.penalty
        lam = pen.l1 * d / beta
        l1 = bool(np.any(lam > 0))
        H = 2.0 * (d[:, None] * g.G * d[None, :])
        H[np.diag_indices(p)] += 2.0 * pen.ridge * d**2
        q_v = -2.0 * d * g.Atb / beta
        if l1:
            P = sp.block_diag([sp.triu(sp.csc_matrix(H)), sp.csc_matrix((p, p))], format="csc")
            q = np.concatenate([q_v, lam])
            I = sp.identity(p, format="csc")
            Acon = sp.vstack([sp.hstack([I, -I]), sp.hstack([I, I])], format="csc")
            lo = np.concatenate([np.full(p, -np.inf), np.zeros(p)])
            hi = np.concatenate([np.zeros(p), np.full(p, np.inf)])
        else:
            P = sp.triu(sp.csc_matrix(H), format="csc")
            q = q_v
            Acon = sp.csc_matrix((0, p))
            lo = hi = np.zeros(0)
            settings["polishing"] = False  # no constraints, no active set to polish
        solver = osqp.OSQP()
        try:
            solver.setup(P, q, Acon, lo, hi, **settings)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"OSQP rejected the settings {sorted(settings)}: {exc}") from exc
        except Exception as exc:  # osqp.OSQPException carries OSQP's integer error code
            raise SolverError(f"OSQP setup failed: {exc!r}{_failure_hint(_raw(exc), problem, pen, _BACKEND)}", solver=self.name,
                              raw_status=_raw(exc)) from exc
        try:
            if warm_start is not None:
                v0 = np.asarray(warm_start, dtype=np.float64) / (beta * d)
                solver.warm_start(x=np.concatenate([v0, np.abs(v0)]) if l1 else v0)
            res = solver.solve(raise_error=False)
        except Exception as exc:
            raise SolverError(f"OSQP failed: {exc!r}", solver=self.name, raw_status=_raw(exc)) from exc
        elapsed = time.perf_counter() - t0
        raw = str(res.info.status)
        status = _STATUS.get(raw)
        x = None if res.x is None else np.asarray(res.x, dtype=np.float64)
        if status is None or x is None or not np.all(np.isfinite(x[:p])):
            raise SolverError(f"OSQP returned no usable solution{_failure_hint(raw, problem, pen, _BACKEND)}", solver=self.name,
                              raw_status=raw)
        if status is not Status.OPTIMAL:
            warnings.warn(
                f"[osqp] stopped with status {status.value!r} (OSQP status {raw!r}) after {res.info.iter} "
                "iterations; the last iterate is returned. Raise max_iter or loosen eps_abs/eps_rel.",
                ConvergenceWarning,
                stacklevel=3,
            )
        w = beta * d * x[:p]
        info = {
            "polish": int(res.info.status_polish),
            "warm_start": warm_start is not None,
            "tol": self._tol(settings),
        }
        if not pen.has_gap:
            # no penalty: OSQP works on the normal equations (conditioning squared); the
            # least-squares polish of solvers._polish solves the system itself and is kept
            # only if it lowers the excess objective. The excess objective is exact here,
            # not a bound, so the point is judged at the least-squares tolerance LS_TOL
            w, report = _polish(problem, w)
            info["ls_polished"] = report["polished"]
            info["tol"] = min(info["tol"], self.LS_TOL)
        return Solution(
            w=w,
            objective=problem.objective(w),
            status=status,
            solver=self.name,
            iterations=int(res.info.iter),
            gap=float("nan"),
            solve_time=elapsed,
            raw_status=raw,
            info=info,
        )

    def __repr__(self) -> str:
        return "OSQPSolver()"
