r"""Regularization paths: one problem solved for a sequence of penalty levels.

:func:`solve_path` solves the same ``(A, b)`` for every ``λ`` of a sequence. The problems
along the path share ``A``, ``b`` and everything a solver caches on them (the Gram
statistics of :attr:`~solvers.Problem.gram`, the QR compression of the reference
solver), and each solve is warm-started from the solution at the next larger ``λ``: the
points are solved in decreasing order of ``λ`` whatever the order given, where the
solution moves least from one point to the next (from ``w = 0`` at ``λ ≥ λ_max``).

Examples
--------
>>> import numpy as np, solvers
>>> rng = np.random.default_rng(0)
>>> A, b = rng.standard_normal((60, 8)), rng.standard_normal(60)
>>> problem = solvers.Lasso(A, b, lam=1.0)
>>> lams = solvers.path.lam_max(problem) * np.geomspace(1, 1e-3, 10)
>>> path = solvers.solve_path(problem, lams, solver="cd")
>>> path.coefs.shape, bool(np.all(path.coefs[0] == 0)), set(path.statuses)
((10, 8), True, {'optimal'})
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from numbers import Real
from typing import Any
from collections.abc import Iterator

import numpy as np

from ._problems import Problem
from ._registry import get_solver, solve
from ._solution import Solution

__all__ = ["SolutionPath", "lam_max", "lam_grid", "solve_path"]

#: kinds whose penalty level is the scalar attribute ``lam``
_SCALAR_LAM_KINDS = ("ridge", "lasso", "sqrt-lasso")


@dataclass(frozen=True, eq=False)
class SolutionPath:
    """Solutions of one problem along a sequence of penalty levels.

    Attributes
    ----------
    lams : ndarray of shape (k,)
        The penalty levels, in the order given to :func:`solve_path`.
    solutions : tuple of Solution
        ``solutions[j]`` solves the problem at ``lams[j]`` (validated by :func:`solvers.solve`:
        objective and certificate recomputed from ``w``).
    problems : tuple of Problem
        ``problems[j]`` is the problem at ``lams[j]`` (they share ``A``, ``b`` and their caches).
    solve_time : float
        Wall seconds of the whole path.
    """

    lams: np.ndarray
    solutions: tuple[Solution, ...]
    problems: tuple[Problem, ...]
    solve_time: float

    @property
    def coefs(self) -> np.ndarray:
        """``(k, p)`` array: row ``j`` is ``solutions[j].w``."""
        return np.vstack([s.w for s in self.solutions])

    @property
    def objectives(self) -> np.ndarray:
        return np.array([s.objective for s in self.solutions])

    @property
    def gaps(self) -> np.ndarray:
        return np.array([s.gap for s in self.solutions])

    @property
    def statuses(self) -> list[str]:
        return [str(s.status) for s in self.solutions]

    def __len__(self) -> int:
        return len(self.solutions)

    def __getitem__(self, j) -> Solution:
        return self.solutions[j]

    def __iter__(self) -> Iterator[Solution]:
        return iter(self.solutions)

    def __repr__(self) -> str:
        return (f"SolutionPath(k={len(self)}, lams=[{self.lams.max():.3g} .. {self.lams.min():.3g}], "
                f"statuses={sorted(set(self.statuses))}, solve_time={self.solve_time:.3g}s)")


def _check_problem(problem) -> None:
    if not isinstance(problem, Problem):
        raise TypeError(f"problem must be a solvers.Problem, got {type(problem).__name__}")
    if problem.kind not in _SCALAR_LAM_KINDS + ("wsqrt-lasso",):
        raise ValueError(
            f"problem must have a penalty level (kind one of {list(_SCALAR_LAM_KINDS) + ['wsqrt-lasso']}), "
            f"got a {problem.kind!r} problem"
        )


def lam_max(problem: Problem) -> float:
    r"""The smallest penalty level at which ``w = 0`` is optimal.

    Parameters
    ----------
    problem : Lasso, SqrtLasso or WeightedSqrtLasso
        Its own ``lam`` (or weights) is not used, only ``A``, ``b`` (and the weights' shape).

    Returns
    -------
    float
        ``lasso``: :math:`\|2A^\top b\|_\infty`; ``sqrt-lasso``: :math:`\|A^\top b\|_\infty/\|b\|`;
        ``wsqrt-lasso``: the multiplier ``t`` of the weights, :math:`\max_i |a_i^\top b|/(\lambda_i\|b\|)`
        (``inf`` when a zero weight meets a column correlated with ``b``). 0 when ``b = 0``.

    Raises
    ------
    ValueError
        A problem without an L1 penalty level (least squares, ridge).
    """
    _check_problem(problem)
    if problem.kind == "ridge":
        raise ValueError("lam_max is defined for the L1 kinds (lasso, sqrt-lasso, wsqrt-lasso), got a 'ridge' problem")
    g = problem.gram.Atb if "gram" in problem.precomputed.computed() else problem.A.T @ problem.b
    corr = np.abs(np.asarray(g, dtype=np.float64))
    nb = float(np.linalg.norm(problem.b))
    if nb == 0.0:
        return 0.0
    if problem.kind == "lasso":
        return float(2.0 * corr.max())
    if problem.kind == "sqrt-lasso":
        return float(corr.max() / nb)
    wts = np.asarray(problem.weights, dtype=np.float64)
    pos = wts > 0
    if np.any(corr[~pos] > 0.0):
        return float("inf")  # an unpenalized column correlated with b: w = 0 is never optimal
    return float(np.max(corr[pos] / wts[pos]) / nb) if np.any(pos) else float("inf")


def lam_grid(problem: Problem, n_lams: int = 20, ratio: float = 1e-3) -> np.ndarray:
    """A geometric grid of ``n_lams`` levels from :func:`lam_max` down to ``ratio · lam_max`` (decreasing).

    Parameters
    ----------
    problem : Lasso, SqrtLasso or WeightedSqrtLasso
        Only ``A``, ``b`` (and the weights) are used, through :func:`lam_max`.
    n_lams : int, default 20
        Number of levels (``>= 1``).
    ratio : float, default 1e-3
        Smallest level over the largest, in ``(0, 1]``.

    Returns
    -------
    ndarray of shape (n_lams,)
        The decreasing levels (for ``wsqrt-lasso``: multipliers of the weights).

    Raises
    ------
    ValueError
        A bad ``n_lams`` or ``ratio``, or a ``lam_max`` that is zero or infinite.
    """
    if isinstance(n_lams, bool) or not isinstance(n_lams, (int, np.integer)) or n_lams < 1:
        raise ValueError(f"n_lams must be an int >= 1, got {n_lams!r}")
    if isinstance(ratio, bool) or not isinstance(ratio, Real) or not (0 < float(ratio) <= 1):
        raise ValueError(f"ratio must be a real number in (0, 1], got {ratio!r}")
    top = lam_max(problem)
    if not np.isfinite(top) or top <= 0:
        raise ValueError(f"lam_max of this problem is {top!r}: no finite geometric grid; pass the levels explicitly")
    return top * np.geomspace(1.0, float(ratio), int(n_lams))


def _check_lams(lams) -> np.ndarray:
    if isinstance(lams, (str, bytes)):
        raise TypeError(f"lams must be a 1-D array of penalty levels, got {type(lams).__name__}")
    try:
        arr = np.array(lams, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"lams must be a 1-D array of penalty levels, got {type(lams).__name__}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"lams must be a non-empty 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"lams must be finite, got {int(np.sum(~np.isfinite(arr)))} NaN/inf value(s)")
    if np.any(arr < 0):
        raise ValueError(f"lams must be >= 0, got minimum {arr.min()!r}")
    return arr


def _at_level(problem: Problem, lam: float, base: Problem | None = None) -> Problem:
    """``problem`` at penalty level ``lam``, on the same ``A``, ``b`` and :attr:`~solvers.Problem.precomputed`.

    Nothing is copied or validated again: the new problem shares the read-only arrays and
    their statistics (the Gram, the QR). Weighted kinds scale the weights of ``base``
    (default ``problem``).
    """
    cls: Any = type(problem)  # a subclass: its own penalty parameter (weights or lam)
    if problem.kind == "wsqrt-lasso":
        wts = np.asarray((base if base is not None else problem).weights, dtype=np.float64) * lam
        new = cls(problem.A, problem.b, weights=wts, copy=False, precomputed=problem.precomputed)
    elif problem.kind in _SCALAR_LAM_KINDS:
        new = cls(problem.A, problem.b, lam=float(lam), copy=False, precomputed=problem.precomputed)
    else:  # pragma: no cover - defensive: _check_problem admits the kinds above only
        raise TypeError(f"cannot change the penalty level of a {type(problem).__name__}")
    return new


def solve_path(problem: Problem, lams, solver="cd", *, warm_start=None, **options: Any) -> SolutionPath:
    r"""Solve ``problem`` at every penalty level of ``lams``, warm-started along decreasing ``λ``.

    Parameters
    ----------
    problem : Ridge, Lasso, SqrtLasso or WeightedSqrtLasso
        The problem whose penalty level varies; its own ``lam`` is ignored. For
        ``WeightedSqrtLasso`` the levels multiply its weights: level ``t`` solves
        :math:`\min_w \|b - Aw\|_2 + t\sum_i \lambda_i|w_i|` (``t = 1`` is the problem itself).
    lams : array_like of shape (k,)
        Penalty levels ``≥ 0``, in any order (duplicates allowed). :func:`lam_grid` gives the
        usual geometric grid below :func:`lam_max`.
    solver : str or Solver, default "cd"
        Any solver of :func:`solvers.solve` that supports the problem's kind.
    warm_start : array_like of shape (p,), optional
        Initial point for the largest level (default: ``w = 0``, the solution above ``lam_max``).
    **options
        Passed to every solve (e.g. ``tol``).

    Returns
    -------
    SolutionPath
        One :class:`Solution` per level, in the order of ``lams``, each validated by
        :func:`solvers.solve` (status and certificate as for a single solve).

    Raises
    ------
    TypeError, ValueError
        A problem without a penalty level, malformed ``lams`` or ``warm_start``, an unknown
        solver or one that does not support the kind (as :func:`solvers.solve`).

    Notes
    -----
    The problems along the path share ``A``, ``b`` and their caches, so the Gram matrix
    (Gram-based solvers) or the QR factor (the reference) is computed once for the whole
    path. The levels are solved from the largest to the smallest, each from the previous
    solution.
    """
    t0 = time.perf_counter()
    _check_problem(problem)
    arr = _check_lams(lams)
    impl = get_solver(solver)
    if warm_start is not None:
        warm_start = problem._check_w(warm_start, "warm_start")
    order = np.argsort(-arr, kind="stable")
    sols: list[Solution | None] = [None] * arr.size
    probs: list[Problem | None] = [None] * arr.size
    w_prev = warm_start
    prev = problem
    for j in order:
        # a copy of the previous level: it shares whatever the solver cached on that one
        pj = _at_level(prev, float(arr[j]), problem)
        sol = solve(pj, impl, warm_start=w_prev, **options)
        sols[j], probs[j] = sol, pj
        w_prev, prev = sol.w, pj
    return SolutionPath(lams=arr, solutions=tuple(sols), problems=tuple(probs), solve_time=time.perf_counter() - t0)
