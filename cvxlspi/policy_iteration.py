r"""Least-squares policy iteration (LSPI / BRPI) as a scikit-learn-style estimator.

.. math::

    w_k = \arg\min_w \ \mathrm{loss}_{\pi_k}(w) + \mathrm{penalty}(w), \qquad
    \pi_{k+1}(s) = \arg\max_a \phi(s, a)^\top w_k,

where the loss is the LSTD-Q fixed-point residual (``evaluation="lstdq"``, LSPI), the
Bellman residual (``"brm"``, BRPI) or its double-sampled unbiased version (``"brm-double"``)
— see :mod:`cvxlspi.evaluation` — and the greedy step is :mod:`cvxlspi.greedy`.

:meth:`LSPI.fit` is a short loop over three parts: an :class:`~cvxlspi.evaluation.Evaluator`
(the linear system of the current policy, updated over the rows whose next action changed),
an :class:`Improver` (the greedy step on the batch's next-state sets) and a :class:`StopRule`
(change metrics, one cycle detector, the stop criteria).

References
----------
Thesis §3.3 (eq. 3.27–3.28), §4.4, §6; docs/errata.md items 1–5, 24, 26. Lagoudakis & Parr,
"Least-squares policy iteration", JMLR 4 (2003).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import inspect
import json
import numbers
import time
import warnings
from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi import model_selection as _ms
from cvxlspi._validation import check_choice, check_gamma, check_int, check_real
from cvxlspi.bases import Basis, basis_from_dict, basis_to_dict
from cvxlspi.evaluation import (
    BatchArrays,
    EvaluationData,
    Evaluator,
    check_basis_matches,
    check_regularizer,
    make_problem,
)
from cvxlspi.greedy import GreedyStep, GreedyStepUndefined
from cvxlspi.policies import GreedyPolicy, RandomPolicy
from cvxlspi.vocabulary import (
    EVALUATIONS,
    GREEDY_METHODS,
    ON_CYCLE,
    PSD_MODES,
    SCALES,
    STOP_REASONS,
    TERMINALS,
    default_solver,
    problem_kind,
)

__all__ = ["LSPI", "IterationRecord", "BatchPolicy", "Improver", "StopRule", "ConvergenceWarning",
           "NotFittedError"]

ConvergenceWarning = solvers.ConvergenceWarning
_OPTIMAL = ("optimal", "optimal_inaccurate")
#: format version written by :meth:`LSPI.to_dict`
FORMAT_VERSION = 1
#: nesting depth of a saved model beyond which loading refuses it (a real model needs < 10)
MAX_DEPTH = 32


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before :meth:`LSPI.fit` (sklearn's convention: ValueError + AttributeError)."""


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

    iteration: int
    weights: np.ndarray
    status: str
    solver: str
    solver_iterations: int
    gap: float
    objective: float
    changed: float
    action_change: float
    weight_change: float
    time_features: float
    time_solve: float
    time_greedy: float
    gain: np.ndarray | None = None
    cycle: int | None = None
    n_clipped: int = 0
    lam: float | None = None
    rows_updated: float = 1.0
    stop_reason: str | None = None

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d["weights"] = _json_floats(self.weights)
        d["gain"] = None if self.gain is None else _json_floats(np.asarray(self.gain))
        for k in _RECORD_FLOATS:
            d[k] = _json_float(d[k])
        return d

    @classmethod
    def from_dict(cls, r: dict) -> IterationRecord:
        """Inverse of :meth:`to_dict`; named ``ValueError`` for malformed records."""
        if not isinstance(r, dict):
            raise ValueError(f"history record must be a dict, got {type(r).__name__}")
        fields = [f.name for f in dataclasses.fields(cls)]
        required = [f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
        unknown = sorted(set(r) - set(fields))
        missing = [k for k in required if k not in r]
        if unknown or missing:
            raise ValueError(f"malformed history record (unknown keys {unknown}, missing keys {missing})")
        try:
            out = dict(r)
            out["iteration"] = _int_from_json(r["iteration"], "iteration", 1)
            for k in ("status", "solver"):
                if not isinstance(r[k], str):
                    raise ValueError(f"{k} must be a string, got {r[k]!r}")
            out["solver_iterations"] = _int_from_json(r["solver_iterations"], "solver_iterations", 0)
            out["weights"] = _floats_from_json(r["weights"], "weights")
            if out["weights"].ndim != 1:
                raise ValueError(f"weights must be a flat list of numbers, got shape {out['weights'].shape}")
            out["gain"] = None if r.get("gain") is None else _floats_from_json(r["gain"], "gain")
            for k in (*_RECORD_FLOATS, "time_features", "time_solve", "time_greedy"):
                out[k] = _named_float(r[k], k)
            if r.get("lam") is not None:
                out["lam"] = _named_float(r["lam"], "lam")
            if r.get("cycle") is not None:
                out["cycle"] = _int_from_json(r["cycle"], "cycle", 1)
            if "n_clipped" in r:
                out["n_clipped"] = _int_from_json(r["n_clipped"], "n_clipped", 0)
            if "rows_updated" in r:
                v = _named_float(r["rows_updated"], "rows_updated")
                if not 0.0 <= v <= 1.0:
                    raise ValueError(f"rows_updated must be a number in [0, 1], got {r['rows_updated']!r}")
                out["rows_updated"] = v
            reason = r.get("stop_reason")
            if reason is not None and (not isinstance(reason, str) or reason not in STOP_REASONS):
                raise ValueError(f"stop_reason must be None or one of {list(STOP_REASONS)}, got {reason!r}")
            return cls(**out)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"malformed history record {r.get('iteration')!r}: {exc}") from None


_RECORD_FLOATS = ("gap", "objective", "weight_change", "action_change", "changed")


def _json_float(x):
    """Finite floats as numbers; nan/inf/-inf as the strings 'nan'/'inf'/'-inf' (strict JSON)."""
    x = float(x)
    return x if np.isfinite(x) else repr(x)


