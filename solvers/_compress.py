r"""Exact compression of the least-squares loss by a Householder QR of ``[A, b]``.

For ``n > p`` a thin Householder QR of the augmented matrix ``[A, b] = Q_+ R_+`` gives

.. math::

    R_+ = \begin{pmatrix} R & z \\ 0 & \rho \end{pmatrix}, \qquad
    \|b - Aw\|_2^2 = \|Rw - z\|_2^2 + \rho^2 \quad \text{for every } w,

with ``z = Qᵀb`` and ``|ρ| = ‖b − QQᵀb‖`` read off the last column of ``R_+`` (no
cancellation as in ``bᵀb − ‖z‖²``). The factor comes from LAPACK ``dgeqrf`` with its
optimal (blocked) work size; ``Q`` is never formed: dual points are mapped back to the
original space by one ``dormqr`` application (``O(np)``).

QR (not a Cholesky factor of the Gram matrix) is used because it does not square the
condition number: the compressed problem is the original one up to a backward error of
order ``ε‖A‖``, whatever ``cond(A)`` (the 4100 × 802 Laplace BRPI design has
``cond(A) ≈ 6e12``, where ``AᵀA`` is numerically singular).

The factorization is kept in the problem's :class:`~solvers.Precomputed`, so a second solve,
the polish of the stated formulation, or every level of a path pays for it once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg.lapack as lapack

from ._problems import Problem, _ModelProblem

__all__ = ["Compressed", "compress"]


@dataclass(frozen=True, eq=False)
class Compressed:
    """``M`` (k × p), ``z`` (k,), ``c ≥ 0`` with ``‖b − Aw‖² = ‖Mw − z‖² + c²`` for all ``w``.

    ``M = R`` (p × p upper triangular) when ``n > p``; ``M = A``, ``z = b``, ``c = 0``
    otherwise (``reduced`` is then False). ``c`` is set to 0 when it is below
    ``1e-14‖b‖`` (``b`` in the range of ``A`` to round-off).
    """

    M: np.ndarray
    z: np.ndarray
    c: float
    reduced: bool
    _qr: np.ndarray | None = None
    _tau: np.ndarray | None = None
    _sign: float = 1.0

    def to_original(self, u_k: np.ndarray, u_c: float = 0.0) -> np.ndarray:
        """``Q u_k + e⊥ u_c`` (length n) for a point ``(u_k, u_c)`` of the compressed space."""
        u_k = np.asarray(u_k, dtype=np.float64)
        if not self.reduced:
            return u_k.copy()
        n, k = self._qr.shape[0], u_k.size
        C = np.zeros((n, 1), order="F")
        C[:k, 0] = u_k
        if self.c > 0:
            C[k, 0] = self._sign * float(u_c)
        return _ormqr(self._qr, self._tau, C, b"N")[:, 0]

    def from_original(self, u: np.ndarray) -> tuple[np.ndarray, float]:
        """``(Qᵀu, e⊥ᵀu)``: the compressed coordinates of an n-vector (its part in span[A, b])."""
        u = np.asarray(u, dtype=np.float64)
        if not self.reduced:
            return u.copy(), 0.0
        k = self.M.shape[0]
        C = np.asfortranarray(u.reshape(-1, 1))
        out = _ormqr(self._qr, self._tau, C, b"T")[:, 0]
        return out[:k].copy(), (self._sign * float(out[k]) if self.c > 0 else 0.0)

    def proxy(self, problem: Problem) -> Problem:
        """The same problem on ``A' = [M; 0]``, ``b' = [z; c]``: identical objective,
        gradient, Gram statistics and certificate for every ``w``, in ``k + 1`` rows."""
        if not self.reduced:
            return problem
        k, p = self.M.shape
        A2 = np.zeros((k + 1, p))
        A2[:k] = self.M
        b2 = np.append(self.z, self.c)
        return _ModelProblem(A2, b2, problem.loss, problem.penalty)


def _ormqr(qr: np.ndarray, tau: np.ndarray, C: np.ndarray, trans: bytes) -> np.ndarray:
    lwork = int(lapack.dormqr(b"L", trans, qr, tau, C, -1)[1][0])
    out, _, info = lapack.dormqr(b"L", trans, qr, tau, C, max(lwork, 1))
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise np.linalg.LinAlgError(f"dormqr failed with info={info}")
    return out


def _factor(A: np.ndarray, b: np.ndarray) -> Compressed:
    n, p = A.shape
    if n <= p:
        return Compressed(M=A, z=b, c=0.0, reduced=False)
    X = np.empty((n, p + 1), order="F")
    X[:, :p] = A
    X[:, p] = b
    lwork = int(lapack.dgeqrf(X, lwork=-1)[2][0])
    qr, tau, _, info = lapack.dgeqrf(X, lwork=max(lwork, 1), overwrite_a=1)
    if info != 0:  # pragma: no cover - LAPACK argument error
        raise np.linalg.LinAlgError(f"dgeqrf failed with info={info}")
    R = np.triu(qr[:p, :p])
    z = qr[:p, p].copy()
    rho = float(qr[p, p])
    c = abs(rho)
    if c <= 1e-14 * max(float(np.linalg.norm(b)), 1e-300):
        c = 0.0  # b is in range(A) to round-off: dropping c changes the loss by at most c
    for arr in (R, z, qr, tau):
        arr.flags.writeable = False
    return Compressed(M=R, z=z, c=c, reduced=True, _qr=qr, _tau=tau, _sign=1.0 if rho >= 0 else -1.0)


def compress(problem: Problem) -> Compressed:
    """The :class:`Compressed` form of ``problem``'s loss, from its :attr:`~solvers.Problem.precomputed` (once per ``(A, b)``)."""
    return problem.precomputed.get("compressed", lambda: _factor(problem.A, problem.b))
