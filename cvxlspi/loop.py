r"""The policy-iteration loop, in three named parts: evaluate, improve, stop.

.. math::

    w_k = \arg\min_w \ \mathrm{loss}_{\pi_{k-1}}(w) + \mathrm{penalty}(w), \qquad
    \pi_k(s) = \arg\max_a \phi(s, a)^\top w_k .

:func:`policy_iteration` runs it once with a λ rule: an
:class:`~cvxlspi.evaluation.Evaluator` builds the linear system of the current policy (updated
over the rows whose next action changed), ``solvers.solve`` solves the regression, an
:class:`Improver` takes the greedy step on the batch's next-state sets and a :class:`StopRule`
decides. :class:`cvxlspi.LSPI` validates its parameters, chooses λ
(:mod:`cvxlspi.lam_selection`) and calls it.

References
----------
Thesis §3.3 (eq. 3.27–3.28), §4.4; docs/errata.md items 1–5. Lagoudakis & Parr,
"Least-squares policy iteration", JMLR 4 (2003).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi import model_selection as _ms
from cvxlspi._json import json_float, json_floats
from cvxlspi._schema import integer, json_field, number, numbers, parse, text
from cvxlspi.evaluation import EvaluationData, Evaluator, make_problem
from cvxlspi.greedy import GreedyStep, GreedyStepUndefined
from cvxlspi.vocabulary import STOP_REASONS

__all__ = ["IterationRecord", "BatchPolicy", "Improver", "Change", "StopRule", "Run", "policy_iteration",
           "print_record", "warn_run"]

ConvergenceWarning = solvers.ConvergenceWarning
#: statuses whose weights are a solution
OPTIMAL = ("optimal", "optimal_inaccurate")
_RECORD_FLOATS = ("gap", "objective", "weight_change", "action_change", "changed")


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """One policy-iteration step, as stored in :attr:`LSPI.history_`.

    Attributes
    ----------
    iteration : int
        1-based: record k holds the evaluation of π_{k-1} and the improvement to π_k.
    weights : ndarray (p,)
        :math:`w_k`, the Q-weights of the evaluated policy.
    status, solver : str
        Solver status (``solvers.Status`` value) and name.
    solver_iterations : int
    gap : float
        Optimality certificate of the solve (``solvers.certificate``).
    objective : float
        Objective value of the evaluation problem at ``weights``.
    changed : float
        Share of the batch's next states whose greedy action changed
        (exact comparison for discrete/grid actions; relative change > ``tol`` otherwise).
    action_change : float
        ``max |a_new − a_old| / max |a_old|`` over the next states (0 for identical policies).
    weight_change : float
        ``‖w_k − w_{k−1}‖ / ‖w_k‖`` (inf at the first iteration).
    time_features, time_solve, time_greedy : float
        Seconds spent building the problem (Φ′ and A, b), in the solver, in the greedy step.
    gain : ndarray or None
        K of the improved policy :math:`a = -Ks` (quadratic basis, closed-form greedy).
    cycle : int or None
        Period of a detected policy cycle (chattering), e.g. 2 for π_k = π_{k−2}.
    n_clipped : int
        ``"brm-double"``: eigenvalues of the double-sampled Gram clipped to 0.
    lam : float or None
        The regularization parameter of this evaluation step (None for "none"/"wsqrt-lasso").
    rows_updated : float
        Share of the rows of Φ′ recomputed for this step (1.0: a fresh build; less: the
        incremental update of :class:`~cvxlspi.evaluation.Evaluator`).
    stop_reason : str or None
        Set on the last record only: the criterion that stopped the iteration, one of
        ``"policy-stable"``, ``"weights-stable"``, ``"cycle"``, ``"max_iter"``,
        ``"solver-failure"`` (see :attr:`LSPI.stop_reason_`).
    """

    iteration: int = json_field(integer(1))
    weights: np.ndarray = json_field(numbers(ndim=1))
    status: str = json_field(text([str(s) for s in solvers.Status]))
    solver: str = json_field(text())
    solver_iterations: int = json_field(integer(0))
    gap: float = json_field(number())
    objective: float = json_field(number())
    changed: float = json_field(number())
    action_change: float = json_field(number())
    weight_change: float = json_field(number())
    time_features: float = json_field(number())
    time_solve: float = json_field(number())
    time_greedy: float = json_field(number())
    gain: np.ndarray | None = json_field(numbers(), default=None, nullable=True)
    cycle: int | None = json_field(integer(1), default=None, nullable=True)
    n_clipped: int = json_field(integer(0), default=0)
    lam: float | None = json_field(number(), default=None, nullable=True)
    rows_updated: float = json_field(number(0.0, 1.0), default=1.0)
    stop_reason: str | None = json_field(text(STOP_REASONS), default=None, nullable=True)

    def to_dict(self) -> dict:
        """The record as strict JSON (arrays as lists, non-finite floats as strings); inverse: :meth:`from_dict`."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["weights"] = json_floats(self.weights)
        d["gain"] = None if self.gain is None else json_floats(np.asarray(self.gain))
        for k in _RECORD_FLOATS:
            d[k] = json_float(d[k])
        return d

    @classmethod
    def from_dict(cls, r: dict, name: str = "history record") -> IterationRecord:
        """Inverse of :meth:`to_dict`, read against the fields' declared JSON forms (:mod:`cvxlspi._schema`).

        A malformed record is a ``ValueError`` naming ``name`` and the field.
        """
        return parse(cls, r, name)


