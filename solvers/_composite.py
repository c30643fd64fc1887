r"""``"cd+clarabel"``: coordinate descent, then Clarabel as a last resort (an explicit composite).

``"cd"`` certifies its answer in every regime it knows (:mod:`solvers.cd`). When it does
not — an exotic problem, or a budget ``max_iter`` too small — this composite solver hands
the problem to the reference Clarabel solver (:class:`solvers.reference.ClarabelSolver`
at tolerances of 1e-12), then runs ``cd`` once more from Clarabel's point: the interior
point has no exact zeros, and ``cd``'s active set and support finish turn it into a
certified sparse point. If that does not certify either, ``"clarabel"`` itself runs. Problems without a penalty (``lam = 0``) go to
Clarabel first, which solves them exactly (a least-squares polish, an ``n × n`` problem
for ``n < p``), and to ``cd`` only if Clarabel does not certify.

**Never worse than its parts.** Every stage's answer is judged by the one status rule of
:func:`solvers.solve` (the certificate of :func:`solvers.certificate` against
``tol·certificate_scale``); the answer returned is the certified one of the last stage
that certified at the composite's ``tol`` (``cd`` from Clarabel's point before Clarabel's
own), else the stage's answer with the smallest relative certificate: ``optimal`` if
that meets the tolerance its own stage declares (Clarabel's, ``info["tol"]``), else with
a :class:`~solvers.ConvergenceWarning`.
``info["stage"]`` says which stage finished (``cd``'s own stage names, ``"clarabel"`` or
``"clarabel+cd"``), ``info["composite"]`` lists the solvers that ran and
``info["stages"]`` each one's status and relative certificate.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from typing import Any

from ._base import BaseSolver
from ._certificate import certificate_scale, evaluate
from ._exceptions import ConvergenceWarning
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
        tol = float(options.get("tol", self._cd.tol))
        # (stage, solution, relative certificate, certified at tol, the stage's own declared tol)
        stages: list[tuple[str, Solution, float, bool, float]] = []
        ran: list[str] = []

        def judge(label: str, sol: Solution, own_tol: float) -> bool:
            F, gap = evaluate(problem, sol.w, sol.info.get("dual") if problem.l1 else None)
            S = certificate_scale(problem, F)
            ok = bool(gap <= tol * S)
            if not ok and problem.l1:
                F, gap = evaluate(problem, sol.w, sol.info.get("dual"), refine=True)
                ok = bool(gap <= tol * S)
            stages.append((label, sol, gap / S if S > 0 else float("inf"), ok, own_tol))
            return ok

        def run_cd(start, opts) -> Solution:
            ran.append("cd")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # a cd that does not certify is what this solver is for
                sol = self._cd.solve(problem, warm_start=start, **opts)
            judge(sol.info["stage"], sol, tol)
            return sol

        def run_clarabel(**settings):
            from .reference import ClarabelSolver

            ran.append("clarabel")
            ref = ClarabelSolver(**settings)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # its point is certified below, never trusted
                    sol = ref.solve(problem)
            except Exception:  # noqa: BLE001 - a backend failure must not hide cd's best point
                ran[-1] = "clarabel (failed)"
                return None
            judge("clarabel", sol, float(sol.info.get("tol", tol)))
            return sol

        if not problem.penalty.has_gap:
            # no penalty: Clarabel's least-squares route is exact, cd only a fallback
            mid = run_clarabel()
            if mid is None or not stages[-1][3]:
                run_cd(warm_start, options)
            return self._finish(stages, ran, t0, tol)
        run_cd(warm_start, options)
        if stages[-1][3]:
            return self._finish(stages, ran, t0, tol)
        # tight tolerances: a start from which cd's active set and support finish certify
        mid = run_clarabel(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
        if mid is not None:
            opts = {**options, "max_iter": max(int(options.get("max_iter", self._cd.options["max_iter"])), 1000)}
            last = run_cd(mid.w, opts)
            if stages[-1][3]:
                stages[-1] = ("clarabel+cd", last, *stages[-1][2:])
                return self._finish(stages, ran, t0, tol)
        if not any(s[3] for s in stages):
            run_clarabel()  # the answer of "clarabel" itself, judged at its own tolerance if need be
        return self._finish(stages, ran, t0, tol)

    def _finish(self, stages, ran, t0: float, tol: float) -> Solution:
        certified = [s for s in stages if s[3]]
        # the last stage that certified at tol (cd from Clarabel's point is sparse); else the
        # smallest certificate, 'optimal' if it meets the tolerance its own stage declares
        own_ok = [s for s in stages if s[2] <= s[4]]
        label, sol, rel, ok, own = certified[-1] if certified else min(own_ok or stages, key=lambda s: s[2])
        declared = tol
        if not ok and rel <= own:
            ok, declared = True, own
        status = Status.OPTIMAL if ok else (Status.OPTIMAL_INACCURATE if sol.status is Status.OPTIMAL else Status(sol.status))
        summary = [{"stage": s[0], "status": Status(s[1].status).value, "relative_certificate": float(s[2])} for s in stages]
        if not ok:
            warnings.warn(
                f"[cd+clarabel] no stage certified optimality at tol={tol:g}: the best relative certificate is "
                f"{rel:.2e} (stage {label!r} of {ran}); returning that point with status {status.value!r}. "
                "Raise max_iter, loosen tol, or cross-check with solver='clarabel'.",
                ConvergenceWarning,
                stacklevel=3,
            )
        iterations = sum(s[1].iterations for s in stages)
        info = {**sol.info, "stage": label, "composite": list(ran), "stages": summary, "tol": declared}
        return dataclasses.replace(
            sol, solver=self.name, status=status, info=info, iterations=iterations, solve_time=time.perf_counter() - t0,
        )
