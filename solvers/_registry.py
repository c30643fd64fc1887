"""Solver registry and the public :func:`solve` entry point."""

from __future__ import annotations

import dataclasses
import importlib
import math
import time
import warnings
from typing import Any

import numpy as np

from ._base import DEFAULT_TOL, BaseSolver, Solver
from ._certificate import certificate_scale, evaluate
from ._exceptions import ConvergenceWarning
from ._magnitude import rescale
from ._problems import Problem
from ._solution import Solution, Status

__all__ = ["solve", "get_solver", "register_solver", "available_solvers"]

# Built-in solvers, imported lazily ("module:attribute") so that importing ``solvers``
# does not import numba, osqp or cvxpy.
_BUILTIN: dict[str, str] = {
    "clarabel": "solvers.reference:ClarabelSolver",
    "osqp": "solvers.osqp_solver:OSQPSolver",
    "closed-form": "solvers.closed_form:ClosedFormSolver",
    "cd": "solvers.cd:CoordinateDescent",
    "cd+clarabel": "solvers._composite:CDThenClarabel",
}
_INSTANCES: dict[str, Solver] = {}


def register_solver(name: str, solver: Solver, *, overwrite: bool = False) -> None:
    """Register ``solver`` under ``name`` so that ``solve(..., solver=name)`` finds it.

    Parameters
    ----------
    name : str
        Registry key (lowercase, hyphens). ``"cvxpy:..."`` is reserved.
    solver : Solver
        An object with ``name``, ``supports(problem)`` and ``solve(problem, *, warm_start=None, **options)``.
    overwrite : bool, default False
        Replace an existing registration of the same name.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty str, got {name!r}")
    if name.startswith("cvxpy:"):
        raise ValueError(f"name must not start with 'cvxpy:' (reserved for cvxpy backends), got {name!r}")
    if not isinstance(solver, Solver):
        raise TypeError(
            "solver must implement the Solver protocol (attributes name, supports(problem), "
            f"solve(problem, *, warm_start=None, **options)), got {type(solver).__name__}"
        )
    if not overwrite and (name in _INSTANCES or name in _BUILTIN):
        raise ValueError(f"a solver named {name!r} is already registered; pass overwrite=True to replace it")
    _INSTANCES[name] = solver


def get_solver(solver: str | Solver) -> Solver:
    """Return the solver registered as ``solver`` (or ``solver`` itself if it is an instance).

    ``"cvxpy:NAME"`` gives cvxpy with any installed backend ``NAME`` (e.g. ``"cvxpy:SCS"``).

    Parameters
    ----------
    solver : str or Solver
        A registered name (see :func:`available_solvers`), ``"cvxpy:NAME"``, or an object
        implementing the :class:`Solver` protocol.

    Returns
    -------
    Solver
        The solver (built-in solvers are created on first use and then reused).

    Raises
    ------
    ValueError
        An unknown name.
    TypeError
        Neither a string nor a :class:`Solver`.
    """
    if isinstance(solver, str):
        if solver in _INSTANCES:
            return _INSTANCES[solver]
        if solver in _BUILTIN:
            module_name, attr = _BUILTIN[solver].split(":")
            inst = getattr(importlib.import_module(module_name), attr)()
            _INSTANCES[solver] = inst
            return inst
        if solver.startswith("cvxpy:"):
            from .reference import CvxpySolver

            return CvxpySolver(solver.split(":", 1)[1])
        raise ValueError(f"solver must be one of {available_solvers()} or 'cvxpy:NAME', got {solver!r}")
    # BaseSolver first: the runtime-checkable protocol's isinstance is far slower, and it is
    # paid at every level of a path (solve_path passes the same instance each time)
    if isinstance(solver, BaseSolver) or isinstance(solver, Solver):
        return solver
    raise TypeError(f"solver must be a registered name (str) or a Solver instance, got {type(solver).__name__}")


def available_solvers(problem: Problem | None = None) -> list[str]:
    """Names of the registered solvers (that support ``problem``, if given).

    Parameters
    ----------
    problem : Problem, optional
        If given, keep only the solvers whose ``supports(problem)`` is true (solvers whose
        optional dependency is not installed are left out).

    Returns
    -------
    list of str
        The names, sorted.
    """
    names = sorted(set(_BUILTIN) | set(_INSTANCES))
    if problem is None:
        return names
    out = []
    for name in names:
        try:
            if get_solver(name).supports(problem):
                out.append(name)
        except ImportError:
            continue
    return out


def solve(problem: Problem, solver: str | Solver = "clarabel", warm_start=None, **options: Any) -> Solution:
    r"""Solve a regression problem with a registered solver.

    Parameters
    ----------
    problem : Problem
        ``LeastSquares``, ``Ridge``, ``Lasso``, ``SqrtLasso`` or ``WeightedSqrtLasso``.
    solver : str or Solver, default "clarabel"
        Registry name (see :func:`available_solvers`), ``"cvxpy:NAME"``, or a solver instance.
    warm_start : array_like of shape (p,), optional
        Initial point (used by iterative solvers, ignored by the others).
    **options
        Passed to the solver (e.g. ``tol``, ``max_iter``).

    Returns
    -------
    Solution
        ``objective`` and ``gap`` are recomputed here from ``w`` by the problem and by
        :func:`certificate`, so they mean the same for every solver. ``info["tol"]``
        is the tolerance the status was judged at and ``info["certificate_scale"]``
        the scale ``S`` below; ``info["claimed_status"]`` is the solver's own status when
        the rule overrode it.

    Raises
    ------
    TypeError
        ``problem`` is not a :class:`Problem`, or ``solver`` is neither a name nor a Solver.
    ValueError
        Unknown solver name, a solver that does not support the problem's kind (the
        message lists those that do), or a malformed ``warm_start``.
    SolverError
        The backend failed; carries its raw status.

    Notes
    -----
    **One status rule for every solver.** The status ``optimal`` is kept only when the
    objective and the certificate recomputed here are finite and

    .. math:: \mathrm{certificate}(w) \le \mathrm{tol} \cdot S,

    with ``tol`` the solver's *declared* tolerance (``Solution.info["tol"]`` when the
    solver sets it for this solve, else the solver's ``tol`` attribute, else
    :data:`solvers.DEFAULT_TOL`) and ``S`` from :func:`solvers.certificate_scale`
    (``max(objective, 1e-300)`` for duality gaps). Before demoting, the certificate is
    refined once (``certificate(..., refine=True)``). An ``optimal`` claim that fails
    becomes ``optimal_inaccurate``; a non-finite objective or certificate becomes
    ``error``; both with a :class:`ConvergenceWarning` naming the solver, the
    certificate and the tolerance. Other statuses are passed through unchanged.
    """
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a solvers.Problem (e.g. solvers.Lasso(A, b, lam=0.1)), got {type(problem).__name__}")
    impl = get_solver(solver)
    name = getattr(impl, "name", type(impl).__name__)
    if not impl.supports(problem):
        able = available_solvers(problem)
        raise ValueError(f"solver {name!r} does not support {problem.kind!r} problems; solvers that do: {able}")
    if warm_start is not None:
        warm_start = problem._check_w(warm_start, "warm_start")
    rs = rescale(problem)  # extreme magnitudes: solve the exactly rescaled problem
    work = problem if rs is None else rs.problem
    if rs is not None and warm_start is not None:
        warm_start = warm_start / rs.c
    t0 = time.perf_counter()
    sol = impl.solve(work, warm_start=warm_start, **options)
    elapsed = time.perf_counter() - t0
    if not isinstance(sol, Solution):
        raise TypeError(f"solver {name!r} must return a solvers.Solution, got {type(sol).__name__}")
    sol = _judge(work, impl, name, sol, elapsed)
    if rs is None:
        return sol
    info = {**sol.info, "rescaled": {"A": rs.alpha, "b": rs.beta}}
    if info.get("dual") is not None:
        info["dual"] = rs.beta ** (rs.degree - 1) * np.asarray(info["dual"], dtype=np.float64)
    # both certificates (a duality gap, an excess objective) scale like the objective (β^k)
    g = rs.f
    if "certificate_scale" in info:
        info["certificate_scale"] = g * info["certificate_scale"]
    return dataclasses.replace(sol, w=rs.c * sol.w, objective=rs.f * sol.objective, gap=g * sol.gap, info=info)


def _declared_tol(impl, sol: Solution, name: str) -> float:
    tol = sol.info.get("tol", getattr(impl, "tol", DEFAULT_TOL)) if isinstance(sol.info, dict) else DEFAULT_TOL
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise TypeError(f"solver {name!r} declares tol={tol!r}; expected a float in [0, 1)") from None
    if not (0.0 <= tol < 1.0):
        raise ValueError(f"solver {name!r} declares tol={tol!r}; expected a float in [0, 1)")
    return tol


def _judge(problem: Problem, impl, name: str, sol: Solution, elapsed: float) -> Solution:
    """Recompute objective and certificate from ``w`` and apply the status rule of :func:`solve`."""
    tol = _declared_tol(impl, sol, name)
    info = {**sol.info, "tol": tol}
    status = Status(sol.status)
    solve_time = sol.solve_time if sol.solve_time > 0 else elapsed
    w = np.asarray(sol.w, dtype=np.float64)
    if w.shape != (problem.p,) or not np.all(np.isfinite(w)):
        info["claimed_status"] = status.value
        _warn_status(name, status, Status.ERROR, "w is not a finite array of shape (p,)", tol)
        return dataclasses.replace(
            sol, status=Status.ERROR, objective=float("nan"), gap=float("inf"), info=info, solve_time=solve_time
        )
    dual = info.get("dual") if problem.l1 else None
    with np.errstate(over="ignore", invalid="ignore"):
        objective, gap = evaluate(problem, w, dual=dual)
        finite = math.isfinite(objective) and math.isfinite(gap)
        scale = certificate_scale(problem, objective) if finite else float("nan")
        if finite and status is Status.OPTIMAL and not gap <= tol * scale and problem.l1:
            objective, gap = evaluate(problem, w, dual=dual, refine=True)
    info["certificate_scale"] = scale
    if not finite:
        info["claimed_status"] = status.value
        _warn_status(name, status, Status.ERROR, f"objective {objective!r} and certificate {gap!r} are not both finite", tol)
        status = Status.ERROR
    elif status is Status.OPTIMAL and not gap <= tol * scale:
        info["claimed_status"] = status.value
        _warn_status(
            name, status, Status.OPTIMAL_INACCURATE,
            f"certificate {gap:.3g} > tol·S = {tol:g}·{scale:.3g} (relative {gap / scale:.3g})", tol,
        )
        status = Status.OPTIMAL_INACCURATE
    return dataclasses.replace(sol, w=w, status=status, objective=objective, gap=gap, solve_time=solve_time, info=info)


def _warn_status(name: str, claimed: Status, status: Status, why: str, tol: float) -> None:
    warnings.warn(
        f"[{name}] reported {claimed.value!r}, but solve() gives status {status.value!r}: {why} "
        f"(declared tol={tol:g}); the point is returned. Cross-check with solver='clarabel' or tighten the "
        "solver's tolerance.",
        ConvergenceWarning,
        stacklevel=4,
    )
