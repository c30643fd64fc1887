r"""How :class:`cvxlspi.LSPI` chooses λ: fixed, cross-validated at every step, or by model return.

A λ selector is handed a ``run`` callable, ``run(lam_at) -> Run``, that performs one policy
iteration (:func:`cvxlspi.loop.policy_iteration`) with the λ rule ``lam_at(next_actions)``,
and a :class:`FitContext` with the prepared data. It returns the run it keeps and, for a
search, a :class:`~cvxlspi.model_selection.LambdaSearch` with every score. The estimator and
the search stay apart, as scikit-learn's ``Lasso`` and ``LassoCV`` do:

- :class:`FixedLambda` — one run with one λ;
- :class:`CrossValidatedLambda` — one run, λ cross-validated by episode at every evaluation
  step over a path (:class:`~cvxlspi.model_selection.LambdaCV`);
- :class:`ModelReturnLambda` — one run per λ of a grid; the run whose returned policy earns
  most in a linear model of the batch (:class:`~cvxlspi.model_selection.BatchModel`) is kept.

:func:`lam_selector` turns the forms ``LSPI(lam=...)`` accepts (a number, ``"auto"``,
``"cv"``, a path, None, or a selector) into one of them, with named errors.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import os
import threading
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cvxlspi import model_selection as _ms
from cvxlspi.evaluation import EvaluationData, Evaluator, check_regularizer
from cvxlspi.greedy import GreedyStep, GreedyStepUndefined
from cvxlspi.vocabulary import NEEDS_LAM

__all__ = ["FitContext", "FixedLambda", "CrossValidatedLambda", "ModelReturnLambda", "LamSelector", "lam_selector",
           "best_iterate_by_model_return"]


@dataclass(eq=False)
class FitContext:
    """What a λ selector may read: the prepared data and the fit's settings.

    Attributes
    ----------
    data : EvaluationData
    step : GreedyStep
    evaluation, regularizer, scale, psd : str
    solver : solvers.Solver
    solver_options : dict
    seed : int or None
    policy0 : callable
        ``policy0()`` makes a fresh π0 (a random π0 draws the same actions in every run).
    n_jobs : int
        Runs of a search at the same time (``LSPI(n_jobs=)``).
    scheduler : distributed.Client, str or None
        ``LSPI(scheduler=)``: with one, parallel runs are threads here (their tasks go to the workers).
    joint : bool
        ``LSPI(select="joint")``: a search keeps the (λ, iterate) pair with the best model return.
    """

    data: EvaluationData
    step: GreedyStep
    evaluation: str
    regularizer: str
    scale: str
    psd: str
    solver: object
    solver_options: dict
    seed: int | None
    policy0: Callable
    n_jobs: int = 1
    scheduler: object = None
    joint: bool = False

    @functools.cached_property
    def model(self) -> _ms.BatchModel:
        """The linear model of the batch that scores policies (built once, on first use)."""
        return _ms.BatchModel(self.data, seed=self.seed)

    def model_returns(self, weights) -> np.ndarray:
        """Returns of the greedy policy of ``weights`` in :attr:`model`."""
        return self.model.greedy_returns(self.step, [weights])[0]


@dataclass(frozen=True)
class FixedLambda:
    """One λ for every evaluation step.

    Parameters
    ----------
    lam : float or None
        λ in the scale of the evaluation data; None for "none" and "wsqrt-lasso".
    per_sample : bool, default False
        ``lam`` is per sample (``scale="mean"``) and is converted for ``scale="sum"``
        (:func:`~cvxlspi.model_selection.lam_factor`): how the default ridge λ is given.
    """

    lam: float | None
    per_sample: bool = False

    def to_param(self):
        """The ``LSPI(lam=...)`` value this selector stands for (what a saved model stores)."""
        return None if self.per_sample else self.lam

    def select(self, run: Callable, ctx: FitContext):
        """One run with :attr:`lam`; returns ``(run, None)``."""
        lam = self.lam
        if self.per_sample and lam is not None:
            lam = lam * _ms.lam_factor(ctx.evaluation, ctx.regularizer, ctx.scale, ctx.data.n_samples)
        return run(lambda next_actions: lam), None


@dataclass(frozen=True, eq=False)
class CrossValidatedLambda:
    """λ cross-validated at every evaluation step, by episode.

    Parameters
    ----------
    lams : array_like or None
        The path; None: 20 values from λ_max of each step's system
        (:func:`~cvxlspi.model_selection.lambda_path`).
    n_folds : int, default 5
        Folds, by episode (by transition, with a ``UserWarning``, for a batch without
        episode boundaries).
    """

    lams: np.ndarray | None = None
    n_folds: int = 5

    def to_param(self):
        """The ``LSPI(lam=...)`` value this selector stands for (what a saved model stores)."""
        return "cv" if self.lams is None else np.asarray(self.lams).tolist()

    def select(self, run: Callable, ctx: FitContext):
        """One run, λ chosen per step; the run carries the cross-validations."""
        cv = _ms.LambdaCV(ctx.data, evaluation=ctx.evaluation, regularizer=ctx.regularizer, lams=self.lams,
                          n_folds=self.n_folds, seed=ctx.seed, solver=ctx.solver, solver_options=ctx.solver_options)
        out = run(lambda next_actions: cv(next_actions).lam)
        return dataclasses.replace(out, cv_results=cv.results, cv_split=cv.split), None


@dataclass(frozen=True, eq=False)
class ModelReturnLambda:
    """One run per λ of a grid; keep the run whose policy earns most in the batch model (``lam="auto"``).

    The grid (:func:`~cvxlspi.model_selection.auto_lams`): ridge, 0 and 1e-9…1e-3 per sample,
    a decade apart; lasso and sqrt-lasso, 7 values from λ_max of the first evaluation system
    down to 1e-3·λ_max. Of the runs within one standard error of the best
    (:func:`~cvxlspi.model_selection.choose_lambda`), the one nearest the default ridge λ, or
    the sparsest L1 one, is kept. Only the kept run's warnings are shown.
    """

    def to_param(self):
        """The ``LSPI(lam=...)`` value this selector stands for (what a saved model stores)."""
        return "auto"

    def _grid(self, ctx: FitContext) -> np.ndarray:
        A = b = None
        if ctx.regularizer != "ridge":  # the L1 grid starts at λ_max of the first evaluation system
            n_sets = 2 if ctx.evaluation == "brm-double" else 1
            pi0 = ctx.policy0()
            acts = [ctx.data.check_next_actions(pi0, j, name="policy0") for j in range(1, n_sets + 1)]
            system = Evaluator(ctx.data, ctx.evaluation, psd=ctx.psd).system(acts)
            A, b = system.A, system.b
        return _ms.auto_lams(ctx.regularizer, ctx.evaluation, ctx.scale, ctx.data.n_samples, A, b)

    def select(self, run: Callable, ctx: FitContext):
        """Every λ of the grid (``ctx.n_jobs`` at a time); returns ``(kept run, LambdaSearch)``."""
        lams = self._grid(ctx)
        if ctx.n_jobs == 1 or len(lams) == 1:
            with _warnings_per_thread():
                out = [_candidate(run, ctx, float(lam), score=False) for lam in lams]
        else:
            out = _parallel_candidates(run, ctx, [float(lam) for lam in lams])
        if ctx.joint and any(_scorable(o.run) for o in out):
            return _joint(out, lams, ctx)
        if ctx.n_jobs == 1 or len(lams) == 1:
            out = _scored(out, ctx)  # every run's policy rolled out side by side
        runs = [o.run for o in out]
        scores = [o.score for o in out]
        caught = [o.warnings for o in out]
        last_exc = next((o.error for o in reversed(out) if o.error is not None), None)
        if all(s is None for s in scores):
            if last_exc is not None:
                raise last_exc
            best = len(runs) - 1
            std_errors = np.full(len(runs), np.inf)
        else:
            std_errors = _ms.paired_std_errors(scores)
            best = _ms.choose_lambda(scores, _reference(ctx))
        means = np.array([-np.inf if s is None else float(np.mean(s)) for s in scores])
        for w in caught[best]:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        search = _ms.LambdaSearch(lam=float(lams[best]), lams=lams, scores=means, std_errors=std_errors,
                                  n_iter=np.array([0 if r is None else len(r.history) for r in runs]))
        return runs[best], search


def _reference(ctx: FitContext) -> int:
    """Grid position that statistical ties go to: the default λ of ridge, the sparsest λ of the L1 kinds."""
    return _ms.AUTO_RIDGE_LAMS[::-1].index(_ms.DEFAULT_RIDGE_LAM) if ctx.regularizer == "ridge" else 0


def _joint(out: list, lams, ctx: FitContext):
    """``select="joint"``: of every iterate of every scorable run, the pair with the best model return.

    Every pair is rolled out once, side by side. Pairs within one paired standard error of the
    best are tied; of those the λ nearest the reference position is kept, then its latest
    iterate. The search records each run's last-iterate score, as without ``joint``.
    """
    runs = [o.run for o in out]
    pairs = [(j, k) for j, r in enumerate(runs) if _scorable(r) for k in range(len(r.history))]
    returns = list(ctx.model.greedy_returns(ctx.step, [runs[j].history[k].weights for j, k in pairs]))
    last = {j: returns[i] for i, (j, k) in enumerate(pairs) if k == len(runs[j].history) - 1}
    scores = [last.get(j) for j in range(len(runs))]  # a run's weights are its last iterate's
    means = np.array([float(np.mean(r)) for r in returns])
    se = _ms.paired_std_errors(returns)
    ref = _reference(ctx)
    tied = [i for i in range(len(pairs)) if means.max() - means[i] <= se[i]]
    j, k = pairs[min(tied, key=lambda i: (abs(pairs[i][0] - ref), -pairs[i][1], i))]
    for w in out[j].warnings:
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    kept = dataclasses.replace(runs[j], weights=runs[j].history[k].weights, selected_iteration=k + 1)
    search = _ms.LambdaSearch(lam=float(lams[j]), lams=lams,
                              scores=np.array([-np.inf if s is None else float(np.mean(s)) for s in scores]),
                              std_errors=_ms.paired_std_errors(scores),
                              n_iter=np.array([0 if r is None else len(r.history) for r in runs]))
    return kept, search


@dataclass(frozen=True, eq=False)
class _Candidate:
    """One run of a λ search: the run (None if its greedy step was undefined), its score, its warnings, records."""

    run: object
    score: np.ndarray | None
    warnings: list
    error: Exception | None
    records: list | None


_caught = threading.local()  # the warnings list of the candidate running in this thread


@contextlib.contextmanager
def _warnings_per_thread():
    """Route every warning of a thread running a candidate to that candidate's list (thread-safe capture).

    ``warnings.catch_warnings`` is process-wide, so one is entered here, around all candidates,
    and a warning goes to the list of the thread that issued it (shown as usual otherwise).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            sink = getattr(_caught, "list", None)
            if sink is None:
                shown(message, category, filename, lineno, file, line)
            else:
                sink.append(warnings.WarningMessage(message, category, filename, lineno))

        warnings.showwarning = show
        yield


