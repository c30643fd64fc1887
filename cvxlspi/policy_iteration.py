r"""Least-squares policy iteration (LSPI / BRPI) as a scikit-learn-style estimator.

.. math::

    w_k = \arg\min_w \ \mathrm{loss}_{\pi_{k-1}}(w) + \mathrm{penalty}(w), \qquad
    \pi_k(s) = \arg\max_a \phi(s, a)^\top w_k,

where the loss is the LSTD-Q fixed-point residual (``evaluation="lstdq"``, LSPI), the
Bellman residual (``"brm"``, BRPI) or its double-sampled unbiased version (``"brm-double"``)
— see :mod:`cvxlspi.evaluation` — and the greedy step is :mod:`cvxlspi.greedy`.

:class:`LSPI` holds the parameters: :meth:`LSPI.fit` validates them, prepares the data once,
hands one policy iteration (:func:`cvxlspi.loop.policy_iteration`) to the λ selector
(:mod:`cvxlspi.lam_selection`) and keeps what it returns. Saving and loading are
:mod:`cvxlspi.persistence`.

References
----------
Thesis §3.3 (eq. 3.27–3.28), §4.4, §6; docs/errata.md items 1–5, 24, 26. Lagoudakis & Parr,
"Least-squares policy iteration", JMLR 4 (2003).
"""

from __future__ import annotations

import copy
import functools
import json
import os
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

import solvers

from cvxlspi import lam_selection as _lam
from cvxlspi._base import ParamsMixin
from cvxlspi._files import atomic_path
from cvxlspi import model_selection as _ms
from cvxlspi import persistence as _io
from cvxlspi._validation import check_choice, check_gamma, check_int, check_real, check_seed, memory_bytes
from cvxlspi.bases import Basis
from cvxlspi._chunks import Parts, batch_summary, check_scheduler
from cvxlspi.evaluation import BatchArrays, EvaluationData, check_basis_matches
from cvxlspi.greedy import THESIS_GRID, GreedyStep, greedy_candidates
from cvxlspi.lam_selection import LamSelector
from cvxlspi.loop import BatchPolicy, Improver, IterationRecord, Run, StopRule, policy_iteration, print_record, warn_run
from cvxlspi.policies import GreedyPolicy, RandomPolicy
from cvxlspi.transitions import ShardedTransitions
from cvxlspi.vocabulary import EVALUATIONS, GREEDY_METHODS, ON_CYCLE, PSD_MODES, SCALES, TERMINALS, default_solver, problem_kind

__all__ = ["LSPI", "IterationRecord", "BatchPolicy", "Improver", "StopRule", "ConvergenceWarning",
           "NotFittedError"]

ConvergenceWarning = solvers.ConvergenceWarning
FORMAT_VERSION = _io.FORMAT_VERSION
MAX_DEPTH = _io.MAX_DEPTH
#: ``chunk_size="auto"``: N × p float arrays the in-memory route holds at its peak (Φ, Φ', C, factors)
IN_MEMORY_ARRAYS = 5
#: ``memory_limit=None``: this share of the machine's physical memory
MEMORY_SHARE = 0.25
#: ``chunk_size="auto"``: bytes of one chunk's N × p arrays when the batch does not fit
CHUNK_BYTES = 2**29
#: ``chunk_size="auto"`` with a scheduler: at least this many parts of an in-memory batch, for the workers
SCHEDULER_PARTS = 8


class NotFittedError(ValueError, AttributeError):
    """The estimator is used before :meth:`LSPI.fit` (sklearn's convention: ValueError + AttributeError)."""


#: the fitted attributes, removed by a fit that fails
_FITTED = ("weights_", "n_iter_", "converged_", "cycle_detected_", "stop_reason_", "history_", "solutions_", "gain_",
           "_step_", "selected_iteration_", "cv_results_", "cv_split_", "lam_search_", "actions_", "chunk_size_",
           "brm_route_")


