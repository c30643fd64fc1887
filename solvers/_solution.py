"""The result of a solve: a frozen value object, never a bare tuple."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class Status(str, enum.Enum):
    """One status vocabulary for every solver (each backend maps its own onto it).

    ``optimal``
        The solver's tolerance was met.
    ``optimal_inaccurate``
        The solver stopped at a point it believes close to optimal, but its tolerance
        was not certified (for example a reduced-accuracy backend status).
    ``max_iter``
        The iteration budget ran out; ``w`` is the best iterate found.
    ``error``
        No usable point (only reported when no exception is raised, e.g. by wrappers).
    """

    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    MAX_ITER = "max_iter"
    ERROR = "error"

    def __str__(self) -> str:  # print as the plain word
        return self.value


@dataclass(frozen=True, eq=False)
class Solution:
    """Solution of one regression problem.

    Attributes
    ----------
    w : ndarray of shape (p,)
        The minimizer found.
    objective : float
        ``problem.objective(w)``, evaluated by the problem itself (not by the backend).
    status : Status
        See :class:`Status`.
    solver : str
        Registry name of the solver that produced ``w``.
    iterations : int
        Iterations (CD sweeps, interior-point or ADMM iterations) used.
    gap : float
        Optimality certificate computed by :func:`solvers.certificate` — the same
        formula for every solver: an absolute duality gap for the L1 and ridge kinds,
        the excess objective ``P(w) − P*`` (from the residual's part in the range of
        ``A``, :func:`solvers._certificate.excess_objective`) for plain least squares.
        ``info["tol"]`` and ``info["certificate_scale"]`` give the status rule it was judged by (see :func:`solvers.solve`).
    solve_time : float
        Wall time of the solve in seconds (backend set-up included).
    raw_status : str or None
        The backend's own status, unchanged.
    info : dict
        Solver-specific extras (e.g. which fallback ran).
    """

    w: np.ndarray
    objective: float
    status: Status
    solver: str
    iterations: int
    gap: float
    solve_time: float
    raw_status: str | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """True when the status is ``optimal`` or ``optimal_inaccurate``."""
        return self.status in (Status.OPTIMAL, Status.OPTIMAL_INACCURATE)

    def __repr__(self) -> str:
        return (
            f"Solution(solver={self.solver!r}, status={self.status.value!r}, objective={self.objective:.10g}, "
            f"gap={self.gap:.3g}, iterations={self.iterations}, solve_time={self.solve_time:.3g}s, p={self.w.size})"
        )
