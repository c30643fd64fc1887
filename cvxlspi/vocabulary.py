"""The names cvxlspi accepts, defined once: regularizers, evaluation rules and option values.

Every module of the RL side imports its choices from here, so a name is spelled in one
place. Problem kinds are the solver side's: each regularizer maps to a problem class of
:mod:`solvers`, whose ``kind`` attribute is the kind a solver declares it supports.
"""

from __future__ import annotations

import solvers

__all__ = [
    "EVALUATIONS",
    "REGULARIZERS",
    "NEEDS_LAM",
    "TERMINALS",
    "SCALES",
    "PSD_MODES",
    "GREEDY_METHODS",
    "ON_CYCLE",
    "STOP_REASONS",
    "SELECT",
    "SCHEDULER_TIMEOUT",
    "problem_class",
    "problem_kind",
    "default_solver",
]

#: policy-evaluation rules: LSTD-Q fixed point, Bellman residual, double-sampled Bellman residual
EVALUATIONS = ("lstdq", "brm", "brm-double")
_Kind = solvers.Kind
#: solver-side problem kind of each regularizer (the kinds are the solvers' vocabulary)
_KIND_OF = {"none": _Kind.LEAST_SQUARES, **{str(k): k for k in _Kind if k is not _Kind.LEAST_SQUARES}}
#: penalties of the evaluation problem: "none", then the penalised kinds of :data:`solvers.KINDS`
REGULARIZERS = tuple(_KIND_OF)
#: the regularizers with a scalar hyper-parameter ``lam``
NEEDS_LAM = tuple(str(k) for k in (_Kind.RIDGE, _Kind.LASSO, _Kind.SQRT_LASSO))
#: handling of terminated transitions
TERMINALS = ("zero", "bootstrap")
#: per-sample means or the thesis' sums
SCALES = ("mean", "sum")
#: handling of an indefinite double-sampled Gram matrix
PSD_MODES = ("clip", "raise")
#: routes of the greedy step (:mod:`cvxlspi.greedy`)
GREEDY_METHODS = ("auto", "discrete", "grid", "closed-form", "naive")
#: what policy iteration does when the greedy policy repeats an earlier one
ON_CYCLE = ("stop", "continue")
#: the iterate policy iteration returns when it does not converge (``LSPI(select=...)``);
#: "auto" is "model-return" for a batch in memory, "last" for shards on disk
SELECT = ("auto", "last", "average", "best-residual", "model-return", "joint")
#: seconds a dask scheduler address has to answer before it counts as unreachable
SCHEDULER_TIMEOUT = 10.0
#: why policy iteration stopped
STOP_REASONS = ("policy-stable", "weights-stable", "cycle", "max_iter", "solver-failure")

_PROBLEM_CLASS = {r: next(c for c in (solvers.LeastSquares, solvers.Ridge, solvers.Lasso, solvers.SqrtLasso,
                                       solvers.WeightedSqrtLasso) if c.kind == k) for r, k in _KIND_OF.items()}
# the solvers with a closed form (squared loss, smooth penalty) or a certified coordinate descent (L1)
_DEFAULT_SOLVER = {r: "closed-form" if k in (_Kind.LEAST_SQUARES, _Kind.RIDGE) else "cd" for r, k in _KIND_OF.items()}


def problem_class(regularizer: str) -> type:
    """The :mod:`solvers` problem class of ``regularizer`` (a name of :data:`REGULARIZERS`)."""
    return _PROBLEM_CLASS[regularizer]


def problem_kind(regularizer: str) -> str:
    """The solver-side problem kind of ``regularizer`` (e.g. ``"none"`` → ``"least-squares"``)."""
    return str(_KIND_OF[regularizer])


def default_solver(regularizer: str) -> str:
    """The solver ``solver="auto"`` picks: ``"closed-form"`` for none/ridge, ``"cd"`` for the L1 kinds."""
    return _DEFAULT_SOLVER[regularizer]