class LSPI(ParamsMixin):
    r"""Regularized least-squares policy iteration (LSPI, BRPI and double-sampled BRM).

    Parameters
    ----------
    basis : Basis
        Features :math:`\phi(s, a)` (:mod:`cvxlspi.bases`). Not modified: :meth:`fit` fits a copy
        (:attr:`basis_`) on the batch's states *and* next states, so that data-dependent ranges
        such as the Laplace bounds cover every state where Q is evaluated.
    gamma : float in [0, 1), default 0.99
    evaluation : {"lstdq", "brm", "brm-double"}, default "lstdq"
        LSTD-Q fixed point (LSPI), Bellman residual (BRPI), or the unbiased double-sampled
        Bellman residual (needs ``transitions.next_states2``).
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}, default "ridge"
    lam : float, "auto", "cv", array_like, None or a λ selector, default "auto"
        λ of ridge/lasso/sqrt-lasso (:mod:`cvxlspi.lam_selection`). ``"auto"``: one policy
        iteration per λ of a grid, keeping the run whose policy earns most in a linear model
        of the batch (:attr:`lam_search_`). ``"cv"`` or an array: cross-validated by episode
        at every step. A number: that λ. None: 1e-6 per sample for ridge, cross-validated for
        the L1 kinds. Or a selector object. Nothing to choose for "none" and "wsqrt-lasso".
    solver : str or solvers.Solver, default "auto"
        A registered solver of the problem kind; ``"auto"``: closed form or ``"cd"``.
    actions : None, "thesis" or array_like, default None
        Candidate actions of the greedy step. None: all discrete actions, the closed form of
        :class:`~cvxlspi.bases.Quadratic`, else a 201-point grid per action dimension over the
        batch's action range. ``"thesis"``: the thesis' grid on [−3, 3]. See :attr:`actions_`.
    max_iter : int >= 1, default 20
    tol : float >= 0, default 1e-6
        Relative tolerance of the closed-form greedy step for changed actions, stable weights
        (unless ``weight_tol`` is given) and equal gains; discrete and grid actions compare exactly.
    policy0 : None, "random", Policy or callable, default None
        π0: the zero action / action 0 (K0 = 0 on the LQR, docs/errata.md item 24), random
        actions drawn with ``seed``, or a callable from states ``(n, state_dim)`` to actions.
    seed : int or None
        Random π0, fold shuffling and the batch model of ``lam="auto"``.
    terminal : {"zero", "bootstrap"}, default "zero"
        Terminated transitions do not bootstrap ("zero") or do; truncated ones always do.
    solver_options : dict, optional
        Passed to ``solvers.solve`` (e.g. ``{"tol": 1e-10}``).
    verbose : bool, default False
        Print one line per iteration.
    greedy : {"auto", "discrete", "grid", "closed-form", "naive"}, default "auto"
    scale : {"mean", "sum"}, default "mean"
        Per-sample means or the thesis' sums in the evaluation problem.
    psd : {"clip", "raise"}, default "clip"
        ``"brm-double"``: an indefinite double-sampled Gram is clipped, or an error.
    on_cycle : {"stop", "continue"}, default "stop"
        What a repeated earlier (non-consecutive) policy does.
    weight_tol : float >= 0, optional
        Also stop when ``‖w_k − w_{k−1}‖ ≤ weight_tol · ‖w_k‖``. None: ``tol`` for the closed
        form, none for discrete/grid steps (a small change can flip actions at near ties).
    chunk_size : "auto", int or None, default "auto"
        An int: statistics in chunks of this many rows, no N × p matrix kept; ``"brm"`` is then
        solved through its Gram matrix, which squares the condition number. None: in memory.
        ``"auto"``: in memory when its estimate, ``5 · 8 · N · p`` bytes, fits in
        ``memory_limit``, else chunks of :data:`CHUNK_BYTES`. :attr:`chunk_size_` says which.
    memory_limit : float, optional
        Bytes the in-memory route may use under ``chunk_size="auto"``; None: a quarter of
        the machine's physical memory (:data:`MEMORY_SHARE`).
    cv : int >= 2, default 5
        Folds of a cross-validated λ, by episode (by transition, with a ``UserWarning``,
        when the batch has no episode boundaries).
    select : {"auto", "last", "average", "best-residual", "model-return", "joint"}, default "auto"
        The iterate returned by a run that cycles or stops at ``max_iter``: the last, the mean
        of the cycle, the lowest Bellman residual, or the best return in the batch model
        (:func:`cvxlspi.model_selection.select_iterate`). ``"auto"``: ``"model-return"``, or
        ``"last"`` for a :class:`~cvxlspi.transitions.ShardedTransitions` (no batch model).
        ``"joint"``: with ``lam="auto"``, the best (λ, iterate) pair over every iterate of every run.
    callback : callable or None, default None
        ``callback(record)`` with each :class:`IterationRecord` as its iteration ends (of every
        run of ``lam="auto"``, told apart by ``record.lam``). Not saved with the model.
    scheduler : distributed.Client, str or None, default None
        Where the chunked statistics and greedy steps run: a ``distributed.Client`` or a dask
        scheduler name, as :class:`~cvxlspi.evaluation.Evaluator` takes it; ``chunk_size="auto"``
        then chunks (at least :data:`SCHEDULER_PARTS` parts), and workers read the shards of a
        :class:`~cvxlspi.transitions.ShardedTransitions`. Not saved with the model.
    n_jobs : int, default 1
        λ candidates of ``lam="auto"`` run at once in threads (joblib, -1: one per core;
        :data:`cvxlspi.lam_selection.N_JOBS_BACKEND`), with the λ and weights of ``n_jobs=1``.

    Attributes
    ----------
    basis_ : Basis
        The fitted copy of ``basis``.
    weights_ : ndarray (n_features,)
        Q-weights of the returned iterate; the learned policy is greedy w.r.t. them.
    actions_ : ndarray or None
        The greedy step's candidate actions (None: all discrete actions, or the closed form).
    n_iter_ : int
    converged_ : bool
        A stable policy or stable weights, and a last solve with status ``"optimal"`` or
        ``"optimal_inaccurate"``.
    stop_reason_ : str
        ``"policy-stable"``, ``"weights-stable"``, ``"cycle"``, ``"max_iter"`` or
        ``"solver-failure"`` (a solve with status ``"error"`` stops at once).
    cycle_detected_ : bool
    history_ : list of IterationRecord
    selected_iteration_ : int or None
        1-based iteration of :attr:`weights_` (None for an average).
    lam_search_ : cvxlspi.model_selection.LambdaSearch or None
        With ``lam="auto"``: the grid, the model return of each run and the chosen λ.
    cv_results_ : list of cvxlspi.model_selection.CVResult or None
        The cross-validation of every evaluation step (None for a fixed λ).
    cv_split_ : {"episode", "transition"} or None
    solutions_ : list of solvers.Solution
    gain_ : ndarray or None
        K of :math:`a = -Ks` for the closed-form greedy step (Quadratic basis).
    n_features_ : int
    chunk_size_ : int or None
        The rows per chunk of the statistics (None: in memory).
    brm_route_ : {"rows", "gram"} or None
        ``evaluation="brm"``: problems formed from the rows of C (in memory) or from CᵀC
        (chunked, which squares the condition number of C); None otherwise.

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

    basis_: Basis  # set by fit (and by loading), with the other fitted attributes

    def __init__(self, basis: Basis, gamma: float = 0.99, evaluation: str = "lstdq", regularizer: str = "ridge",
                 lam: float | str | ArrayLike | None | LamSelector = "auto", solver: str | solvers.Solver = "auto",
                 actions: str | ArrayLike | None = None, max_iter: int = 20, tol: float = 1e-6,
                 policy0: str | Callable | None = None, seed: int | None = None, terminal: str = "zero",
                 solver_options: dict | None = None, verbose: bool = False, greedy: str = "auto", scale: str = "mean",
                 psd: str = "clip", on_cycle: str = "stop", weight_tol: float | None = None,
                 chunk_size: int | str | None = "auto", memory_limit: float | None = None, cv: int = 5,
                 select: str = "auto", callback: Callable[[IterationRecord], None] | None = None,
                 scheduler=None, n_jobs: int = 1) -> None:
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
        self.memory_limit = memory_limit
        self.cv = cv
        self.select = select
        self.callback = callback
        self.scheduler = scheduler
        self.n_jobs = n_jobs

    # ------------------------------------------------------------------ fitting
    def _validate(self, resolve_solver: bool = True):
        return _check_params(self, resolve_solver)

    def __sklearn_clone__(self) -> LSPI:
        """``sklearn.base.clone``: an unfitted copy; the scheduler and the callback are shared, not deep-copied."""
        shared = ("scheduler", "callback")  # a distributed.Client cannot be deep-copied
        return type(self)(**{k: v if k in shared else copy.deepcopy(v) for k, v in self.get_params().items()})

    def _clear_fitted(self):
        for name in _FITTED:
            self.__dict__.pop(name, None)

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
            The closed-form greedy step of a Quadratic basis is undefined at some iteration
            (with ``lam="auto"``: for every λ of the grid). The estimator is left unfitted; the
            iterations so far are the exception's ``history``.

        Warns
        -----
        ConvergenceWarning
            ``max_iter`` reached without convergence, a policy cycle, or a solver not optimal.
        """
        gamma, regularizer, selector, impl, opts = _check_params(self)
        data, step = _prepare(self, transitions, gamma, selector)
        select = self.select if self.select != "auto" else (
            "last" if isinstance(transitions, ShardedTransitions) else "model-return")
        joint = select == "joint" and isinstance(selector, _lam.ModelReturnLambda)
        select = "model-return" if select == "joint" else select  # without lam="auto": the same rule
        n_jobs = _n_jobs(self.n_jobs)
        ctx = _lam.FitContext(data=data, step=step, evaluation=self.evaluation, regularizer=regularizer,
                              scale=self.scale, psd=self.psd, solver=impl, solver_options=opts, seed=self.seed,
                              policy0=functools.partial(_initial_policy, self.policy0, data.batch,
                                                        getattr(self.basis_, 'n_actions', None), self.seed),
                              n_jobs=n_jobs, scheduler=self.scheduler, joint=joint)
        notify = _chain([c for c in (print_record if self.verbose else None, self.callback) if c is not None])
        run = _Runner(data, step, ctx.policy0, notify, dict(
            evaluation=self.evaluation, regularizer=regularizer, solver=impl, solver_options=opts,
            max_iter=self.max_iter, tol=self.tol, weight_tol=self.weight_tol, on_cycle=self.on_cycle, psd=self.psd,
            select=select))
        try:
            kept, search = selector.select(run, ctx)
        except Exception:
            self._clear_fitted()
            raise
        if select == "model-return" and kept.reason in ("cycle", "max_iter") and not joint:  # converged: kept
            kept = _lam.best_iterate_by_model_return(kept, ctx)
        warn_run(kept, self.max_iter)
        self.history_, self.solutions_ = kept.history, kept.solutions
        self.cycle_detected_, self.stop_reason_ = kept.cycle_detected, kept.reason
        self.cv_results_, self.cv_split_ = kept.cv_results, kept.cv_split
        self.lam_search_, self.selected_iteration_ = search, kept.selected_iteration
        self.brm_route_ = ("gram" if data.chunk_size is not None else "rows") if self.evaluation == "brm" else None
        self._finish(kept.weights, len(kept.history), kept.converged, step.given_actions, step)
        return self

    def _finish(self, w, n_iter, converged, actions, step=None):
        self.weights_, self.n_iter_, self.converged_ = np.array(w, dtype=np.float64), int(n_iter), bool(converged)
        self._step_ = _greedy_step(self.basis_, actions, self.greedy) if step is None else step
        self.actions_, self.gain_ = self._step_.given_actions, _gain(self._step_, self.weights_)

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
            if getattr(self.basis_, "discrete", False):  # ActionBlocks
                return self.basis_.q_values(self.weights_, states)  # type: ignore[attr-defined]
            raise ValueError("actions must be given for a continuous-action basis, got None")
        return self.basis_(states, actions) @ self.weights_

    def policy(self) -> GreedyPolicy:
        """The learned greedy policy as a :class:`~cvxlspi.policies.GreedyPolicy` (usable with envs)."""
        self._check_fitted()
        return GreedyPolicy(self.basis_, self.weights_, actions=self.actions_, method=self.greedy)

    def evaluate(self, env, n_episodes: int = 10, seed: int | None = None, **kwargs):
        """Roll out the learned policy (:meth:`cvxlspi.policies.Policy.evaluate`)."""
        return self.policy().evaluate(env, n_episodes=n_episodes, seed=seed, **kwargs)

    # ------------------------------------------------------------------ persistence (JSON, no pickle)
    def to_dict(self) -> dict:
        """JSON-able description: parameters, fitted basis, weights and history (:mod:`cvxlspi.persistence`)."""
        return _io.model_to_dict(self)

    def save(self, path) -> None:
        """Write :meth:`to_dict` as strict JSON to ``path`` (non-finite floats as "nan"/"inf"/"-inf")."""
        text = json.dumps(self.to_dict(), indent=1, allow_nan=False)
        with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:  # no half-written model
            fh.write(text)

    @classmethod
    def from_dict(cls, d: dict) -> LSPI:
        """Rebuild a model from :meth:`to_dict`, every field validated (:func:`cvxlspi.persistence.model_from_dict`).

        The solver is saved by name and only the name's form is checked, so that a model fitted
        with a custom Solver loads and predicts where that name is not registered.
        """
        return _io.model_from_dict(cls, d)

    @classmethod
    def load(cls, path) -> LSPI:
        """Read a model written by :meth:`save` (JSON; never pickle)."""
        return cls.from_dict(_io.read_json(path))


