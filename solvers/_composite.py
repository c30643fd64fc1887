r"""``"cd+clarabel"``: coordinate descent, then Clarabel as a last resort (an explicit composite).

``"cd"`` certifies its answer in every regime it knows (:mod:`solvers.cd`). When it does
not — an exotic problem, or a budget ``max_iter`` too small — this composite solver hands
the problem to the reference Clarabel solver (:class:`solvers.reference.ClarabelSolver`,
compressed formulation, tight tolerances), then runs ``cd`` once more from Clarabel's
point: the interior point has no exact zeros, and ``cd``'s active set and support finish
turn it into a certified sparse point. ``info["stage"]`` says which stage finished
(``cd``'s own stage names, ``"clarabel"`` or ``"clarabel+cd"``) and ``info["composite"]``
lists the solvers that ran.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

from ._base import BaseSolver
from ._certificate import evaluate
from ._problems import Problem
from ._solution import Solution, Status

__all__ = ["CDThenClarabel"]


class CDThenClarabel(BaseSolver):
    """``"cd"``, then (only if it did not certify) Clarabel, then ``"cd"`` from Clarabel's point.

    Parameters
    ----------
    **cd_options
        Options of :class:`solvers.cd.CoordinateDescent` (``tol``, ``max_iter``, ...); the
        same ``tol`` is the declared tolerance of the composite.
    """

    name = "cd+clarabel"
    kinds = frozenset({"lasso", "sqrt-lasso", "wsqrt-lasso"})

    def __init__(self, **cd_options: Any):
        from .cd import CoordinateDescent

        self._cd = CoordinateDescent(**cd_options)

    @property
    def tol(self) -> float:
        return self._cd.tol

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a cd that does not certify is what this solver is for
            first = self._cd.solve(problem, warm_start=warm_start, **options)
        if first.status == Status.OPTIMAL:
            return _relabel(first, ["cd"], first.info["stage"], t0)
        from .reference import ClarabelSolver

        ref = ClarabelSolver(formulation="compressed", tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # its point is certified below, never trusted
                mid = ref.solve(problem)
        except Exception:  # noqa: BLE001 - a backend failure must not hide cd's best point
            return _relabel(first, ["cd", "clarabel (failed)"], first.info["stage"], t0)
        opts = {**options, "max_iter": max(int(options.get("max_iter", self._cd.options["max_iter"])), 1000)}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            last = self._cd.solve(problem, warm_start=mid.w, **opts)
        ran = ["cd", "clarabel", "cd"]
        if last.status == Status.OPTIMAL:
            return _relabel(last, ran, "clarabel+cd", t0, iterations=first.iterations + last.iterations)
        # cd could not certify even from Clarabel's point: Clarabel's own point and dual
        # (judged by solvers.solve like any other solver's)
        F, gap = evaluate(problem, mid.w, mid.info.get("dual"))
        if gap <= self.tol * F:
            info = {"tol": self.tol, "dual": mid.info.get("dual")}
            sol = Solution(w=mid.w, objective=F, status=Status.OPTIMAL, solver=self.name, iterations=first.iterations
                           + mid.iterations, gap=gap, solve_time=0.0, raw_status=mid.raw_status, info=info)
            return _relabel(sol, ran, "clarabel", t0)
        best = last if last.objective <= first.objective else first
        return _relabel(best, ran, best.info["stage"], t0)


def _relabel(sol: Solution, ran: list, stage: str, t0: float, iterations: int | None = None) -> Solution:
    import dataclasses

    info = {**sol.info, "stage": stage, "composite": ran}
    return dataclasses.replace(
        sol, solver="cd+clarabel", info=info, solve_time=time.perf_counter() - t0,
        iterations=sol.iterations if iterations is None else iterations,
    )
