"""Exceptions and warnings of the :mod:`solvers` package."""

from __future__ import annotations


class SolverError(RuntimeError):
    """A backend failed to solve a problem.

    Parameters
    ----------
    message : str
        What went wrong, in words.
    solver : str
        Name of the solver that failed (registry key).
    raw_status : str or None
        The backend's own status string, unchanged.
    """

    def __init__(self, message: str, *, solver: str, raw_status: str | None = None):
        super().__init__(f"[{solver}] {message}" + (f" (backend status: {raw_status!r})" if raw_status else ""))
        self.solver = solver
        self.raw_status = raw_status


class ConvergenceWarning(UserWarning):
    """A solver stopped before meeting its tolerance; the best iterate is still returned."""