def _greedy_step(basis, actions, method) -> GreedyStep:
    """The greedy step of a loaded model: its saved candidates, or the named grid ("thesis")."""
    if isinstance(actions, str):
        actions = greedy_candidates(actions, basis, None, method)
    return GreedyStep(basis, actions=actions, method=method)


def _gain(step: GreedyStep, w):
    """K of the closed-form greedy step; None for other steps or where it is undefined."""
    if step.method != "closed-form":
        return None
    try:
        return step.gain(w)
    except ValueError:  # GreedyStepUndefined, or non-finite weights of a loaded model
        return None


class _Runner:
    """One policy iteration on the prepared data with a λ rule: ``run(lam_at) -> Run`` (what a λ selector calls).

    A plain object, so that ``n_jobs`` can send it to worker processes; the callback stays here
    (a run there records its iterations, and the selector hands them to :attr:`notify`).
    """

    def __init__(self, data, step, policy0, notify, settings: dict):
        self.data, self.step, self.policy0, self.notify, self.settings = data, step, policy0, notify, settings

    def __call__(self, lam_at, callback=None) -> Run:
        return policy_iteration(self.data, self.step, lam_at=lam_at, policy0=self.policy0(),
                                callback=self.notify if callback is None else callback, **self.settings)

    def __getstate__(self):
        return {**self.__dict__, "notify": None}  # the callback is not sent to a worker process