@dataclass(frozen=True, eq=False)
class BatchPolicy:
    """A policy as policy iteration sees it: its actions on each next-state set of the batch.

    Attributes
    ----------
    actions : list of ndarray
        One array per next-state set (``[a1]``, or ``[a1, a2]`` for a double-sampled batch).
    indices : list of ndarray or None
        Candidate indices of the actions (discrete and grid greedy steps).
    gain : ndarray or None
        K of :math:`a = -Ks` (closed-form greedy step).
    """

    actions: list
    indices: list | None = None
    gain: np.ndarray | None = None

    @property
    def signature(self):
        """What identifies the policy on the batch: a digest of the indices, or the gain."""
        if self.indices is not None:
            return hashlib.sha1(np.ascontiguousarray(np.concatenate(self.indices)).view(np.uint8)).hexdigest()
        return self.gain


class Improver:
    """The greedy step on the batch's next-state sets: weights → :class:`BatchPolicy`.

    Parameters
    ----------
    step : GreedyStep
    data : EvaluationData
        Gives the next-state sets and their cached state factors.
    n_sets : int
        1, or 2 for a double-sampled evaluation.
    """

    def __init__(self, step: GreedyStep, data: EvaluationData, n_sets: int):
        self.step, self.data, self.n_sets = step, data, n_sets

    def __call__(self, w) -> BatchPolicy:
        if self.step.method == "closed-form":
            gain = self.step.gain(w)
            sets = [self.data.next_states(j) for j in range(1, self.n_sets + 1)]
            return BatchPolicy([-S @ gain.T for S in sets], gain=gain)
        if self.data.chunk_size is None:  # the cached state factors of the next states
            idx = [self.step.indices(w, self.data.next_states(j + 1), state_factor=self.data.next_state_factor(j + 1))
                   for j in range(self.n_sets)]
        else:  # part by part (on the scheduler's workers, if any), from the states: no N x p factor is kept
            idx = self.data.greedy_indices(self.step, w, self.n_sets)
        return BatchPolicy([self.step.candidates[i] for i in idx], indices=idx)


@dataclass(frozen=True)
class Change:
    """How the policy moved in one step (see :class:`IterationRecord`)."""

    changed: float
    action_change: float
    cycle: int | None
    reason: str | None


