"""The solver protocol and a convenience base class."""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

from ._problems import Problem
from ._solution import Solution

__all__ = ["Solver", "BaseSolver", "DEFAULT_TOL"]

#: Tolerance assumed for a solver that declares none (see :class:`Solver`).
DEFAULT_TOL = 1e-8


@runtime_checkable
class Solver(Protocol):
    """What :func:`solvers.solve` needs from a solver.

    Attributes
    ----------
    name : str
        Registry key, lowercase with hyphens (``"clarabel"``, ``"cd"``, ...).

    Notes
    -----
    **Declared tolerance.** A solver declares the accuracy it promises as a relative
    tolerance ``tol`` on the certificate: ``certificate(w) ≤ tol · S`` with ``S`` from
    :func:`solvers.certificate_scale` (for duality gaps ``S = max(objective(w), 1e-300)``,
    so ``optimal`` then implies ``f(w) − f* ≤ tol · f(w)``). It is read, in this order,
    from ``Solution.info["tol"]`` (set by the solver when the tolerance depends on the
    options of the call), from a ``tol`` attribute of the solver, else
    :data:`DEFAULT_TOL`. :func:`solvers.solve` keeps an ``optimal`` status only when the
    certificate it recomputes holds at that tolerance; ``tol`` is optional in the protocol.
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

    Subclasses set ``name`` and ``kinds`` and implement ``solve``; they may override
    ``tol`` (the declared tolerance, see :class:`Solver`) or set ``info["tol"]`` per solve.
    """

    name: str = "base"
    kinds: frozenset[str] = frozenset()
    tol: float = DEFAULT_TOL

    def supports(self, problem: Problem) -> bool:
        """Whether ``problem.kind`` is one of this solver's ``kinds``.

        Parameters
        ----------
        problem : Problem
            The problem to solve.

        Returns
        -------
        bool
            True if this solver can solve ``problem``.
        """
        return getattr(problem, "kind", None) in self.kinds

    def solve(self, problem: Problem, *, warm_start=None, **options: Any) -> Solution:  # pragma: no cover
        """Solve ``problem`` (implemented by subclasses).

        Parameters
        ----------
        problem : Problem
            A problem whose kind is in ``kinds``.
        warm_start : ndarray of shape (p,), optional
            An initial ``w`` (already validated by :func:`solvers.solve`), or None.
        **options
            Solver-specific options.

        Returns
        -------
        Solution
            The solution with the solver's own status and certificate.
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"