def _n_jobs(n_jobs) -> int:
    """``n_jobs`` as a count of parallel runs (-1: the machine's cores)."""
    if n_jobs == -1:
        return max(1, os.cpu_count() or 1)
    return n_jobs


def _bounding_batch(summary: dict, discrete: bool) -> BatchArrays:
    """A few rows that span the batch: the column-wise min and max of states (with next states) and actions.

    What the bases read from data when they are fitted (Laplace's max |x|, Fourier's box,
    ActionBlocks' set of actions), so a basis fitted on them equals one fitted on the batch.
    """
    seen = summary["seen"]
    k = max(2, 0 if seen is None else seen.size)
    S = np.vstack([summary["lo"]] + [summary["hi"]] * (k - 1))
    if discrete:
        A = np.resize(seen, k).astype(np.int64)
    else:
        A = np.vstack([summary["a_lo"]] + [summary["a_hi"]] * (k - 1))
    flags = np.zeros(k, dtype=bool)
    return BatchArrays(S, A, np.zeros(k), S, flags, flags, None, discrete)


def _prepare_shards(self, shards: ShardedTransitions, gamma, selector):
    """:func:`_prepare` for a batch on disk: one pass over the shards for the basis' ranges, then the parts."""
    what = [w for w, yes in (("lam='auto'", isinstance(selector, _lam.ModelReturnLambda)),
                             (f"select={self.select!r}", self.select in ("model-return", "joint"))) if yes]
    if what:
        raise ValueError(f"{what[0]} scores policies in a model of the whole batch, which needs it in memory, got a "
                         "ShardedTransitions; pass a number as lam (and select='last' or 'average')")
    if self.chunk_size is None:
        raise ValueError("chunk_size must be 'auto' or an int for a ShardedTransitions (the batch is read chunk by "
                         "chunk), got None")
    if self.evaluation == "brm-double" and "next_states2" not in shards.optional_fields:
        raise ValueError("evaluation='brm-double' needs next_states2 in every shard, got shards without it")
    summary = batch_summary(Parts(shards, 1, self.scheduler))
    bounds = _bounding_batch(summary, shards.discrete)
    check_basis_matches(self.basis, bounds)
    basis_ = copy.deepcopy(self.basis)
    try:
        basis_.fit(bounds.states, bounds.actions)
    except ValueError as exc:
        raise ValueError(f"basis does not fit the transitions: {exc}") from None
    self._clear_fitted()
    self.basis_ = basis_
    self.n_features_ = basis_.n_features
    self.chunk_size_ = (self.chunk_size if not isinstance(self.chunk_size, str)
                        else max(1, int(CHUNK_BYTES // (8 * IN_MEMORY_ARRAYS * basis_.n_features))))
    data = EvaluationData(shards, basis_, gamma, terminal=self.terminal, scale=self.scale, check_input=False,
                          chunk_size=self.chunk_size_, scheduler=self.scheduler)
    data._summary = summary
    actions = greedy_candidates(self.actions, basis_, bounds.actions, self.greedy)
    return data, GreedyStep(basis_, actions=actions, method=self.greedy)


def _prepare(self, transitions, gamma, selector=None):
    """Validate the batch once and fit the LSPI ``self``'s basis copy; return the evaluation data and the greedy step."""
    if isinstance(transitions, ShardedTransitions):
        return _prepare_shards(self, transitions, gamma, selector)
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
    self.chunk_size_ = _chunk_size(self, batch.n, basis_.n_features)
    data = EvaluationData(batch, basis_, gamma, terminal=self.terminal, scale=self.scale, check_input=False,
                          chunk_size=self.chunk_size_, scheduler=self.scheduler if self.chunk_size_ else None)
    actions = greedy_candidates(self.actions, basis_, batch.actions, self.greedy)
    return data, GreedyStep(basis_, actions=actions, method=self.greedy)


def _initial_policy(p0, batch: BatchArrays, n_actions, seed):
    """π0 as a callable states -> actions (a fresh RandomPolicy, for both next-state sets)."""
    if p0 is None:
        if batch.discrete:
            return lambda S: np.zeros(S.shape[0], dtype=np.int64)
        return lambda S: np.zeros((S.shape[0], batch.action_dim))
    if isinstance(p0, str):  # "random"
        if batch.discrete:
            return RandomPolicy(n_actions, seed=seed)
        return RandomPolicy(action_dim=batch.action_dim, seed=seed)
    return lambda S: np.asarray(p0(S))


def _check_params(self, resolve_solver: bool = True):
    """Check every parameter of the LSPI ``self``; return ``(gamma, regularizer, selector, impl, opts)``.

    With ``resolve_solver=False`` (loading a saved model) the solver is only checked for
    its form and ``impl`` is None: a model fitted with a custom solver loads and predicts
    where that name is not registered; :meth:`fit` resolves it.
    """
    if not isinstance(self.basis, Basis) and not (callable(self.basis) and hasattr(self.basis, "fit")):
        raise TypeError(f"basis must be a cvxlspi.bases.Basis, got {type(self.basis).__name__}")
    gamma = check_gamma(self.gamma)
    check_choice(self.evaluation, "evaluation", EVALUATIONS)
    selector = _lam.lam_selector(self.lam, self.regularizer, evaluation=self.evaluation, n_folds=self.cv,
                                 chunk_size=_explicit_chunks(self.chunk_size))
    regularizer = self.regularizer
    for value, name, choices in [(self.select, "select", _ms.SELECT), (self.terminal, "terminal", TERMINALS),
                                 (self.scale, "scale", SCALES), (self.psd, "psd", PSD_MODES),
                                 (self.on_cycle, "on_cycle", ON_CYCLE), (self.greedy, "greedy", GREEDY_METHODS)]:
        check_choice(value, name, choices)
    if self.select == "best-residual" and _explicit_chunks(self.chunk_size) is not None:
        raise ValueError("select='best-residual' needs the in-memory features, got chunk_size="
                         f"{self.chunk_size}; use select='last' or 'average'")
    check_int(self.max_iter, "max_iter", minimum=1)
    check_real(self.tol, "tol", low=0.0)
    if self.weight_tol is not None:
        check_real(self.weight_tol, "weight_tol", low=0.0)
    if not (self.chunk_size is None or isinstance(self.chunk_size, str) and self.chunk_size == "auto"):
        check_int(self.chunk_size, "chunk_size", minimum=1)
    if self.memory_limit is not None:
        check_real(self.memory_limit, "memory_limit", low=0.0, low_open=True)
    check_scheduler(self.scheduler)
    if self.scheduler is not None and self.chunk_size is None:
        raise ValueError(f"scheduler={self.scheduler!r:.60} needs the chunked route (its workers compute the chunks' "
                         "statistics), got chunk_size=None; use chunk_size='auto' or an int")
    if isinstance(self.n_jobs, (bool, np.bool_)) or not isinstance(self.n_jobs, (int, np.integer)) or \
            not (self.n_jobs >= 1 or self.n_jobs == -1):
        raise (TypeError if not isinstance(self.n_jobs, (int, np.integer)) or isinstance(self.n_jobs, (bool, np.bool_))
               else ValueError)(f"n_jobs must be an int >= 1 or -1 (one per core), got "
                                f"{type(self.n_jobs).__name__} {self.n_jobs!r}")
    if self.callback is not None and not callable(self.callback):
        raise TypeError(f"callback must be a callable record -> None or None, got {type(self.callback).__name__}")
    if not isinstance(self.verbose, (bool, np.bool_)):
        raise TypeError(f"verbose must be a bool, got {type(self.verbose).__name__} {self.verbose!r}")
    opts = {} if self.solver_options is None else self.solver_options
    if not isinstance(opts, dict) or not all(isinstance(k, str) for k in opts):
        raise TypeError(f"solver_options must be a dict of option names (str) to values, or None, got {opts!r:.80}")
    check_seed(self.seed)
    p0 = self.policy0
    if not (p0 is None or (isinstance(p0, str) and p0 == "random") or callable(p0)):
        raise ValueError(f"policy0 must be None, 'random', a Policy or a callable states -> actions, got {p0!r}")
    if isinstance(self.actions, str) and self.actions != THESIS_GRID:
        raise ValueError(f"actions must be None, {THESIS_GRID!r} or an array of candidate actions, got {self.actions!r}")
    solver = default_solver(regularizer) if isinstance(self.solver, str) and self.solver == "auto" else self.solver
    if not resolve_solver:
        if isinstance(solver, str):
            if not solver.strip():
                raise ValueError(f"solver must be a non-empty solver name, got {solver!r}")
        elif not (hasattr(solver, "solve") and hasattr(solver, "supports")):
            raise TypeError(f"solver must be a registered name (str) or a Solver instance, "
                            f"got {type(solver).__name__}")
        return gamma, regularizer, selector, None, opts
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
    return gamma, regularizer, selector, impl, opts


def _explicit_chunks(chunk_size):
    """``chunk_size`` as known before the batch is ("auto" may still mean in memory)."""
    return None if isinstance(chunk_size, str) else chunk_size


def _chunk_size(self, n: int, p: int) -> int | None:
    """The rows per chunk of the LSPI ``self`` on ``n`` transitions and ``p`` features (None: in memory)."""
    if not isinstance(self.chunk_size, str):
        return self.chunk_size
    limit = self.memory_limit if self.memory_limit is not None else MEMORY_SHARE * (memory_bytes() or float("inf"))
    need = 8.0 * IN_MEMORY_ARRAYS * n * p
    budget = max(1, min(n, int(CHUNK_BYTES // (8 * IN_MEMORY_ARRAYS * p))))
    if self.scheduler is None and need <= limit:
        return None
    cv = (isinstance(self.lam, str) and self.lam == "cv") or (not isinstance(self.lam, str) and np.ndim(self.lam) == 1)
    needs = [what for what, yes in (("lam='cv'", cv), ("select='best-residual'", self.select == "best-residual")) if yes]
    if needs and self.scheduler is not None:
        raise ValueError(f"{needs[0]} needs the in-memory features, but scheduler={self.scheduler!r:.60} takes the "
                         "chunked route; choose another λ or iterate selection, or scheduler=None")
    if needs:
        raise ValueError(f"{needs[0]} needs the in-memory features, about {need / 2**30:.3g} GiB for {n} transitions x "
                         f"{p} features, more than memory_limit={limit / 2**30:.3g} GiB; raise memory_limit or choose "
                         "another λ or iterate selection")
    if self.scheduler is not None:  # the scheduler's workers need parts to work on
        return min(budget, -(-n // SCHEDULER_PARTS))
    return budget


def _chain(callbacks: list):
    """One callback that calls each of ``callbacks`` in turn (None when there are none)."""
    if not callbacks:
        return None

    def notify(record) -> None:
        for c in callbacks:
            c(record)

    return notify
