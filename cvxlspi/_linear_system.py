"""The pair (A, b) of one policy-evaluation step and the ``solvers`` problem on it (:mod:`cvxlspi.evaluation`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import solvers

from cvxlspi._validation import check_choice, check_real
from cvxlspi.vocabulary import NEEDS_LAM, REGULARIZERS, problem_class

__all__ = ["LinearSystem", "check_regularizer", "make_problem", "double_sampled_system", "spice"]


def check_regularizer(regularizer, lam):
    """Validate a (regularizer, lam) pair; return ``(regularizer, lam_as_float_or_None)``.

    ``"ridge"``, ``"lasso"`` and ``"sqrt-lasso"`` need ``lam >= 0``; ``"none"`` and
    ``"wsqrt-lasso"`` (SPICE weights, no hyper-parameter, docs/errata.md item 8) refuse one.

    Parameters
    ----------
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}
        The regularizer.
    lam : float or None
        The penalty level.

    Returns
    -------
    tuple of (str, float or None)
        ``regularizer`` and ``lam`` as a float (None for ``"none"`` and ``"wsqrt-lasso"``).

    Raises
    ------
    ValueError
        An unknown ``regularizer``, a missing, superfluous, negative or non-finite ``lam``.
    TypeError
        A ``lam`` that is not a real number.
    """
    check_choice(regularizer, "regularizer", REGULARIZERS)
    if regularizer in NEEDS_LAM:
        if lam is None:
            raise ValueError(f"lam is required for regularizer={regularizer!r} (a number >= 0), got None")
        return regularizer, check_real(lam, "lam", low=0)
    if lam is not None:
        why = ("it has no hyper-parameter (SPICE weights, docs/errata.md item 8)" if regularizer == "wsqrt-lasso"
               else "it is unregularized")
        raise ValueError(f"lam must be None for regularizer={regularizer!r} ({why}), got {lam!r}")
    return regularizer, None



@dataclass(frozen=True, eq=False)
class LinearSystem:
    r"""The pair ``(A, b)`` of one policy-evaluation step: the problem is a regression on it.

    Attributes
    ----------
    A : ndarray (rows, p)
    b : ndarray (rows,)
    evaluation : str
        ``"lstdq"``, ``"brm"`` or ``"brm-double"``.
    n_samples : int
        N, the number of transitions.
    scale : str
        ``"mean"`` or ``"sum"``.
    spice_weights : ndarray (p,)
        The weights of ``"wsqrt-lasso"`` for this evaluation rule (see module notes).
    n_clipped : int
        ``"brm-double"`` only: eigenvalues of M (and δ) set to 0 by ``psd="clip"``.
    min_eigenvalue : float or None
        ``"brm-double"`` only: the smallest eigenvalue of M before clipping.
    """

    A: np.ndarray
    b: np.ndarray
    evaluation: str
    n_samples: int
    scale: str
    spice_weights: np.ndarray
    n_clipped: int = 0
    min_eigenvalue: float | None = None

    def solve_fixed_point(self) -> np.ndarray:
        """Unregularized solution: ``A⁻¹b`` (LSTD-Q, square A) or least squares."""
        if self.A.shape[0] == self.A.shape[1] and self.evaluation == "lstdq":
            try:
                return np.linalg.solve(self.A, self.b)
            except np.linalg.LinAlgError:
                pass
        return np.linalg.lstsq(self.A, self.b, rcond=None)[0]


def make_problem(system: LinearSystem, regularizer: str = "none", lam=None, *,
                 check_input: bool = True, copy: bool = True) -> solvers.Problem:
    """Wrap a :class:`LinearSystem` into the ``solvers`` problem of the chosen regularizer.

    ``"none"`` → :class:`solvers.LeastSquares`, ``"ridge"`` → :class:`solvers.Ridge`,
    ``"lasso"`` → :class:`solvers.Lasso`, ``"sqrt-lasso"`` → :class:`solvers.SqrtLasso`,
    ``"wsqrt-lasso"`` → :class:`solvers.WeightedSqrtLasso` with ``system.spice_weights``.
    ``check_input=False`` skips the validation of ``(regularizer, lam)`` (for an inner loop
    that validated them once).

    Parameters
    ----------
    system : LinearSystem
        The pair ``(A, b)`` (and its SPICE weights).
    regularizer : {"none", "ridge", "lasso", "sqrt-lasso", "wsqrt-lasso"}, default "none"
        The regularizer.
    lam : float, optional
        Required for ridge/lasso/sqrt-lasso; must be None otherwise.
    check_input : bool, default True
        Validate ``(regularizer, lam)`` with :func:`check_regularizer`.
    copy : bool, default True
        False: the problem uses ``system.A`` and ``system.b`` as they are (and makes them
        read-only) instead of copying them; for a caller that built the system for this
        problem alone, as the policy-iteration loop does.

    Returns
    -------
    solvers.Problem
        The problem on ``(system.A, system.b)``.
    """
    if check_input:
        regularizer, lam = check_regularizer(regularizer, lam)
    cls = problem_class(regularizer)
    if regularizer == "wsqrt-lasso":
        return cls(system.A, system.b, weights=system.spice_weights, copy=copy)
    if regularizer == "none":
        return cls(system.A, system.b, copy=copy)
    return cls(system.A, system.b, lam=lam, copy=copy)


def spice(A, rows) -> np.ndarray:
    return np.linalg.norm(A, axis=0) / np.sqrt(rows)



def double_sampled_system(M, m, kappa, N, scale, psd) -> LinearSystem:
    r"""The exact factor :math:`(A, b)` of :math:`w^\top Mw - 2m^\top w + \kappa` (module notes)."""
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    thr = max(float(np.abs(lam).max()), 1e-300) * M.shape[0] * np.finfo(float).eps * 10
    n_clipped = 0
    min_eig = float(lam.min())
    if min_eig < -thr:
        n_neg = int(np.sum(lam < -thr))
        if psd == "raise":
            raise ValueError(
                f"the double-sampled Gram matrix M is indefinite ({n_neg} negative eigenvalues, smallest "
                f"{min_eig:.3g}, largest {lam.max():.3g}); use more samples, a regularizer, evaluation='lstdq', "
                "or psd='clip'"
            )
        n_clipped += n_neg
    pos = lam > thr
    lam_p = np.where(pos, lam, 0.0)
    Vm = V.T @ m
    z = np.zeros_like(Vm)
    z[pos] = Vm[pos] / np.sqrt(lam_p[pos])
    delta = kappa - float(z @ z)
    if delta < 0:
        n_clipped += 1
        delta = 0.0
    A = np.vstack([np.sqrt(lam_p)[:, None] * V.T, np.zeros((1, V.shape[0]))])
    b = np.concatenate([z, [np.sqrt(delta)]])
    # SPICE analogue: ||a_i|| = sqrt(M_ii) (clipped), divided by sqrt(N) as for "brm"
    return LinearSystem(A, b, "brm-double", N, scale, spice(A, N), n_clipped, min_eig)
