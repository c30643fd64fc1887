"""The solver protocol and a convenience base class."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from ._problems import Problem
from ._solution import Solution

__all__ = ["Solver", "BaseSolver"]


@runtime_checkable
class Solver(Protocol):
    """What :func:`solvers.solve` needs from a solver.

    Attributes
    ----------
    name : str
        Registry key, lowercase with hyphens (``"clarabel"``, ``"cd"``, ...).
    """

    name: str

    def supports(self, problem: Problem) -> bool:
        """Whether this solver can solve ``problem`` (usually: by its ``kind``)."""
        ...

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:
        """Solve ``problem``; ``warm_start`` is an initial ``w`` (validated) or None."""
        ...


class BaseSolver:
    """Base class for solvers that support a fixed set of problem kinds.

    Subclasses set ``name`` and ``kinds`` and implement ``solve``.
    """

    name: str = "base"
    kinds: frozenset[str] = frozenset()

    def supports(self, problem: Problem) -> bool:
        return getattr(problem, "kind", None) in self.kinds

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:  # pragma: no cover
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
