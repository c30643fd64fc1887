"""solvers: convex regression problems on (A, b) and swap-in solvers proven equal.

This package knows nothing of reinforcement learning. It splits *what is minimized*
(problem types), *how* (solvers found by name in a registry) and *how well* (one
optimality certificate computed the same way for every solver).

Examples
--------
>>> import numpy as np, solvers
>>> rng = np.random.default_rng(0)
>>> A, b = rng.standard_normal((50, 5)), rng.standard_normal(50)
>>> p = solvers.WeightedSqrtLasso(A, b)
>>> ref = solvers.solve(p, solver="clarabel")
>>> fast = solvers.solve(p, solver="cd")
>>> abs(fast.objective - ref.objective) <= 1e-8 * ref.objective
True
"""

from ._base import DEFAULT_TOL, BaseSolver, Solver
from ._certificate import certificate, certificate_scale, dual_point
from ._exceptions import ConvergenceWarning, SolverError
from ._model import KINDS, Kind, L1Penalty, Loss, NoPenalty, NormLoss, Penalty, RidgePenalty, SquaredLoss
from ._problems import (Gram, Lasso, LeastSquares, Precomputed, Problem, Ridge, SqrtLasso, WeightedSqrtLasso, precompute,
                        spice_weights)
from ._registry import available_solvers, get_solver, register_solver, solve
from ._solution import Solution, Status
from .path import solve_path

__version__ = "0.1.0"

__all__ = [
    "KINDS",
    "Kind",
    "L1Penalty",
    "Loss",
    "NoPenalty",
    "NormLoss",
    "Penalty",
    "RidgePenalty",
    "SquaredLoss",
    "BaseSolver",
    "ConvergenceWarning",
    "DEFAULT_TOL",
    "Gram",
    "Lasso",
    "LeastSquares",
    "Precomputed",
    "Problem",
    "Ridge",
    "Solution",
    "Solver",
    "SolverError",
    "SqrtLasso",
    "Status",
    "WeightedSqrtLasso",
    "available_solvers",
    "certificate",
    "certificate_scale",
    "dual_point",
    "get_solver",
    "precompute",
    "register_solver",
    "solve",
    "solve_path",
    "spice_weights",
]