class StopRule:
    """Change metrics, cycle detection and the stop criteria of policy iteration.

    Parameters
    ----------
    tol : float
        Relative tolerance of continuous actions and of gains (see :class:`LSPI`).
    weight_tol : float or None
        Stop when ``‖w_k − w_{k−1}‖ ≤ weight_tol · ‖w_k‖``; None: no weight criterion.
    on_cycle : {"stop", "continue"}
    discrete : bool
        Discrete actions are compared exactly.
    """

    def __init__(self, tol: float, weight_tol: float | None, on_cycle: str, discrete: bool):
        self.tol, self.weight_tol, self.on_cycle, self.discrete = tol, weight_tol, on_cycle, discrete
        # signatures of the improved policies (iteration k at index k − 1): a digest of the
        # action indices or a copy of the gain, O(max_iter) memory, never the N-row action arrays
        self.signatures: list = []
        self.cycle_detected = False

    def _same(self, a, b) -> bool:
        if a is None or b is None:
            return False
        if isinstance(a, str) or isinstance(b, str):
            return a == b
        return float(np.linalg.norm(a - b)) <= self.tol * max(float(np.linalg.norm(a)), 1e-300)

    def _action_diff(self, new, old):
        if self.discrete:
            return np.asarray(new) != np.asarray(old)
        d = np.abs(np.asarray(new, dtype=float) - np.asarray(old, dtype=float))
        scale = max(float(np.max(np.abs(old))) if np.size(old) else 0.0, 1e-300)
        return (d > self.tol * scale).any(axis=1) if d.ndim == 2 else d > self.tol * scale

    def __call__(self, k: int, new: BatchPolicy, old: BatchPolicy, weight_change: float) -> Change:
        """Compare π_k (``new``) with π_{k−1} (``old``) and decide whether to stop."""
        if new.indices is not None and old.indices is not None:
            diffs = [i != j for i, j in zip(new.indices, old.indices)]
        else:
            diffs = [self._action_diff(b, a) for b, a in zip(new.actions, old.actions)]
        diff = np.logical_or.reduce(diffs)
        changed = float(np.mean(diff)) if np.size(diff) else 0.0
        b1, a1 = np.asarray(new.actions[0], dtype=float), np.asarray(old.actions[0], dtype=float)
        num = float(np.max(np.abs(b1 - a1))) if b1.size else 0.0
        den = float(np.max(np.abs(a1))) if a1.size else 0.0
        action_change = num / den if den > 0 else (0.0 if num == 0 else float("inf"))
        # one cycle detector: the new policy equals a non-consecutive earlier one (chattering)
        cycle = None
        sig = new.signature
        sig = sig if sig is None or isinstance(sig, str) else np.array(sig, dtype=np.float64)
        if changed > 0:
            for j in range(len(self.signatures) - 2, -1, -1):
                if self._same(sig, self.signatures[j]):
                    cycle = k - (j + 1)
                    break
        self.signatures.append(sig)
        reason = None
        if cycle is not None:
            self.cycle_detected = True
            if self.on_cycle == "stop":
                reason = "cycle"
        if reason is None:
            if changed == 0.0:
                reason = "policy-stable"
            elif self.weight_tol is not None and k > 1 and weight_change <= self.weight_tol:
                reason = "weights-stable"
        return Change(changed, action_change, cycle, reason)


@dataclass(frozen=True, eq=False)
class Run:
    """The outcome of one :func:`policy_iteration` (``lam="auto"`` makes one per λ of its grid).

    Attributes
    ----------
    history : list of IterationRecord
    solutions : list of solvers.Solution
    reason : str
        Why it stopped (:data:`cvxlspi.vocabulary.STOP_REASONS`).
    cycle_detected : bool
    weights : ndarray (p,)
        The returned iterate (``select`` rule of :func:`policy_iteration`).
    selected_iteration : int or None
        Its 1-based iteration (None for an average of several).
    converged : bool
        A stable policy or stable weights, *and* an optimal last solve.
    cv_results : list of CVResult or None
        Set by the cross-validated λ (:class:`~cvxlspi.lam_selection.CrossValidatedLambda`).
    cv_split : {"episode", "transition"} or None
    """

    history: list
    solutions: list
    reason: str
    cycle_detected: bool
    weights: np.ndarray
    selected_iteration: int | None
    converged: bool
    cv_results: list | None = None
    cv_split: str | None = None


def undefined_message(k: int, exc: Exception, regularizer: str, evaluation: str) -> str:
    """The message of an undefined greedy step at iteration ``k``, with what to try instead."""
    msg = f"LSPI iteration {k}: {exc}"
    if regularizer == "wsqrt-lasso" and evaluation == "lstdq":
        return msg + (
            ". The weighted square-root LASSO (SPICE weights) applied to the square p x p LSTD-Q system "
            "shrank the a^2 weight to >= 0 (it penalises the columns of A = Phi^T C, not of the data). "
            "Use regularizer='none' (exact basis), evaluation='brm' (the thesis pairs WL1 with BRPI), or a "
            "small-lambda ridge, e.g. regularizer='ridge', lam=1e-6"
        )
    return msg + (". Try less regularization (smaller lam or regularizer='none'), more exploratory data, or a "
                  "grid greedy step (greedy='grid')")


