r"""The loss × penalty model behind every problem.

A problem on ``(A, b)`` is

.. math:: \min_w \; P(w) = L(b - Aw) + R(w),

with a **loss** ``L`` (:class:`SquaredLoss` ``‖r‖²`` or :class:`NormLoss` ``‖r‖``) and a
**penalty** ``R`` (:class:`NoPenalty`, :class:`RidgePenalty` ``Σρᵢwᵢ²``,
:class:`L1Penalty` ``Σλᵢ|wᵢ|``). Each part owns its value, the pieces a solver needs
(gradient and Hessian of the loss in ``r``; the penalty's smooth part on a sign orthant;
the coordinate-wise weights), its Fenchel conjugate and the scaling of a dual
candidate into its domain. The duality gap is then written once
(:func:`solvers.certificate`), for the dual

.. math:: D(u) = b^\top u - L^*(u) - R^*(A^\top u),

with :math:`L^*(u) = \|u\|^2/4` (squared) or the indicator of ``‖u‖ ≤ 1`` (norm),
:math:`R^*(z) = \sum_i z_i^2/(4\rho_i)` (ridge) or the indicator of ``|zᵢ| ≤ λᵢ`` (L1).

The five public problem classes (:class:`~solvers.LeastSquares`, :class:`~solvers.Ridge`,
:class:`~solvers.Lasso`, :class:`~solvers.SqrtLasso`, :class:`~solvers.WeightedSqrtLasso`)
are named pairs of this model: ``problem.loss`` and ``problem.penalty``.
:data:`KINDS` is the one vocabulary of their kinds.
"""

from __future__ import annotations

import enum
import math

import numpy as np

__all__ = [
    "Kind",
    "KINDS",
    "Loss",
    "SquaredLoss",
    "NormLoss",
    "Penalty",
    "NoPenalty",
    "RidgePenalty",
    "L1Penalty",
]


class Kind(str, enum.Enum):
    """The problem kinds (``problem.kind``); compare with the plain strings or these members."""

    LEAST_SQUARES = "least-squares"
    RIDGE = "ridge"
    LASSO = "lasso"
    SQRT_LASSO = "sqrt-lasso"
    WSQRT_LASSO = "wsqrt-lasso"

    def __str__(self) -> str:
        return self.value


#: The kinds, in a fixed order (plain strings, usable as registry/solver ``kinds``).
KINDS: tuple[str, ...] = tuple(k.value for k in Kind)


# --------------------------------------------------------------------------------------
# losses