def _scorable(r) -> bool:
    return r is not None and r.reason != "solver-failure"  # a failed run has no policy to score


def _scored(out: list, ctx: FitContext) -> list:
    """The candidates with the model returns of their runs, rolled out side by side."""
    ok = [i for i, o in enumerate(out) if _scorable(o.run)]
    returns = ctx.model.greedy_returns(ctx.step, [out[i].run.weights for i in ok]) if ok else np.empty((0, 0))
    for i, ret in zip(ok, returns):
        out[i] = dataclasses.replace(out[i], score=ret)
    return out


def _candidate(run: Callable, ctx: FitContext, lam: float, record: bool = False, own_warnings: bool = False,
               score: bool = True):
    """One λ of the search: its run and (``score``) its model return (``record``: the records kept for a
    callback later)."""
    with _warnings_per_thread() if own_warnings else contextlib.nullcontext():
        records: list | None = [] if record else None
        _caught.list, error = [], None
        try:
            r = run(lambda next_actions: lam, **({"callback": records.append} if records is not None else {}))
        except GreedyStepUndefined as exc:
            r, error = None, exc
        caught, _caught.list = _caught.list, None
    returns = ctx.model_returns(r.weights) if score and _scorable(r) else None
    return _Candidate(r, returns, caught, error, records)