def print_record(rec: IterationRecord) -> None:
    """Print one line per iteration (``LSPI(verbose=True)``).

    Parameters
    ----------
    rec : IterationRecord
        The iteration just ended.
    """
    g = "" if rec.gain is None else f" K={np.array2string(rec.gain.ravel(), precision=6)}"
    print(f"[LSPI] iter {rec.iteration:3d}  status={rec.status}  changed={rec.changed:.3%}  "
          f"dw={rec.weight_change:.3g}{g}  t=({rec.time_features:.3f}, {rec.time_solve:.3f}, "
          f"{rec.time_greedy:.3f}) s" + (f"  CYCLE period {rec.cycle}" if rec.cycle else "")
          + (f"  stop: {rec.stop_reason}" if rec.stop_reason else ""))


def policy_iteration(data: EvaluationData, step: GreedyStep, *, evaluation: str, regularizer: str,
                     lam_at: Callable, solver, solver_options: dict, policy0: Callable, max_iter: int,
                     tol: float, weight_tol: float | None, on_cycle: str = "stop", psd: str = "clip",
                     select: str = "last", callback: Callable | None = None) -> Run:
    """Run policy iteration once on prepared data.

    Parameters
    ----------
    data : EvaluationData
        The batch with its fitted basis (features of the states, next states).
    step : GreedyStep
        The greedy step.
    evaluation : {"lstdq", "brm", "brm-double"}
        The evaluation rule.
    regularizer : str
        The penalty of the evaluation problem.
    lam_at : callable
        ``lam_at(next_actions) -> float or None``: the λ of the step that evaluates the policy
        with these actions at the next states.
    solver : solvers.Solver
        The resolved solver.
    solver_options : dict
        Passed to ``solvers.solve``.
    policy0 : callable
        States → actions of π0.
    max_iter : int
        Iteration cap.
    tol, weight_tol : float
        The stop rule's tolerances; with ``weight_tol=None`` the weight criterion is ``tol``
        for the closed-form greedy step and absent otherwise.
    on_cycle : {"stop", "continue"}, default "stop"
        What a detected policy cycle does.
    psd : {"clip", "raise"}, default "clip"
        ``"brm-double"``: handling of an indefinite Gram.
    select : {"last", "average", "best-residual", "model-return"}, default "last"
        The iterate returned by a run that does not converge (``"model-return"`` is applied
        by the caller, which holds the batch model: here it returns the last iterate).
    callback : callable, optional
        Called with each :class:`IterationRecord` as it ends.

    Returns
    -------
    Run

    Raises
    ------
    GreedyStepUndefined
        The closed-form greedy step is undefined; the records so far are its ``history``.
    """
    n_sets = 2 if evaluation == "brm-double" else 1
    evaluator = Evaluator(data, evaluation, psd=psd)
    improve = Improver(step, data, n_sets)
    if weight_tol is None and step.method == "closed-form":  # discrete/grid: only when weight_tol is given
        weight_tol = tol
    stop = StopRule(tol, weight_tol, on_cycle, data.discrete)
    rho = _ms.BellmanOptimalityResidual(data) if select == "best-residual" else None
    residuals = []
    # one π0 instance: independent random actions at s'1 and s'2
    policy = BatchPolicy([data.check_next_actions(policy0, j, name="policy0") for j in range(1, n_sets + 1)])

    history, solutions, reason, w_prev = [], [], None, None
    for k in range(1, max_iter + 1):
        # 1. evaluate π_{k-1}: build or update the linear system, then solve the regression
        t0 = time.perf_counter()
        system = evaluator.system(policy.actions)
        lam_k = lam_at(policy.actions[0])
        problem = make_problem(system, regularizer, lam_k, check_input=False, copy=False)  # a fresh system
        t1 = time.perf_counter()
        sol = solvers.solve(problem, solver=solver, warm_start=w_prev, **solver_options)
        t2 = time.perf_counter()
        w = np.asarray(sol.w, dtype=np.float64)
        weight_change = (float("inf") if w_prev is None
                         else float(np.linalg.norm(w - w_prev)) / max(float(np.linalg.norm(w)), 1e-300))
        common = dict(iteration=k, weights=w.copy(), status=str(sol.status), solver=sol.solver,
                      solver_iterations=int(sol.iterations), gap=float(sol.gap), objective=float(sol.objective),
                      weight_change=weight_change, time_features=t1 - t0, time_solve=t2 - t1,
                      n_clipped=system.n_clipped, lam=lam_k, rows_updated=evaluator.rows_updated)
        solutions.append(sol)
        if str(sol.status) == "error":  # the weights mean nothing: stop, not converged
            reason = "solver-failure"
            history.append(IterationRecord(**common, changed=float("nan"), action_change=float("nan"),
                                           time_greedy=0.0, stop_reason=reason))
            warnings.warn(f"LSPI: the solver {sol.solver!r} failed (status 'error') at iteration {k}; stopping "
                          "with converged_=False", ConvergenceWarning, stacklevel=4)
            break
        # 2. improve: the greedy policy π_k on the next-state sets
        try:
            new = improve(w)
            if rho is not None:
                residuals.append(rho(w, new.actions[0]))
        except GreedyStepUndefined as exc:
            history.append(IterationRecord(**common, changed=float("nan"), action_change=float("nan"),
                                           time_greedy=time.perf_counter() - t2))
            err = GreedyStepUndefined(undefined_message(k, exc, regularizer, evaluation))
            err.history = history
            raise err from None
        t3 = time.perf_counter()
        # 3. stop rule: a cycle, an unchanged policy, or stable weights
        change = stop(k, new, policy, weight_change)
        reason = change.reason
        rec = IterationRecord(**common, changed=change.changed, action_change=change.action_change,
                              time_greedy=t3 - t2, gain=None if new.gain is None else new.gain.copy(),
                              cycle=change.cycle, stop_reason=reason)
        history.append(rec)
        if callback is not None:
            callback(rec)
        if reason is not None:
            break
        policy, w_prev = new, w
    else:
        reason = "max_iter"
        history[-1] = dataclasses.replace(history[-1], stop_reason=reason)
    rule = "last" if select == "model-return" else select  # model-return: by the caller, after the run
    w_sel, selected, _ = _ms.select_iterate(rule, [r.weights for r in history], residuals, reason, history[-1].cycle)
    return Run(history=history, solutions=solutions, reason=reason, cycle_detected=stop.cycle_detected,
               weights=w_sel, selected_iteration=selected,
               converged=reason in ("policy-stable", "weights-stable") and history[-1].status in OPTIMAL)


