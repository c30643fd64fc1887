"""Exact rescaling of problems with extreme magnitudes (used by :func:`solvers.solve`).

A problem whose columns or right-hand side are far from 1 (``maxᵢ‖aᵢ‖`` or ``‖b‖``
outside ``[1e-60, 1e60]``) overflows or underflows in ``AᵀA``, ``‖r‖²`` or the
certificate. :func:`solve` then solves the same problem on

.. math:: A' = A/\\alpha,\\quad b' = b/\\beta,\\qquad w = (\\beta/\\alpha)\\, v,

with ``α``, ``β`` powers of two (so the scaling rounds nothing), the penalty rescaled so
that ``P(w) = β^k P'(v)`` (``k`` the loss's degree), and maps ``w``, the objective, the
certificate and the dual point back. Where the answer itself is not representable in
float64 (an objective, a ``w`` or a ``λ`` that overflows or underflows to 0) it refuses
with a ``ValueError`` that says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._problems import Lasso, LeastSquares, Problem, Ridge, SqrtLasso, WeightedSqrtLasso

__all__ = ["Rescaled", "rescale"]

_LO, _HI = 1e-60, 1e60
_BIG = 1e300  # the largest magnitude accepted for a mapped-back quantity


@dataclass(frozen=True)
class Rescaled:
    problem: Problem  # the well-scaled problem that is actually solved
    alpha: float
    beta: float
    degree: int

    @property
    def c(self) -> float:
        """``w = c·v``."""
        return self.beta / self.alpha

    @property
    def f(self) -> float:
        """``P(w) = f·P'(v)``."""
        return self.beta**self.degree


def column_norms(A: np.ndarray) -> np.ndarray:
    """``‖aᵢ‖₂`` without overflow or underflow (numpy's norm squares the entries)."""
    m = float(np.max(np.abs(A))) if A.size else 0.0
    if m == 0.0:
        return np.zeros(A.shape[1])
    s = _pow2(m)
    return s * np.linalg.norm(A / s, axis=0)


def vector_norm(b: np.ndarray) -> float:
    """``‖b‖₂`` without overflow or underflow."""
    return float(column_norms(b.reshape(-1, 1))[0])


def _pow2(x: float) -> float:
    return float(2.0 ** round(math.log2(x)))


def rescale(problem: Problem) -> Rescaled | None:
    """The exactly rescaled problem, or None when the magnitudes are moderate (or the type is not a built-in)."""
    if type(problem) not in (LeastSquares, Ridge, Lasso, SqrtLasso, WeightedSqrtLasso):
        return None
    # screen without a pass over A: ‖A‖_F² taken at validation bounds the largest column
    # norm a by a² ∈ [‖A‖_F²/p, ‖A‖_F²] wherever it is a normal number (no overflow or underflow)
    f2 = problem.precomputed.sumsq
    with np.errstate(over="ignore", under="ignore"):  # an extreme ‖b‖ is taken exactly below
        bb = float(problem.b @ problem.b)
    nb = math.sqrt(bb) if _LO**2 <= bb <= _HI**2 else vector_norm(problem.b)
    in_range = (nb == 0 or _LO <= nb <= _HI)
    if problem.p * _LO**2 <= f2 <= _HI**2 and in_range:
        return None
    a = float(np.max(column_norms(problem.A)))
    if (a == 0 or _LO <= a <= _HI) and in_range:
        return None
    ea = round(math.log2(a)) if a > 0 else 0
    eb = round(math.log2(nb)) if nb > 0 else 0
    alpha, beta = math.ldexp(1.0, ea), math.ldexp(1.0, eb)
    k = problem.loss.degree
    why = f"max column norm of A {a:.3g}, norm of b {nb:.3g}"
    limit = math.log2(_BIG)
    if abs(eb - ea) > limit:
        raise ValueError(f"the solution's scale ‖b‖/‖A‖ is not representable in float64 ({why}); rescale A or b")
    if abs(k * eb) > limit:
        raise ValueError(
            f"the objective's scale ‖b‖^{k} is not representable in float64 ({why}); rescale b"
        )
    A, b = problem.A / alpha, problem.b / beta
    if isinstance(problem, LeastSquares):
        scaled = LeastSquares(A, b)
    elif isinstance(problem, WeightedSqrtLasso):
        wts = problem.weights / alpha
        if np.any((wts == 0) & (problem.weights > 0)):
            raise ValueError(f"weights / ‖A‖ underflow to 0 ({why}); rescale A and b")
        scaled = WeightedSqrtLasso(A, b, weights=wts)
    else:
        # w = c·v with c = β/α: λ|w| = λc|v| and ρw² = ρc²v², both divided by β^k
        e = (1 if problem.l1 else 2) * (eb - ea) - k * eb
        try:
            lam = math.ldexp(problem.lam, e)
        except OverflowError:
            lam = math.inf
        if isinstance(problem, Ridge) and not math.isfinite(lam) and in_range:
            # λ dominates AᵀA beyond float64's range: (AᵀA + λI)⁻¹Aᵀb = Aᵀb/λ to full precision,
            # which the problem as stated gives (AᵀA underflows to 0 next to λ)
            return None
        if problem.lam > 0 and (lam == 0 or not math.isfinite(lam)):
            raise ValueError(f"lam={problem.lam:g} becomes {lam:g} at unit scale ({why}); rescale A and b")
        scaled = type(problem)(A, b, lam=lam)
    return Rescaled(scaled, alpha, beta, k)