#: ``LSPI(n_jobs=...)`` without a scheduler: the joblib backend of the λ candidates, "threading" (BLAS
#: limited to cores // n_jobs threads while they run) or "loky" (processes, one BLAS thread each);
#: docs/bench_pi.json ("lam_candidates") has them measured side by side
N_JOBS_BACKEND = "threading"


def _parallel_candidates(run: Callable, ctx: FitContext, lams: list) -> list:
    """:func:`_candidate` for every λ, ``ctx.n_jobs`` at a time; the records reach the callback in grid order."""
    import joblib
    from threadpoolctl import threadpool_limits

    ctx.model  # noqa: B018 - built once here, shared by the threads or sent to the processes
    notify = getattr(run, "notify", None)
    if ctx.scheduler is not None or N_JOBS_BACKEND == "threading":  # threads (their tasks go to the workers)
        # n_jobs threads of BLAS threads each would oversubscribe the cores
        blas = max(1, (os.cpu_count() or 1) // ctx.n_jobs)
        with _warnings_per_thread(), threadpool_limits(limits=blas, user_api="blas"):
            out = joblib.Parallel(n_jobs=ctx.n_jobs, backend="threading")(
                joblib.delayed(_candidate)(run, ctx, lam, True, score=not ctx.joint) for lam in lams)
    else:
        out = joblib.Parallel(n_jobs=ctx.n_jobs, backend=N_JOBS_BACKEND)(
            joblib.delayed(_candidate)(run, ctx, lam, True, True, score=not ctx.joint) for lam in lams)
    if notify is not None:
        for o in out:
            for rec in o.records:
                notify(rec)
    return out


def best_iterate_by_model_return(run, ctx: FitContext):
    """``select="model-return"``: ``run`` with the iterate whose policy earns most in the batch model.

    Parameters
    ----------
    run : cvxlspi.loop.Run
        A run that did not converge.
    ctx : FitContext
        Its fit (the batch model is shared with ``lam="auto"``).

    Returns
    -------
    cvxlspi.loop.Run
        The same run with :attr:`~cvxlspi.loop.Run.weights` and ``selected_iteration`` replaced.
    """
    returns = list(ctx.model.greedy_returns(ctx.step, [r.weights for r in run.history]))
    w, it, _ = _ms.select_iterate("model-return", [r.weights for r in run.history], [], run.reason,
                                  run.history[-1].cycle, returns)
    return dataclasses.replace(run, weights=w, selected_iteration=it)


_SELECTORS = (FixedLambda, CrossValidatedLambda, ModelReturnLambda)
#: what ``LSPI(lam=...)`` accepts as a selector
LamSelector = FixedLambda | CrossValidatedLambda | ModelReturnLambda


def lam_selector(lam, regularizer: str, *, evaluation: str, n_folds: int = 5, chunk_size=None):
    """The λ selector of ``LSPI(lam=lam, regularizer=regularizer)``, validated.

    Parameters
    ----------
    lam : float, "auto", "cv", array_like, None or a selector
        ``"auto"``: :class:`ModelReturnLambda` (nothing to choose for "none" and
        "wsqrt-lasso": a :class:`FixedLambda` of None). ``"cv"`` or a path:
        :class:`CrossValidatedLambda`. A number: :class:`FixedLambda`. None: the default
        ridge λ per sample (:data:`~cvxlspi.model_selection.DEFAULT_RIDGE_LAM`) for ridge,
        cross-validated for lasso and sqrt-lasso, nothing for the others.
    regularizer : str
        The regularizer (checked here).
    evaluation : str
        The evaluation rule (cross-validation supports "lstdq" and "brm").
    n_folds : int, default 5
        Folds of a cross-validated λ.
    chunk_size : int or None
        Cross-validation needs the in-memory features.

    Returns
    -------
    FixedLambda or CrossValidatedLambda or ModelReturnLambda

    Raises
    ------
    TypeError, ValueError
        A λ of the wrong type or value for the regularizer, named.
    """
    _ms.check_n_folds(n_folds)
    if isinstance(lam, _SELECTORS):
        if isinstance(lam, FixedLambda):
            check_regularizer(regularizer, lam.lam)
        elif regularizer not in NEEDS_LAM:
            raise ValueError(f"lam={type(lam).__name__}(...) needs a regularizer with a λ, one of "
                             f"{list(NEEDS_LAM)}, got regularizer={regularizer!r}")
        if isinstance(lam, CrossValidatedLambda):
            _ms.check_cv(regularizer, lam.lams, evaluation, lam.n_folds, chunk_size)
        return lam
    if isinstance(lam, str) and lam == "auto":
        wants = _ms.wants_auto(regularizer, "auto")
        check_regularizer(regularizer, 1.0 if wants else None)
        return ModelReturnLambda() if wants else FixedLambda(None)
    if _ms.wants_cv(regularizer, lam):
        return CrossValidatedLambda(_ms.check_cv(regularizer, lam, evaluation, n_folds, chunk_size), n_folds)
    if lam is None and regularizer == "ridge":
        return FixedLambda(_ms.DEFAULT_RIDGE_LAM, per_sample=True)
    return FixedLambda(check_regularizer(regularizer, lam)[1])