def _json_floats(a):
    """A float array as nested lists with non-finite entries encoded by :func:`_json_float`."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 0:
        return _json_float(a)
    return [_json_floats(x) for x in a]


def _float_from_json(x):
    if isinstance(x, bool) or not isinstance(x, (numbers.Real, str)):
        raise ValueError(f"expected a number or 'nan'/'inf'/'-inf', got {x!r}")
    if isinstance(x, str) and x not in ("nan", "inf", "-inf"):
        raise ValueError(f"expected a number or 'nan'/'inf'/'-inf', got {x!r}")
    return float(x)


def _named_float(x, name):
    try:
        return _float_from_json(x)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None


def _int_from_json(x, name, minimum):
    if isinstance(x, bool) or not isinstance(x, numbers.Integral) or x < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {x!r}")
    return int(x)


def _search_to_json(search):
    if search is None:
        return None
    return {"lam": _json_float(search.lam), "lams": _json_floats(search.lams), "scores": _json_floats(search.scores),
            "std_errors": _json_floats(search.std_errors), "n_iter": [int(k) for k in search.n_iter]}


def _search_from_json(d):
    """A saved :class:`~cvxlspi.model_selection.LambdaSearch`, validated (None stays None)."""
    if d is None:
        return None
    name = "saved model: fitted.lam_search_"
    if not isinstance(d, dict) or set(d) != {"lam", "lams", "scores", "std_errors", "n_iter"}:
        raise ValueError(f"{name} must be a dict with keys lam, lams, scores, std_errors, n_iter, got {d!r:.80}")
    lams = _floats_from_json(d["lams"], f"{name}.lams")
    scores = _floats_from_json(d["scores"], f"{name}.scores")
    std_errors = _floats_from_json(d["std_errors"], f"{name}.std_errors")
    n_iter = d["n_iter"]
    if not (isinstance(n_iter, list) and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0
                                             for k in n_iter)):
        raise ValueError(f"{name}.n_iter must be a list of ints >= 0, got {n_iter!r:.80}")
    if not (lams.ndim == 1 and lams.shape == scores.shape == std_errors.shape == (len(n_iter),)):
        raise ValueError(f"{name}: lams, scores, std_errors and n_iter must be 1-D lists of one length, got "
                         f"shapes {lams.shape}, {scores.shape}, {std_errors.shape}, {len(n_iter)}")
    try:
        lam = _float_from_json(d["lam"])
    except ValueError as exc:
        raise ValueError(f"{name}.lam: {exc}") from None
    if lam not in lams:
        raise ValueError(f"{name}.lam={lam!r} is not on the saved grid {lams.tolist()}")
    return _ms.LambdaSearch(lam=lam, lams=lams, scores=scores, std_errors=std_errors,
                            n_iter=np.asarray(n_iter, dtype=np.int64))


def _floats_from_json(x, name):
    def conv(v):
        if isinstance(v, list):
            return [conv(u) for u in v]
        return _float_from_json(v)
    if not isinstance(x, list):
        raise ValueError(f"{name} must be a list of numbers, got {type(x).__name__}")
    try:
        out = np.asarray(conv(x), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{name}: {exc}") from None
    return out


def _check_depth(obj, limit: int = MAX_DEPTH) -> None:
    """Refuse containers nested deeper than ``limit`` (walked without recursion)."""
    stack = [(obj, 0)]
    while stack:
        x, depth = stack.pop()
        if isinstance(x, (dict, list)):
            if depth >= limit:
                raise ValueError(f"saved model is nested deeper than {limit} levels; it is not a cvxlspi.LSPI model")
            stack.extend((v, depth + 1) for v in (x.values() if isinstance(x, dict) else x))


def _basis_from_saved(d, where: str):
    if not isinstance(d, dict):
        raise ValueError(f"saved model: {where} must be a dict describing a basis, got {type(d).__name__}")
    try:
        return basis_from_dict(d)
    except ValueError as exc:
        raise ValueError(f"saved model: {where} {str(exc).replace('basis description ', '', 1)}") from None


# ------------------------------------------------------------------- the parts of the loop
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
        sets = [self.data.next_states(j) for j in range(1, self.n_sets + 1)]
        if self.step.method == "closed-form":
            gain = self.step.gain(w)
            return BatchPolicy([-S @ gain.T for S in sets], gain=gain)
        if self.data.chunk_size is None:  # the cached state factors of the next states
            idx = [self.step.indices(w, S, state_factor=self.data.next_state_factor(j + 1))
                   for j, S in enumerate(sets)]
        else:  # chunk by chunk, from the states (no N x p factor is kept)
            idx = [np.concatenate([self.step.indices(w, S[c]) for c in self.data.chunks()]) for S in sets]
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


@dataclasses.dataclass(frozen=True, eq=False)
class _Run:
    """One policy iteration inside :meth:`LSPI.fit` (the search of ``lam="auto"`` makes several)."""

    history: list
    solutions: list
    reason: str
    cycle_detected: bool
    cv_results: list | None
    cv_split: str | None
    weights: np.ndarray
    selected_iteration: int | None
    converged: bool


# ------------------------------------------------------------------------------ estimator
class LSPI:
    r"""Regularized least-squares policy iteration (LSPI, BRPI and double-sampled BRM).

    Parameters
    ----------
    basis : Basis
        Features :math:`\phi(s, a)` (:mod:`cvxlspi.bases`). Not modified: :meth:`fit`
        fits a copy (:attr:`basis_`) on the batch's states *and* next states (with the batch's
        actions), so that data-dependent ranges such as the Laplace bounds 1.1·max|x| cover
        every state where Q is evaluated (CartPole's terminal next states lie beyond the
        last visited state).
    gamma : float in [0, 1), default 0.99
    evaluation : {"lstdq", "brm", "brm-double"}, default "lstdq"
        LSTD-Q fixed point (LSPI), Bellman residual (BRPI), or the unbiased double-sampled
        Bellman residual (needs ``transitions.next_states2``).
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}, default "ridge"
    lam : float, "auto", "cv", array_like or None, default "auto"
        λ of ridge/lasso/sqrt-lasso. ``"auto"`` (default): policy iteration runs once per λ
        of a fixed grid (ridge: 0 and 1e-9…1e-3 per sample, a decade apart; lasso/sqrt-lasso:
        7 values from λ_max down to 1e-3·λ_max) and the run whose returned policy has the
        highest discounted return in a linear model of the batch
        (:class:`cvxlspi.model_selection.BatchModel`, no interaction with the environment)
        is kept — of the runs within one standard error of the best, the one nearest the
        default λ = 1e-6 (ridge) or the sparsest (L1); :attr:`lam_search_` holds every
        score. For "none" and "wsqrt-lasso", which have no λ, ``"auto"`` does nothing.
        ``"cv"``: chosen at every evaluation step by ``cv``-fold cross-validation by episode
        over a 20-point path (:mod:`cvxlspi.model_selection`); an array: cross-validated
        over those values.
        A number: that λ. None: 1e-6 per sample for ridge (``DEFAULT_RIDGE_LAM``, the
        default before ``"auto"``), cross-validated for lasso/sqrt-lasso. The λ of every
        step is in :attr:`IterationRecord.lam`. Its scale follows ``scale`` (default:
        per-sample means, see :mod:`cvxlspi.evaluation`).
    solver : str or solvers.Solver, default "auto"
        Any registered solver supporting the problem kind; ``"auto"`` picks ``"closed-form"``
        for none/ridge and ``"cd"`` for the L1 kinds, so naming a regularizer is enough.
    actions : array_like, optional
        Candidate actions of the greedy step (default: 201-point grid on [−3, 3] per action
        dimension for continuous bases; all actions for discrete ones; none for the closed
        form of :class:`~cvxlspi.bases.Quadratic`).
    max_iter : int >= 1, default 20
    tol : float >= 0, default 1e-6
        Relative tolerance of the closed-form (Quadratic) greedy step, where actions are
        real numbers. It is used for three things there: an action counts as changed when
        ``|a_new − a_old| > tol · max|a_old|``; the weights count as stable when
        ``‖w_k − w_{k−1}‖ ≤ tol · ‖w_k‖`` (unless ``weight_tol`` is given); two gains are the
        same policy for cycle detection when ``‖K − K'‖ ≤ tol · ‖K‖``. For discrete/grid
        greedy steps ``tol`` plays no role: the policy is stable only when *no* greedy
        action on the batch's next states changed (exact comparison).
    weight_tol : float >= 0, optional
        Also stop when ``‖w_k − w_{k−1}‖ ≤ weight_tol · ‖w_k‖``, for every greedy method.
        None (default): ``tol`` for the closed form, no weight criterion for discrete/grid
        steps (a small weight change can still flip actions at near ties, so it is not
        convergence there).
    policy0 : None, "random", Policy or callable, default None
        Initial policy π0 evaluated first. None: the zero action for continuous actions (so a
        Quadratic basis on an LQR starts from K0 = 0, the thesis' L0 = 0, docs/errata.md item 24) and action
        0 for discrete actions (the greedy policy of w = 0 under lowest-index tie breaking).
        ``"random"``: uniformly random discrete actions / N(0, 1) continuous actions drawn with
        ``seed`` — a one-sample (unbiased for LSTD-Q) evaluation of the random data policy.
        A callable maps states ``(n, state_dim)`` to actions. Note that "action 0" can itself
        be a fixed point of LSPI on a batch (measured: CartPole, 800 RBFs, ridge), so
        compare starts when results look degenerate.
    seed : int or None
        Used only by ``policy0="random"``.
    terminal : {"zero", "bootstrap"}, default "zero"
        Terminated transitions do not bootstrap ("zero") or do ("bootstrap"); truncated
        ones always bootstrap.
    solver_options : dict, optional
        Passed to ``solvers.solve`` (e.g. ``{"tol": 1e-10}``).
    verbose : bool, default False
        Print one line per iteration.
    greedy : {"auto", "discrete", "grid", "closed-form", "naive"}, default "auto"
    scale : {"mean", "sum"}, default "mean"
    psd : {"clip", "raise"}, default "clip"
        ``"brm-double"``: handling of an indefinite double-sampled Gram.
    on_cycle : {"stop", "continue"}, default "stop"
        What to do when the greedy policy repeats an earlier (non-consecutive) policy.
    chunk_size : int, optional
        Build every statistic in chunks of this many rows and keep no N × p matrix, so
        memory is O(chunk_size · p + p²) and N can exceed memory for features (10⁶
        transitions × 802 features fit in < 2 GiB). ``"brm"`` is then solved through its
        p × p Gram matrix, which squares the condition number of C (see
        :class:`~cvxlspi.evaluation.Evaluator`). None (default): in memory.
    cv : int >= 2, default 5
        Folds of the cross-validated λ (by episode; by transition only when the batch has
        no episode boundaries, with a ``UserWarning``). Shuffled with ``seed`` when given,
        round robin over the episodes otherwise: deterministic either way.
    select : {"last", "average", "best-residual", "model-return"}, default "last"
        The iterate returned when policy iteration cycles or stops at ``max_iter``
        (:func:`cvxlspi.model_selection.select_iterate`): the last one, the mean weights of
        the cycle (or of the last half of the iterates), the iterate with the lowest
        Bellman optimality residual on the batch, or the iterate whose policy earns most in
        the linear model of the batch that ``lam="auto"`` uses (one rollout per iterate;
        with ``lam="auto"``, the λ is chosen on the runs' last iterates first). None of
        them interacts with the environment. A converged run returns its last iterate.
        :attr:`selected_iteration_` says which.

    Notes
    -----
    **Stopping**, checked in this order after each improvement: a policy cycle (with
    ``on_cycle="stop"``) → ``"cycle"``; no greedy action changed → ``"policy-stable"``; the
    weight criterion (see ``tol``/``weight_tol``) → ``"weights-stable"``; otherwise
    ``"max_iter"`` after ``max_iter`` iterations. A solve with status ``"error"`` stops at
    once (``"solver-failure"``). :attr:`converged_` is True only for ``"policy-stable"`` /
    ``"weights-stable"`` *and* a last solve with status ``"optimal"`` or
    ``"optimal_inaccurate"``.

    **The default configuration** (``evaluation="lstdq"``, ``regularizer="ridge"``,
    ``lam="auto"``, ``solver="auto"``, i.e. the closed form) was chosen by measurement
    (README, *Good policies without hand-tuning*). On Cart-Pole (``cvxlspi bench control``,
    Laplace basis, 10 datasets) it balances 500 steps on 9 of 10 datasets of the
    benchmark and on 10 of 10 fresh ones, where any fixed λ reaches at most 9 and
    ``lam="cv"`` 6: the held-out error of one evaluation step does not track the quality
    of the greedy policy, the model return of the policy does. On the 1-D LQR with the
    exact :class:`Quadratic` basis it reaches K* within 5e-3 on 20 of 20 data seeds
    (max 3.4e-3). It costs one policy iteration per grid point (8). The former default,
    the thesis' weighted square-root LASSO on the square LSTD-Q system, zeroes the a² weight
    of the exact LQR basis (the SPICE weights penalise the columns of A = ΦᵀC/N, not of the
    data) and raises
    :class:`~cvxlspi.greedy.GreedyStepUndefined`.

    Attributes
    ----------
    basis_ : Basis
        The fitted copy of ``basis``.
    weights_ : ndarray (n_features,)
        Q-weights of the last evaluation; the learned policy is greedy w.r.t. them.
    n_iter_ : int
    converged_ : bool
        See *Stopping* in the Notes.
    stop_reason_ : str
        ``"policy-stable"``, ``"weights-stable"``, ``"cycle"``, ``"max_iter"`` or
        ``"solver-failure"``.
    cycle_detected_ : bool
    history_ : list of IterationRecord
    selected_iteration_ : int or None
        1-based iteration whose weights are :attr:`weights_` (None for ``select="average"``
        of several iterates).
    lam_search_ : cvxlspi.model_selection.LambdaSearch or None
        With ``lam="auto"``: the grid, the model return of each run's policy and the
        chosen λ; the other fitted attributes are those of the chosen run. None otherwise.
    cv_results_ : list of cvxlspi.model_selection.CVResult or None
        The cross-validation of every evaluation step (None for a fixed λ).
    cv_split_ : {"episode", "transition"} or None
        The unit of the folds.
    solutions_ : list of solvers.Solution
    gain_ : ndarray or None
        K of :math:`a = -Ks` when the greedy step is the closed form (Quadratic basis).
    n_features_ : int

    Examples
    --------
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> from cvxlspi.bases import Quadratic
    >>> from cvxlspi.lqr import LQR
    >>> m, rng = LQR.thesis_1d(), np.random.default_rng(0)
    >>> s = rng.standard_normal((2000, 1)) * 2; a = rng.standard_normal((2000, 1))
    >>> t = SimpleNamespace(states=s, actions=a, rewards=m.reward(s, a), next_states=m.sample(s, a, rng))
    >>> model = LSPI(Quadratic(1, 1), regularizer="none", solver="closed-form").fit(t)
    >>> bool(abs(model.gain_[0, 0] - m.optimal_gain()[0, 0]) < 0.02)
    True
    """

    def __init__(self, basis, gamma=0.99, evaluation="lstdq", regularizer="ridge", lam="auto", solver="auto",
                 actions=None, max_iter=20, tol=1e-6, policy0=None, seed=None, terminal="zero",
                 solver_options=None, verbose=False, greedy="auto", scale="mean", psd="clip", on_cycle="stop",
                 weight_tol=None, chunk_size=None, cv=5, select="last"):
        self.basis = basis
        self.gamma = gamma
        self.evaluation = evaluation
        self.regularizer = regularizer
        self.lam = lam
        self.solver = solver
        self.actions = actions
        self.max_iter = max_iter
        self.tol = tol
        self.policy0 = policy0
        self.seed = seed
        self.terminal = terminal
        self.solver_options = solver_options
        self.verbose = verbose
        self.greedy = greedy
        self.scale = scale
        self.psd = psd
        self.on_cycle = on_cycle
        self.weight_tol = weight_tol
        self.chunk_size = chunk_size
        self.cv = cv
        self.select = select

    # ------------------------------------------------------------------ sklearn protocol
    @classmethod
    def _param_names(cls) -> list[str]:
        sig = inspect.signature(cls.__init__)
        return [p for p in sig.parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict:
        """Constructor parameters (scikit-learn convention)."""
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params) -> LSPI:
        """Set constructor parameters; unknown names raise ``ValueError``. Returns self."""
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(f"invalid parameter {k!r} for LSPI; valid parameters: {valid}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        defaults = {k: p.default for k, p in inspect.signature(type(self).__init__).parameters.items() if k != "self"}
        parts = [repr(self.basis)]
        for k, d in defaults.items():
            if k == "basis":
                continue
            v = getattr(self, k)
            same = v is d or (isinstance(v, (str, int, float, bool, type(None))) and type(v) is type(d) and v == d)
            if not same:
                parts.append(f"{k}={v!r}")
        return f"LSPI({', '.join(parts)})"

    # ------------------------------------------------------------------ validation
    def _validate(self, resolve_solver: bool = True):
        """Check every parameter; return ``(gamma, regularizer, lam, impl, opts)``.

        With ``resolve_solver=False`` (loading a saved model) the solver is only checked for
        its form (a non-empty name or a Solver instance) and ``impl`` is None: a model fitted
        with a custom solver loads and predicts in a process where that name is not
        registered; :meth:`fit` resolves it.
        """
        if not isinstance(self.basis, Basis) and not (callable(self.basis) and hasattr(self.basis, "fit")):
            raise TypeError(f"basis must be a cvxlspi.bases.Basis, got {type(self.basis).__name__}")
        gamma = check_gamma(self.gamma)
        check_choice(self.evaluation, "evaluation", EVALUATIONS)
        self._cv_lams = None
        if isinstance(self.lam, str) and self.lam == "auto":  # λ chosen in fit: only the regularizer is checked
            regularizer, _ = check_regularizer(self.regularizer, 1.0 if _ms.wants_auto(self.regularizer, "auto") else None)
            lam = None
        elif _ms.wants_cv(self.regularizer, self.lam):  # λ from the data (named errors inside)
            self._cv_lams = _ms.check_cv(self.regularizer, self.lam, self.evaluation, self.cv, self.chunk_size)
            regularizer, lam = self.regularizer, None
        else:
            regularizer, lam = check_regularizer(
                self.regularizer, _ms.DEFAULT_RIDGE_LAM if self.lam is None and self.regularizer == "ridge" else self.lam)
        _ms.check_n_folds(self.cv)
        check_choice(self.select, "select", _ms.SELECT)
        if self.select == "best-residual" and self.chunk_size is not None:
            raise ValueError("select='best-residual' needs the in-memory features, got chunk_size="
                             f"{self.chunk_size}; use select='last' or 'average'")
        check_choice(self.terminal, "terminal", TERMINALS)
        check_choice(self.scale, "scale", SCALES)
        check_choice(self.psd, "psd", PSD_MODES)
        check_choice(self.on_cycle, "on_cycle", ON_CYCLE)
        check_choice(self.greedy, "greedy", GREEDY_METHODS)
        if isinstance(self.max_iter, (bool, np.bool_)) or not isinstance(self.max_iter, numbers.Integral):
            raise TypeError(f"max_iter must be an int >= 1, got {type(self.max_iter).__name__} {self.max_iter!r}")
        check_int(self.max_iter, "max_iter", minimum=1)
        check_real(self.tol, "tol", low=0.0)
        if self.weight_tol is not None:
            check_real(self.weight_tol, "weight_tol", low=0.0)
        if self.chunk_size is not None:
            check_int(self.chunk_size, "chunk_size", minimum=1)
        if not isinstance(self.verbose, (bool, np.bool_)):
            raise TypeError(f"verbose must be a bool, got {type(self.verbose).__name__} {self.verbose!r}")
        opts = {} if self.solver_options is None else self.solver_options
        if not isinstance(opts, dict):
            raise TypeError(f"solver_options must be a dict or None, got {type(opts).__name__}")
        if self.seed is not None and (isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral)):
            raise TypeError(f"seed must be an int or None, got {type(self.seed).__name__} {self.seed!r}")
        p0 = self.policy0
        if not (p0 is None or (isinstance(p0, str) and p0 == "random") or callable(p0)):
            raise ValueError(f"policy0 must be None, 'random', a Policy or a callable states -> actions, got {p0!r}")
        # the one default-solver rule; support is asked by the kinds a solver declares
        solver = default_solver(regularizer) if isinstance(self.solver, str) and self.solver == "auto" else self.solver
        if not resolve_solver:
            if isinstance(solver, str):
                if not solver.strip():
                    raise ValueError(f"solver must be a non-empty solver name, got {solver!r}")
            elif not (hasattr(solver, "solve") and hasattr(solver, "supports")):
                raise TypeError(f"solver must be a registered name (str) or a Solver instance, "
                                f"got {type(solver).__name__}")
            return gamma, regularizer, lam, None, opts
        try:
            impl = solvers.get_solver(solver)
        except ValueError as exc:
            raise ValueError(f"solver: {exc}") from None
        kind = problem_kind(regularizer)
        kinds = getattr(impl, "kinds", None)
        if kinds is not None and kind not in kinds:
            able = [name for name in solvers.available_solvers()
                    if kind in getattr(solvers.get_solver(name), "kinds", ())]
            raise ValueError(
                f"solver {getattr(impl, 'name', solver)!r} does not support regularizer={regularizer!r} "
                f"({kind!r} problems); solvers that do: {able} (or solver='auto')"
            )
        return gamma, regularizer, lam, impl, opts

    # ------------------------------------------------------------------ hooks of the loop
    def _lam_at(self, k: int, system, lam, next_actions=None):
        """The λ of evaluation step ``k``: ``lam``, or cross-validated for the evaluated policy."""
        return lam if self._cv is None else self._cv(next_actions).lam

    # ------------------------------------------------------------------ fitting
    def _initial_policy(self, batch: BatchArrays):
        """π0 as a callable states -> actions (one RandomPolicy instance for both next-state sets)."""
        p0 = self.policy0
        if p0 is None:
            if batch.discrete:
                return lambda S: np.zeros(S.shape[0], dtype=np.int64)
            return lambda S: np.zeros((S.shape[0], batch.action_dim))
        if isinstance(p0, str):  # "random"
            pol = RandomPolicy(self.basis_.n_actions, seed=self.seed) if batch.discrete else \
                RandomPolicy(action_dim=batch.action_dim, seed=self.seed)
            return pol
        return lambda S: np.asarray(p0(S))

    _FITTED = ("weights_", "n_iter_", "converged_", "cycle_detected_", "stop_reason_", "history_", "solutions_",
               "gain_", "_step_", "selected_iteration_", "cv_results_", "cv_split_", "lam_search_")

    def _clear_fitted(self):
        for name in self._FITTED:
            if name in self.__dict__:
                delattr(self, name)

    def _undefined_message(self, k: int, exc: Exception) -> str:
        msg = f"LSPI iteration {k}: {exc}"
        if self.regularizer == "wsqrt-lasso" and self.evaluation == "lstdq":
            msg += (
                ". The weighted square-root LASSO (SPICE weights) applied to the square p x p LSTD-Q system "
                "shrank the a^2 weight to >= 0 (it penalises the columns of A = Phi^T C, not of the data). "
                "Use regularizer='none' (exact basis), evaluation='brm' (the thesis pairs WL1 with BRPI), or a "
                "small-lambda ridge, e.g. regularizer='ridge', lam=1e-6"
            )
        else:
            msg += (". Try less regularization (smaller lam or regularizer='none'), more exploratory data, or a "
                    "grid greedy step (greedy='grid')")
        return msg

    def _setup(self, transitions, gamma):
        """Validate the batch once, fit the basis copy; return the evaluation data and the greedy step."""
        batch = BatchArrays.from_transitions(transitions)
        if self.evaluation == "brm-double" and batch.next_states2 is None:
            raise ValueError(
                "evaluation='brm-double' needs transitions.next_states2 (a second independent next state per "
                "transition), got None; collect with double_sample=True or use 'lstdq'/'brm'"
            )
        check_basis_matches(self.basis, batch)
        basis_ = copy.deepcopy(self.basis)
        try:
            # fit on states and next states: Q is evaluated at both (Laplace bounds must cover s')
            S_all = [batch.states] + batch.next_state_sets
            basis_.fit(np.concatenate(S_all), np.concatenate([batch.actions] * len(S_all)))
        except ValueError as exc:
            raise ValueError(f"basis does not fit the transitions: {exc}") from None
        self._clear_fitted()
        self.basis_ = basis_
        self.n_features_ = basis_.n_features
        data = EvaluationData(batch, basis_, gamma, terminal=self.terminal, scale=self.scale, check_input=False,
                              chunk_size=self.chunk_size)
        return data, GreedyStep(basis_, actions=self.actions, method=self.greedy)

    def fit(self, transitions) -> LSPI:
        """Run policy iteration on a batch of transitions; return ``self``.

        Parameters
        ----------
        transitions : cvxlspi.Transitions
            The batch (``next_states2`` needed for ``evaluation="brm-double"``). Any object
            with the same attributes is validated as a ``Transitions`` would be.

        Returns
        -------
        self

        Raises
        ------
        TypeError, ValueError
            Invalid parameters (named), or a basis that does not match the batch.
        GreedyStepUndefined
            The closed-form greedy step of a Quadratic basis is undefined at some iteration.
            The estimator is then left unfitted (no ``weights_``; fitted attributes of an
            earlier fit are removed); the iterations so far are in the exception's
            ``history`` attribute. With ``lam="auto"``, only when it is undefined for every
            λ of the grid (a run where it is undefined scores −inf).

        Warns
        -----
        ConvergenceWarning
            ``max_iter`` reached without convergence, a policy cycle was detected, or the
            solver did not report optimality.
        """
        gamma, regularizer, lam, impl, opts = self._validate()
        data, step = self._setup(transitions, gamma)
        if self.lam is None and regularizer == "ridge":  # the default λ is per sample: convert for scale="sum"
            lam = lam * _ms.lam_factor(self.evaluation, regularizer, self.scale, data.n_samples)
        search = None
        auto = _ms.wants_auto(regularizer, self.lam)
        model = _ms.BatchModel(data, seed=self.seed) if auto else None
        if auto:
            run, search = self._search(data, step, regularizer, impl, opts, model)
        else:
            run = self._run(data, step, regularizer, lam, impl, opts)
        if self.select == "model-return" and run.reason in ("cycle", "max_iter"):  # a converged run is kept
            run = self._select_by_model(run, model or _ms.BatchModel(data, seed=self.seed), step)
        self._warn(run.history, run.reason, run.cycle_detected)
        self.history_, self.solutions_ = run.history, run.solutions
        self.cycle_detected_ = run.cycle_detected
        self.stop_reason_ = run.reason
        self.cv_results_, self.cv_split_ = run.cv_results, run.cv_split
        self.lam_search_ = search
        self.selected_iteration_ = run.selected_iteration
        self._finish(run.weights, len(run.history), run.converged)
        return self

    def _select_by_model(self, run: _Run, model, step) -> _Run:
        """``select="model-return"``: the iterate of ``run`` whose policy earns most in ``model``."""
        returns = [model.returns(lambda S, w=r.weights: step(w, S)) for r in run.history]
        w, it, _ = _ms.select_iterate("model-return", [r.weights for r in run.history], [], run.reason,
                                      run.history[-1].cycle, returns)
        return dataclasses.replace(run, weights=w, selected_iteration=it)

    def _search(self, data, step, regularizer, impl, opts, model):
        """``lam="auto"``: one run per λ of the grid, the run whose policy scores best in a :class:`BatchModel`."""
        grid_A = grid_b = None
        if regularizer != "ridge":  # the L1 grid starts at λ_max of the first evaluation system
            n_sets = 2 if self.evaluation == "brm-double" else 1
            pi0 = self._initial_policy(data.batch)
            acts = [data.check_next_actions(pi0, j, name="policy0") for j in range(1, n_sets + 1)]
            system = Evaluator(data, self.evaluation, psd=self.psd).system(acts)
            grid_A, grid_b = system.A, system.b
        lams = _ms.auto_lams(regularizer, self.evaluation, self.scale, data.n_samples, grid_A, grid_b)
        runs, scores, last_exc = [], [], None
        caught = []
        for lam in lams:
            with warnings.catch_warnings(record=True) as rec:  # only the chosen run's warnings are shown
                warnings.simplefilter("always")
                try:
                    run = self._run(data, step, regularizer, float(lam), impl, opts)
                except GreedyStepUndefined as exc:
                    run, last_exc = None, exc
            caught.append(rec)
            runs.append(run)
            ok = run is not None and run.reason != "solver-failure"  # a failed run has no policy to score
            scores.append(model.returns(lambda S, w=run.weights: step(w, S)) if ok else None)
        if all(r is None for r in scores):
            if last_exc is not None:
                raise last_exc
            best = len(runs) - 1
            std_errors = np.full(len(runs), np.inf)
        else:
            std_errors = _ms.paired_std_errors(scores)
            # ties go to the measured default λ of ridge, to the sparsest λ of the L1 kinds
            ref = _ms.AUTO_RIDGE_LAMS[::-1].index(_ms.DEFAULT_RIDGE_LAM) if regularizer == "ridge" else 0
            best = _ms.choose_lambda(scores, ref)
        scores = np.array([-np.inf if r is None else float(np.mean(r)) for r in scores])
        for w in caught[best]:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        search = _ms.LambdaSearch(lam=float(lams[best]), lams=lams, scores=scores, std_errors=std_errors,
                                  n_iter=np.array([0 if r is None else len(r.history) for r in runs]))
        return runs[best], search

    def _run(self, data, step, regularizer, lam, impl, opts) -> _Run:
        """One policy iteration on the prepared data with a fixed λ (or a λ cross-validated per step)."""
        n_sets = 2 if self.evaluation == "brm-double" else 1
        evaluator = Evaluator(data, self.evaluation, psd=self.psd)
        improve = Improver(step, data, n_sets)
        # weight-change stop: closed form uses tol; discrete/grid only when weight_tol is given
        closed = step.method == "closed-form"
        wtol = self.weight_tol if self.weight_tol is not None else (self.tol if closed else None)
        stop = StopRule(self.tol, wtol, self.on_cycle, data.batch.discrete)
        self._cv = None if not _ms.wants_cv(regularizer, self.lam) else _ms.LambdaCV(
            data, evaluation=self.evaluation, regularizer=regularizer, lams=self._cv_lams, n_folds=self.cv,
            seed=self.seed, solver=impl, solver_options=opts)
        rho = _ms.BellmanOptimalityResidual(data) if self.select == "best-residual" else None
        residuals = []
        pi0 = self._initial_policy(data.batch)  # one instance: independent random actions at s'1 and s'2
        policy = BatchPolicy([data.check_next_actions(pi0, j, name="policy0") for j in range(1, n_sets + 1)])

        history, solutions, reason, w_prev = [], [], None, None
        for k in range(1, self.max_iter + 1):
            # 1. evaluate π_{k-1}: build or update the linear system, then solve the regression
            t0 = time.perf_counter()
            system = evaluator.system(policy.actions)
            lam_k = self._lam_at(k, system, lam, policy.actions[0])
            problem = make_problem(system, regularizer, lam_k, check_input=False, copy=False)  # a fresh system
            t1 = time.perf_counter()
            sol = solvers.solve(problem, solver=impl, warm_start=w_prev, **opts)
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
                              "with converged_=False", ConvergenceWarning, stacklevel=3)
                break
            # 2. improve: the greedy policy π_k on the next-state sets
            try:
                new = improve(w)
                if rho is not None:
                    residuals.append(rho(w, new.actions[0]))
            except GreedyStepUndefined as exc:
                self._clear_fitted()
                err = GreedyStepUndefined(self._undefined_message(k, exc))
                history.append(IterationRecord(**common, changed=float("nan"), action_change=float("nan"),
                                               time_greedy=time.perf_counter() - t2))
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
            if self.verbose:
                self._print(rec)
            if reason is not None:
                break
            policy, w_prev = new, w
        else:
            reason = "max_iter"
            history[-1] = dataclasses.replace(history[-1], stop_reason=reason)
        last_ok = history[-1].status in _OPTIMAL
        cv = self._cv
        self._cv = None  # it holds the batch's features: not kept on the fitted model
        rule = "last" if self.select == "model-return" else self.select  # model-return: after the run (fit)
        w_sel, selected, _ = _ms.select_iterate(
            rule, [r.weights for r in history], residuals, reason, history[-1].cycle)
        return _Run(history=history, solutions=solutions, reason=reason, cycle_detected=stop.cycle_detected,
                    cv_results=None if cv is None else cv.results, cv_split=None if cv is None else cv.split,
                    weights=w_sel, selected_iteration=selected,
                    converged=reason in ("policy-stable", "weights-stable") and last_ok)

    def _print(self, rec) -> None:
        g = "" if rec.gain is None else f" K={np.array2string(rec.gain.ravel(), precision=6)}"
        print(f"[LSPI] iter {rec.iteration:3d}  status={rec.status}  changed={rec.changed:.3%}  "
              f"dw={rec.weight_change:.3g}{g}  t=({rec.time_features:.3f}, {rec.time_solve:.3f}, "
              f"{rec.time_greedy:.3f}) s" + (f"  CYCLE period {rec.cycle}" if rec.cycle else "")
              + (f"  stop: {rec.stop_reason}" if rec.stop_reason else ""))

    def _warn(self, history, reason, cycle_detected) -> None:
        """The ConvergenceWarnings of a finished fit (a solver failure has warned already)."""
        last = history[-1]
        if reason == "cycle":
            warnings.warn(
                f"LSPI: policy cycle (chattering) of period {last.cycle} detected at iteration {last.iteration}: "
                "the greedy policy repeats an earlier one; stopping with the last weights. Try a regularizer, more "
                "data or evaluation='lstdq'.",
                ConvergenceWarning, stacklevel=3,
            )
        elif reason == "max_iter":
            warnings.warn(
                f"LSPI did not converge in max_iter={self.max_iter} iterations (last share of greedy actions "
                f"changed: {last.changed:.3%}, relative weight change "
                f"{last.weight_change:.3g}); increase max_iter"
                + (" — a policy cycle was detected" if cycle_detected else ""),
                ConvergenceWarning, stacklevel=3,
            )
        last_ok = last.status in _OPTIMAL
        bad = [r.iteration for r in history if r.status not in _OPTIMAL]
        if bad and reason != "solver-failure":
            warnings.warn(f"LSPI: the solver did not report optimality at iterations {bad} "
                          f"(statuses {[history[i - 1].status for i in bad]})"
                          + ("" if last_ok else "; the last solve is not optimal, so converged_=False"),
                          ConvergenceWarning, stacklevel=3)

    def _finish(self, w, n_iter, converged, sol=None):
        self.weights_ = np.array(w, dtype=np.float64)
        self.n_iter_ = int(n_iter)
        self.converged_ = bool(converged)
        self._step_ = GreedyStep(self.basis_, actions=self.actions, method=self.greedy)
        self.gain_ = None
        if self._step_.method == "closed-form":
            try:
                self.gain_ = self._step_.gain(w)
            except ValueError:  # GreedyStepUndefined, or non-finite weights of a loaded model
                self.gain_ = None

    # ------------------------------------------------------------------ prediction
    def _check_fitted(self):
        if not hasattr(self, "weights_"):
            raise NotFittedError("this LSPI instance is not fitted yet; call fit(transitions) first")

    def predict(self, states) -> np.ndarray:
        """Greedy actions of the learned policy: ``(n,)`` ints or ``(n, action_dim)`` floats."""
        self._check_fitted()
        return self._step_(self.weights_, states)

    def q_values(self, states, actions=None) -> np.ndarray:
        r"""Learned :math:`Q(s_i, a_i) = \phi(s_i, a_i)^\top w`, shape (n,).

        For discrete bases ``actions=None`` gives the table of all actions, shape
        ``(n, n_actions)``.
        """
        self._check_fitted()
        if actions is None:
            if getattr(self.basis_, "discrete", False):
                return self.basis_.q_values(self.weights_, states)
            raise ValueError("actions must be given for a continuous-action basis, got None")
        return self.basis_(states, actions) @ self.weights_

    def policy(self) -> GreedyPolicy:
        """The learned greedy policy as a :class:`~cvxlspi.policies.GreedyPolicy` (usable with envs)."""
        self._check_fitted()
        return GreedyPolicy(self.basis_, self.weights_, actions=self.actions, method=self.greedy)

    def evaluate(self, env, n_episodes: int = 10, seed: int | None = None, **kwargs):
        """Roll out the learned policy (:meth:`cvxlspi.policies.Policy.evaluate`)."""
        return self.policy().evaluate(env, n_episodes=n_episodes, seed=seed, **kwargs)

    # ------------------------------------------------------------------ persistence (JSON, no pickle)
    def to_dict(self) -> dict:
        """JSON-able description: parameters, fitted basis, weights and history.

        Callable ``policy0``/Solver instances are stored by ``repr`` and come back as None /
        their name.
        """
        params = {}
        for k, v in self.get_params().items():
            if k == "basis":
                params[k] = basis_to_dict(v)
            elif k == "actions" or (k == "lam" and np.ndim(v) == 1):  # a λ path as a list
                params[k] = None if v is None else np.asarray(v).tolist()
            elif k == "policy0":
                params[k] = v if (v is None or isinstance(v, str)) else {"repr": repr(v)}
            elif k == "solver":
                params[k] = v if isinstance(v, str) else getattr(v, "name", repr(v))
            else:
                params[k] = v
        out = {"format": "cvxlspi.LSPI", "version": FORMAT_VERSION, "params": params}
        if hasattr(self, "weights_"):
            out["fitted"] = {
                "basis_": basis_to_dict(self.basis_),
                "weights_": _json_floats(self.weights_),
                "n_iter_": self.n_iter_,
                "converged_": self.converged_,
                "cycle_detected_": self.cycle_detected_,
                "stop_reason_": getattr(self, "stop_reason_", None),
                "gain_": None if self.gain_ is None else _json_floats(self.gain_),
                "history_": [r.to_dict() for r in self.history_],
                "lam_search_": _search_to_json(getattr(self, "lam_search_", None)),
            }
        return out

    def save(self, path) -> None:
        """Write :meth:`to_dict` as strict JSON to ``path`` (non-finite floats as "nan"/"inf"/"-inf")."""
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)

    @classmethod
    def from_dict(cls, d: dict) -> LSPI:
        """Rebuild a model from :meth:`to_dict`.

        Every parameter is validated here, as :meth:`fit` would, and so are the format version
        and the fitted state. The solver is the exception: it is saved by name and only the
        name's form is checked, so that a model fitted with a custom Solver instance loads
        (and predicts, which needs no solver) in a process where that name is not registered;
        :meth:`fit` resolves the name (register the solver with
        :func:`solvers.register_solver` first to refit).

        Raises
        ------
        ValueError
            Not a saved model, an unknown format version, containers nested deeper than
            :data:`MAX_DEPTH`, a malformed basis, weights or history.
        TypeError, ValueError
            A parameter of the wrong type or value, named as ``saved model: ...``.
        """
        if not isinstance(d, dict) or d.get("format") != "cvxlspi.LSPI":
            raise ValueError("not a saved cvxlspi.LSPI model (missing format='cvxlspi.LSPI')")
        _check_depth(d)
        version = d.get("version")
        if isinstance(version, bool) or version != FORMAT_VERSION:
            raise ValueError(f"saved model: unsupported format version {version!r}; this cvxlspi reads version "
                             f"{FORMAT_VERSION}")
        raw = d.get("params")
        if not isinstance(raw, dict):
            raise ValueError(f"saved model: 'params' must be a dict, got {type(raw).__name__}")
        valid = cls._param_names()
        unknown = sorted(set(raw) - set(valid))
        if unknown:
            raise ValueError(f"saved model: unknown parameter(s) {unknown}; valid parameters: {valid}")
        if "basis" not in raw:
            raise ValueError("saved model: params lacks the required key 'basis'")
        params = dict(raw)
        params["basis"] = _basis_from_saved(params["basis"], "params.basis")
        if isinstance(params.get("policy0"), dict):
            params["policy0"] = None
        if params.get("actions") is not None:
            if not isinstance(params["actions"], list):
                raise ValueError(f"saved model: params.actions must be a list, got {type(params['actions']).__name__}")
            try:
                _floats_from_json(params["actions"], "params.actions")  # numbers, not ragged
                params["actions"] = np.asarray(params["actions"])
            except ValueError as exc:
                raise ValueError(f"saved model: {exc}") from None
        model = cls(**params)
        try:
            model._validate(resolve_solver=False)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"saved model: {exc}") from None
        f = d.get("fitted")
        if f:
            model._load_fitted(f)
        return model

    def _load_fitted(self, f) -> None:
        if not isinstance(f, dict):
            raise ValueError(f"saved model: 'fitted' must be a dict, got {type(f).__name__}")
        need = ["basis_", "weights_", "n_iter_", "converged_", "cycle_detected_", "history_"]
        missing = [k for k in need if k not in f]
        if missing:
            raise ValueError(f"saved model: 'fitted' lacks the key(s) {missing}")
        self.basis_ = _basis_from_saved(f["basis_"], "fitted.basis_")
        self.n_features_ = self.basis_.n_features
        w = _floats_from_json(f["weights_"], "fitted.weights_")
        if w.shape != (self.n_features_,):
            raise ValueError(f"saved model: fitted.weights_ must have length n_features={self.n_features_} "
                             f"of the saved basis, got shape {w.shape}")
        if not isinstance(f["history_"], list):
            raise ValueError(f"saved model: fitted.history_ must be a list, got {type(f['history_']).__name__}")
        for key in ("converged_", "cycle_detected_"):
            if not isinstance(f[key], bool):
                raise ValueError(f"saved model: fitted.{key} must be true or false, got {f[key]!r}")
        history = [IterationRecord.from_dict(r) for r in f["history_"]]
        for i, rec in enumerate(history, 1):
            if rec.iteration != i:
                raise ValueError(f"saved model: fitted.history_[{i - 1}].iteration must be {i} (records in order), "
                                 f"got {rec.iteration}")
            if rec.weights.shape != (self.n_features_,):
                raise ValueError(f"saved model: fitted.history_[{i - 1}].weights must have length "
                                 f"n_features={self.n_features_}, got shape {rec.weights.shape}")
        self.history_ = history
        self.solutions_ = []
        self.cycle_detected_ = f["cycle_detected_"]
        reason = f.get("stop_reason_")
        if reason is not None and reason not in STOP_REASONS:
            raise ValueError(f"saved model: fitted.stop_reason_ must be one of {list(STOP_REASONS)}, got {reason!r}")
        self.stop_reason_ = reason
        n_iter = f["n_iter_"]
        if isinstance(n_iter, bool) or not isinstance(n_iter, int) or n_iter < 0:
            raise ValueError(f"saved model: fitted.n_iter_ must be an int >= 0, got {n_iter!r}")
        if n_iter != len(history):
            raise ValueError(f"saved model: fitted.n_iter_ must equal the number of history records "
                             f"({len(history)}), got {n_iter}")
        if history and reason is not None and history[-1].stop_reason not in (None, reason):
            raise ValueError(f"saved model: fitted.stop_reason_={reason!r} does not match the last history record's "
                             f"stop_reason={history[-1].stop_reason!r}")
        if f["converged_"] and reason not in (None, "policy-stable", "weights-stable"):
            raise ValueError(f"saved model: fitted.converged_ is true but fitted.stop_reason_={reason!r} "
                             "(converged needs 'policy-stable' or 'weights-stable')")
        if reason == "cycle" and not f["cycle_detected_"]:
            raise ValueError("saved model: fitted.stop_reason_='cycle' but fitted.cycle_detected_ is false")
        self.lam_search_ = _search_from_json(f.get("lam_search_"))  # absent in models saved before lam="auto"
        self._finish(w, n_iter, f["converged_"])

    @classmethod
    def load(cls, path) -> LSPI:
        """Read a model written by :meth:`save` (JSON; never pickle)."""
        with open(path, encoding="utf-8") as fh:
            try:
                d = json.load(fh)
            except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
                raise ValueError(f"{path} is not a saved cvxlspi.LSPI model (not JSON: {exc})") from None
        return cls.from_dict(d)
