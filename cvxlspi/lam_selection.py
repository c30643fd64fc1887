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

import dataclasses
import functools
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

    @functools.cached_property
    def model(self) -> _ms.BatchModel:
        """The linear model of the batch that scores policies (built once, on first use)."""
        return _ms.BatchModel(self.data, seed=self.seed)

    def model_returns(self, weights) -> np.ndarray:
        """Returns of the greedy policy of ``weights`` in :attr:`model`."""
        return self.model.returns(lambda S: self.step(weights, S))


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
        """Every λ of the grid; returns ``(kept run, LambdaSearch)``."""
        lams = self._grid(ctx)
        runs, scores, caught, last_exc = [], [], [], None
        for lam in lams:
            with warnings.catch_warnings(record=True) as rec:  # only the chosen run's warnings are shown
                warnings.simplefilter("always")
                try:
                    r = run(lambda next_actions, lam=float(lam): lam)
                except GreedyStepUndefined as exc:
                    r, last_exc = None, exc
            caught.append(rec)
            runs.append(r)
            ok = r is not None and r.reason != "solver-failure"  # a failed run has no policy to score
            scores.append(ctx.model_returns(r.weights) if ok else None)
        if all(s is None for s in scores):
            if last_exc is not None:
                raise last_exc
            best = len(runs) - 1
            std_errors = np.full(len(runs), np.inf)
        else:
            std_errors = _ms.paired_std_errors(scores)
            # ties go to the default λ of ridge, to the sparsest λ of the L1 kinds
            ref = _ms.AUTO_RIDGE_LAMS[::-1].index(_ms.DEFAULT_RIDGE_LAM) if ctx.regularizer == "ridge" else 0
            best = _ms.choose_lambda(scores, ref)
        means = np.array([-np.inf if s is None else float(np.mean(s)) for s in scores])
        for w in caught[best]:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        search = _ms.LambdaSearch(lam=float(lams[best]), lams=lams, scores=means, std_errors=std_errors,
                                  n_iter=np.array([0 if r is None else len(r.history) for r in runs]))
        return runs[best], search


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
    returns = [ctx.model_returns(r.weights) for r in run.history]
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