class Loss:
    """A loss ``L(r)`` of the residual ``r = b − Aw``."""

    #: ``L(c·r) = |c|^degree · L(r)``.
    degree: int = 0
    name: str = "loss"

    def value(self, r: np.ndarray) -> float:
        """The loss ``L(r)``.

        Parameters
        ----------
        r : ndarray of shape (n,)
            The residual ``b − Aw``.

        Returns
        -------
        float
            ``L(r)``.
        """
        raise NotImplementedError

    def gradient(self, r: np.ndarray) -> np.ndarray:
        """``∇L(r)`` (the gradient in ``w`` is ``−Aᵀ∇L(r)``).

        Parameters
        ----------
        r : ndarray of shape (n,)
            The residual ``b − Aw``.

        Returns
        -------
        ndarray of shape (n,)
            The gradient in ``r``.
        """
        raise NotImplementedError

    def hessian(self, A_S: np.ndarray, G_S: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Hessian in ``w_S`` of ``L(b − A_S w_S)`` (``G_S = A_SᵀA_S``).

        Parameters
        ----------
        A_S : ndarray of shape (n, k)
            The columns of ``A`` on the support ``S``.
        G_S : ndarray of shape (k, k)
            Their Gram matrix ``A_SᵀA_S``.
        r : ndarray of shape (n,)
            The residual at the current point.

        Returns
        -------
        ndarray of shape (k, k)
            The Hessian.
        """
        raise NotImplementedError

    def dual_from_residual(self, r: np.ndarray) -> np.ndarray:
        """The dual candidate ``∇L(r)``-like point built from the residual (before scaling).

        Parameters
        ----------
        r : ndarray of shape (n,)
            The residual ``b − Aw``.

        Returns
        -------
        ndarray of shape (n,)
            The unscaled dual candidate.
        """
        raise NotImplementedError

    def conjugate(self, u: np.ndarray) -> float:
        """``L*(u)`` on its domain.

        Parameters
        ----------
        u : ndarray of shape (n,)
            A point of the domain of ``L*``.

        Returns
        -------
        float
            The conjugate's value.
        """
        raise NotImplementedError

    def dual_scale(self, u: np.ndarray, penalty_ratio: float) -> float:
        """Divisor ``s`` that puts ``u/s`` in the dual domain (``penalty_ratio`` = the penalty's own need).

        Parameters
        ----------
        u : ndarray of shape (n,)
            The dual candidate.
        penalty_ratio : float
            The divisor the penalty alone requires (:meth:`Penalty.dual_ratio` of ``Aᵀu``).

        Returns
        -------
        float
            ``s``, at least ``penalty_ratio``.
        """
        raise NotImplementedError

    def complete_dual(self, v: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Dual point ``v + (part along e)``; ``v`` in range(A_S), ``e = (I − P_S) b`` (see the certificate).

        Parameters
        ----------
        v : ndarray of shape (n,)
            The part of the dual point in the range of ``A_S``.
        e : ndarray of shape (n,)
            The part of ``b`` orthogonal to that range.

        Returns
        -------
        ndarray of shape (n,)
            The completed dual point.
        """
        raise NotImplementedError

    def kkt(self, Atr: np.ndarray, r: np.ndarray, norms: np.ndarray) -> float:
        """``maxᵢ |∂L/∂wᵢ| / ‖aᵢ‖`` from ``Aᵀr``, ``r`` and the column norms (zero columns skipped).

        A stationarity diagnostic: the certificate of the kinds without a duality gap is the
        excess objective (:func:`solvers.certificate`). Dividing by ``‖aᵢ‖`` makes it
        invariant to column scaling (a column scaled by 1e-8 weighs as much as any other).

        Parameters
        ----------
        Atr : ndarray of shape (p,)
            ``Aᵀr``.
        r : ndarray of shape (n,)
            The residual.
        norms : ndarray of shape (p,)
            The column norms ``‖aᵢ‖``.

        Returns
        -------
        float
            The column-normalized KKT residual (0 if every column is zero).
        """
        raise NotImplementedError

    def cvxpy(self, r, epigraph: bool = False):
        """``(expression, constraints)`` of the loss in cvxpy.

        Parameters
        ----------
        r : cvxpy.Expression
            The residual ``b − Aw`` as a cvxpy expression.
        epigraph : bool, default False
            For the norm loss, state ``‖r‖`` as a new variable ``t`` with the constraint
            ``cvxpy.SOC(t, r)``, whose dual gives the loss's dual point (see
            :meth:`Problem.to_cvxpy`); the squared loss ignores it.

        Returns
        -------
        tuple of (cvxpy.Expression, list of cvxpy.Constraint)
            The objective term and its constraints (often empty).
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"

    def __eq__(self, other) -> bool:
        return type(self) is type(other)

    def __hash__(self) -> int:
        return hash(type(self))


class SquaredLoss(Loss):
    r"""``L(r) = ‖r‖²``; :math:`L^*(u) = \|u\|^2/4`, dual candidate ``2r``."""

    degree = 2
    name = "squared"

    def value(self, r):
        """``‖r‖²``."""
        return float(r @ r)

    def gradient(self, r):
        """``∇L(r) = 2r``."""
        return 2.0 * r

    def hessian(self, A_S, G_S, r):
        """``2·G_S`` (constant in ``r``)."""
        return 2.0 * G_S

    def dual_from_residual(self, r):
        """The dual candidate ``2r``."""
        return 2.0 * r

    def conjugate(self, u):
        """``L*(u) = ‖u‖²/4``."""
        return 0.25 * float(u @ u)

    def dual_scale(self, u, penalty_ratio):
        """``max(1, penalty_ratio)``: the dual objective is a concave quadratic, so only shrink ``u``."""
        return max(1.0, penalty_ratio)

    def complete_dual(self, v, e):
        """``v + 2e`` (the candidate ``2r`` completed along ``e``)."""
        return v + 2.0 * e

    def kkt(self, Atr, r, norms):
        """``maxᵢ 2|aᵢᵀr| / ‖aᵢ‖`` over the nonzero columns (0 if none)."""
        pos = norms > 0
        return float(2.0 * np.max(np.abs(Atr[pos]) / norms[pos])) if np.any(pos) else 0.0

    def cvxpy(self, r, epigraph=False):
        """``(cp.sum_squares(r), [])`` (``epigraph`` is not needed for a quadratic)."""
        import cvxpy as cp

        return cp.sum_squares(r), []


class NormLoss(Loss):
    r"""``L(r) = ‖r‖``; :math:`L^*` is the indicator of ``‖u‖ ≤ 1``, dual candidate ``r``."""

    degree = 1
    name = "norm"

    def value(self, r):
        """``‖r‖``."""
        return float(np.linalg.norm(r))

    def gradient(self, r):
        """``∇L(r) = r/‖r‖`` (zero at ``r = 0``)."""
        nr = float(np.linalg.norm(r))
        return r / nr if nr > 0 else np.zeros_like(r)

    def hessian(self, A_S, G_S, r):
        """``(G_S − A_Sᵀu uᵀA_S)/‖r‖`` with ``u = r/‖r‖`` (requires ``r ≠ 0``)."""
        nr = float(np.linalg.norm(r))
        Atu = A_S.T @ r / nr
        return (G_S - np.outer(Atu, Atu)) / nr

    def dual_from_residual(self, r):
        """The dual candidate ``r`` itself."""
        return r

    def conjugate(self, u):
        """``L*(u) = 0`` on its domain ``‖u‖ ≤ 1``."""
        return 0.0

    def dual_scale(self, u, penalty_ratio):
        """``max(‖u‖, penalty_ratio)``: the dual objective ``bᵀu`` is linear, so scale onto the boundary."""
        return max(float(np.linalg.norm(u)), penalty_ratio)

    def complete_dual(self, v, e):
        """``v + t·e`` with ``t = √(1 − ‖v‖²)/‖e‖``, a unit vector as ``v ⟂ e`` (``v`` if ``e = 0``)."""
        ne = float(np.linalg.norm(e))
        return v + (math.sqrt(max(1.0 - float(v @ v), 0.0)) / ne) * e if ne > 0 else v

    def kkt(self, Atr, r, norms):
        """``maxᵢ |aᵢᵀr| / (‖aᵢ‖·‖r‖)`` over the nonzero columns (0 if none or ``r = 0``)."""
        nr = float(np.linalg.norm(r))
        pos = norms > 0
        return float(np.max(np.abs(Atr[pos]) / norms[pos]) / nr) if nr > 0 and np.any(pos) else 0.0

    def cvxpy(self, r, epigraph=False):
        """``(cp.norm2(r), [])``, or ``(t, [SOC(t, r)])`` with a new variable ``t`` if ``epigraph``."""
        import cvxpy as cp

        if epigraph:
            t = cp.Variable(name="t")
            return t, [cp.SOC(t, r)]
        return cp.norm2(r), []


# --------------------------------------------------------------------------------------
# penalties


def _ro(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, dtype=np.float64)
    arr.flags.writeable = False
    return arr


class Penalty:
    """A separable penalty ``R(w) = Σᵢ (λᵢ|wᵢ| + ρᵢwᵢ²)`` of one of three forms.

    Attributes
    ----------
    l1 : ndarray of shape (p,)
        The L1 weights ``λᵢ ≥ 0`` (zeros without an L1 part).
    ridge : ndarray of shape (p,)
        The ridge weights ``ρᵢ ≥ 0`` (zeros without a ridge part).
    """

    def __init__(self, p: int, l1=None, ridge=None):
        self.p = int(p)
        self.l1 = _ro(np.zeros(self.p) if l1 is None else np.broadcast_to(l1, (self.p,)))
        self.ridge = _ro(np.zeros(self.p) if ridge is None else np.broadcast_to(ridge, (self.p,)))

    # -- value and smooth parts ---------------------------------------------------------
    def value(self, w: np.ndarray) -> float:
        """The penalty ``R(w) = Σᵢ (λᵢ|wᵢ| + ρᵢwᵢ²)``.

        Parameters
        ----------
        w : ndarray of shape (p,)
            The coefficients (float64; :meth:`__call__` converts array-likes).

        Returns
        -------
        float
            ``R(w)``.
        """
        return float(self.l1 @ np.abs(w) + self.ridge @ (w * w))

    def __call__(self, w) -> float:
        return self.value(np.asarray(w, dtype=np.float64))

    def orthant(self, S: np.ndarray, sigma: np.ndarray):
        """``(linear, quadratic)`` coefficients of ``R`` on ``w_S`` with ``sign(w_S) = σ``."""
        return self.l1[S] * sigma, self.ridge[S]

    # -- dual ---------------------------------------------------------------------------
    @property
    def has_gap(self) -> bool:
        """True when the dual gives a finite duality gap (some ``λᵢ > 0`` or ``ρᵢ > 0``)."""
        return bool(np.any(self.l1 > 0) or np.any(self.ridge > 0))

    @property
    def fixed_dual(self) -> np.ndarray:
        """Coordinates whose dual constraint is ``aᵢᵀu = 0`` (no penalty at all on them)."""
        return (self.l1 <= 0) & (self.ridge <= 0)

    def dual_ratio(self, z: np.ndarray) -> float:
        """``maxᵢ |zᵢ|/λᵢ`` over the L1 coordinates (0 if none): ``z/ratio`` meets ``|zᵢ| ≤ λᵢ``."""
        pos = self.l1 > 0
        if not np.any(pos):
            return 0.0
        if np.all(pos):
            return float(np.max(np.abs(z) / self.l1))
        return float(np.max(np.abs(z[pos]) / self.l1[pos]))

    def conjugate(self, z: np.ndarray) -> float:
        """``R*(z)`` on its domain (the ridge part ``Σ zᵢ²/(4ρᵢ)``; the L1 part is an indicator)."""
        pos = self.ridge > 0
        if not np.any(pos):
            return 0.0
        return float(np.sum(z[pos] ** 2 / (4.0 * self.ridge[pos])))

    def subgradient_on(self, S: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``∂R(w)_S`` at a point with ``w_S ≠ 0`` (the dual's ``A_Sᵀu`` at the optimum)."""
        return self.l1[S] * np.sign(w[S]) + 2.0 * self.ridge[S] * w[S]

    # -- transforms -----------------------------------------------------------------------
    def transformed(self, d: np.ndarray, beta: float, degree: int) -> Penalty:
        """The penalty in ``v`` for ``w = β·diag(d)·v`` divided by ``β^degree``."""
        l1 = self.l1 * d * beta ** (1 - degree)
        ridge = self.ridge * d * d * beta ** (2 - degree)
        return _make_penalty(self.p, l1, ridge)

    def cvxpy(self, w):
        """The cvxpy expression (or None for no penalty)."""
        import cvxpy as cp

        terms = []
        if np.any(self.l1 > 0):
            terms.append(cp.sum(cp.multiply(self.l1, cp.abs(w))))
        if np.any(self.ridge > 0):
            rho = self.ridge
            terms.append(float(rho[0]) * cp.sum_squares(w) if np.all(rho == rho[0]) else cp.sum(cp.multiply(rho, cp.square(w))))
        if not terms:
            return None
        return terms[0] if len(terms) == 1 else terms[0] + terms[1]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(p={self.p})"


class NoPenalty(Penalty):
    """``R = 0``."""

    def __init__(self, p: int):
        super().__init__(p)


class RidgePenalty(Penalty):
    """``R(w) = Σ ρᵢ wᵢ²`` (``ρ`` a scalar or one weight per coordinate)."""

    def __init__(self, p: int, rho):
        super().__init__(p, ridge=rho)


class L1Penalty(Penalty):
    """``R(w) = Σ λᵢ |wᵢ|``."""

    def __init__(self, p: int, weights):
        super().__init__(p, l1=weights)


def _make_penalty(p: int, l1: np.ndarray, ridge: np.ndarray) -> Penalty:
    if np.any(l1 > 0) and np.any(ridge > 0):
        return Penalty(p, l1=l1, ridge=ridge)
    if np.any(l1 > 0) or np.any(l1 != 0):
        return L1Penalty(p, l1)
    if np.any(ridge > 0):
        return RidgePenalty(p, ridge)
    return NoPenalty(p)