def warn_run(run: Run, max_iter: int) -> None:
    """Issue the ConvergenceWarnings of a finished fit (a solver failure has warned already).

    Parameters
    ----------
    run : Run
        The run the fit keeps.
    max_iter : int
        The iteration cap, named in the warning.
    """
    last = run.history[-1]
    if run.reason == "cycle":
        warnings.warn(
            f"LSPI: policy cycle (chattering) of period {last.cycle} detected at iteration {last.iteration}: "
            "the greedy policy repeats an earlier one; stopping with the last weights. Try a regularizer, more "
            "data or evaluation='lstdq'.", ConvergenceWarning, stacklevel=4)
    elif run.reason == "max_iter":
        warnings.warn(
            f"LSPI did not converge in max_iter={max_iter} iterations (last share of greedy actions "
            f"changed: {last.changed:.3%}, relative weight change {last.weight_change:.3g}); increase max_iter"
            + (" — a policy cycle was detected" if run.cycle_detected else ""), ConvergenceWarning, stacklevel=4)
    bad = [r.iteration for r in run.history if r.status not in OPTIMAL]
    if bad and run.reason != "solver-failure":
        warnings.warn(f"LSPI: the solver did not report optimality at iterations {bad} "
                      f"(statuses {[run.history[i - 1].status for i in bad]})"
                      + ("" if last.status in OPTIMAL else "; the last solve is not optimal, so converged_=False"),
                      ConvergenceWarning, stacklevel=4)
