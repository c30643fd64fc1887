"""Exact oracle for the discounted linear-quadratic regulator (any dimension).

The model is

.. math::

    s_{t+1} = A s_t + B a_t + w_t, \\qquad w_t \\sim \\mathcal N(0, \\Sigma),
    \\qquad r(s, a) = -(s^\\top Q s + a^\\top R a),

with discount :math:`\\gamma \\in [0, 1)` and linear policies :math:`a = -K s`.

Naming: the thesis (Ch. 5) calls the weights :math:`Z_1, Z_2` and the gain
:math:`L` (``a = -L s``); we follow python-control and write ``Q``, ``R`` and
``K`` (``a = -K s``).  The thesis' value constant :math:`\\sigma` (5.21) is called
``c`` here so that it is not confused with the noise variance.

Everything is computed with python-control (:func:`control.dlyap`,
:func:`control.dare`) on the :math:`\\sqrt\\gamma`-scaled system, following the
recipe at the end of ``docs/errata.md`` (items 18-22).  This module is pure linear
algebra: it does not import gymnasium (see :mod:`cvxlspi.envs.lqr_env` for the
environment).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import ClassVar

import control
import numpy as np

from cvxlspi._lqr_checks import as_rows, check_sym, state_action_rows, as_cov, as_matrix
from cvxlspi._validation import check_gamma, check_int, check_real
from cvxlspi.bases import QuadraticForm

__all__ = [
    "LQR",
    "InfiniteValueError",
    "PolicyValue",
    "QFunction",
    "PolicyIterationResult",
]

#: relative round-off tolerance below which a negative cost gap is clipped to 0
_GAP_RTOL = 1e-9


class InfiniteValueError(ValueError):
    """The discounted value of a linear policy is infinite.

    Raised when :math:`\\rho(\\sqrt\\gamma(A - BK)) \\ge 1` (docs/errata.md item 22).  The
    attribute ``spectral_radius`` holds that discounted spectral radius.
    """

    def __init__(self, message: str, spectral_radius: float):
        super().__init__(message)
        self.spectral_radius = float(spectral_radius)


def _frozen(x: np.ndarray) -> np.ndarray:
    x = np.array(x, dtype=np.float64, copy=True)
    x.setflags(write=False)
    return x


@dataclass(frozen=True)
class PolicyValue:
    """Value of the linear policy ``a = -K s``: :math:`V(s) = -(s^\\top P s + c)`.

    Attributes
    ----------
    K : ndarray, shape (m, n)
        The gain whose value this is.
    P : ndarray, shape (n, n)
        Symmetric positive semidefinite solution of the discounted Lyapunov
        equation :math:`P = Q + K^\\top R K + \\gamma (A-BK)^\\top P (A-BK)`
        (thesis 5.20).
    c : float
        Constant :math:`c = \\frac{\\gamma}{1-\\gamma}\\operatorname{tr}(\\Sigma P)`
        (thesis 5.21, called :math:`\\sigma` there).
    """

    K: np.ndarray
    P: np.ndarray
    c: float

    def __call__(self, states) -> np.ndarray:
        """Evaluate :math:`V(s) = -(s^\\top P s + c)` row-wise; states (N, n) or (n,)."""
        S = as_rows(states, self.P.shape[0], "states")
        return -(np.einsum("ij,jk,ik->i", S, self.P, S) + self.c)


@dataclass(frozen=True)
class QFunction(QuadraticForm):
    """Q-function of a linear policy as a quadratic form in :math:`z = [s; a]`.

    :math:`Q(s, a) = -(z^\\top H z + c)` with (thesis 5.24, docs/errata.md item 19)

    .. math::

        H = \\begin{bmatrix} Q + \\gamma A^\\top P A & \\gamma A^\\top P B \\\\
                             \\gamma B^\\top P A & R + \\gamma B^\\top P B \\end{bmatrix},
        \\qquad c = \\frac{\\gamma}{1-\\gamma}\\operatorname{tr}(\\Sigma P).

    It is the one quadratic form of the package, :class:`cvxlspi.bases.QuadraticForm`,
    with ``sign = -1``: :meth:`cvxlspi.bases.Quadratic.quadratic_form` writes the same
    function with ``sign = +1``, so :math:`H' = -H`, :math:`c' = -c`;
    :meth:`to_quadratic_weights` converts to that basis' weight vector.

    Attributes
    ----------
    H : ndarray, shape (n + m, n + m)
        Symmetric matrix of the form.
    c : float
        Constant (equal to the value constant of the evaluated policy).
    state_dim, action_dim : int
        n and m.
    """

    sign: ClassVar[float] = -1.0

    def greedy_gain(self) -> np.ndarray:
        """Gain of the greedy policy :math:`\\arg\\max_a Q(s, a) = -H_{aa}^{-1} H_{as} s`."""
        return np.linalg.solve(self.H_aa, self.H_as)

    def to_quadratic_weights(self, basis=None) -> np.ndarray:
        """Weight vector of this Q-function in the :class:`cvxlspi.bases.Quadratic` basis.

        Takes care of the sign: here :math:`Q = -(z^\\top H z + c)`, while
        :meth:`cvxlspi.bases.Quadratic.quadratic_form` uses :math:`Q = +(z^\\top H z + c)`,
        so the weights are ``basis.weights_from_q(-H, -c)`` and
        ``basis(s, a) @ w == self(s, a)``.

        Parameters
        ----------
        basis : cvxlspi.bases.Quadratic, optional
            Default: ``Quadratic(state_dim, action_dim, constant=True)``.  Its dimensions
            must match; a basis without constant is refused unless ``c == 0``.

        Returns
        -------
        ndarray, shape (basis.n_features,)

        Raises
        ------
        TypeError
            If ``basis`` is not a ``Quadratic``.
        ValueError
            If its dimensions differ from (state_dim, action_dim).
        """
        from cvxlspi.bases import Quadratic  # lazy: lqr stays free of the RL-side modules

        if basis is None:
            basis = Quadratic(self.state_dim, self.action_dim, constant=True)
        if not isinstance(basis, Quadratic):
            raise TypeError(f"basis must be a cvxlspi.bases.Quadratic, got {type(basis).__name__}")
        if (basis.state_dim, basis.action_dim) != (self.state_dim, self.action_dim):
            raise ValueError(
                f"basis must have (state_dim, action_dim) = {(self.state_dim, self.action_dim)}, "
                f"got {(basis.state_dim, basis.action_dim)}"
            )
        return basis.weights_from_q(-self.H, -self.c)

    def _rows(self, states, actions) -> np.ndarray:
        """Validated rows ``z = [s, a]``: states (N, n), actions (N, m)."""
        return np.hstack(state_action_rows(states, actions, self.state_dim, self.action_dim))


@dataclass(frozen=True)
class PolicyIterationResult:
    """Sequence of gains of exact (Hewer) policy iteration.

    Attributes
    ----------
    gains : ndarray, shape (k + 1, m, n)
        ``gains[0]`` is the initial gain ``K0``, ``gains[i]`` the gain after ``i``
        improvement steps.
    converged : bool
        Whether the last step changed the gain by at most ``tol`` (relative).
    n_iter : int
        Number of improvement steps performed (``len(gains) - 1``).
    """

    gains: np.ndarray
    converged: bool
    n_iter: int

    @property
    def K(self) -> np.ndarray:
        """The last gain of the sequence."""
        return self.gains[-1]

    def __len__(self) -> int:
        return len(self.gains)

    def __getitem__(self, i):
        return self.gains[i]

    def __iter__(self):
        return iter(self.gains)


def _undetectable_modes(A: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Eigenvalues of ``A`` with :math:`|\\lambda| \\ge 1` that ``Q`` does not see (PBH test).

    :math:`(A, Q^{1/2})` is detectable iff :math:`[\\lambda I - A; Q^{1/2}]` has full column
    rank for every eigenvalue with :math:`|\\lambda| \\ge 1`.
    """
    n = A.shape[0]
    C = _psd_factor(Q).T  # C^T C = Q
    scale = max(1.0, float(np.linalg.norm(A, 2)), float(np.linalg.norm(C, 2)))
    bad = []
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0:
            continue
        M = np.vstack([lam * np.eye(n) - A, C.astype(complex)])
        if np.linalg.svd(M, compute_uv=False).min() <= 1e-10 * scale:
            bad.append(lam)
    return np.asarray(bad)


def _psd_factor(S: np.ndarray) -> np.ndarray:
    """F with F F^T = S for a symmetric PSD S (works for singular S)."""
    lam, U = np.linalg.eigh(S)
    return U * np.sqrt(np.clip(lam, 0.0, None))


class LQR:
    """Discounted linear-quadratic regulator with exact value functions.

    Scalars are accepted for one-dimensional systems.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix.
    B : array_like, shape (n, m)
        Input matrix.
    Q : array_like, shape (n, n)
        Symmetric positive semidefinite state weight (thesis :math:`Z_1`).
    R : array_like, shape (m, m)
        Symmetric positive definite action weight (thesis :math:`Z_2`).
    gamma : float, default 0.99
        Discount factor in [0, 1).
    noise_cov : array_like, shape (n, n), optional
        Covariance :math:`\\Sigma` of the process noise (symmetric PSD).  ``None``
        means no noise (:math:`\\Sigma = 0`).

    Raises
    ------
    TypeError
        If an argument is not numeric.
    ValueError
        If a shape does not match (the message names both shapes), a matrix is
        not finite/symmetric/(semi)definite, or ``gamma`` is outside [0, 1).

    Notes
    -----
    Policies are linear, :math:`a = -K s` (thesis (5.4) with :math:`L = K`).  The
    value of ``K`` is finite iff :math:`\\rho(\\sqrt\\gamma (A-BK)) < 1`; closed-loop
    stability :math:`\\rho(A - BK) < 1` is a different (stronger) condition
    (docs/errata.md item 22), reported by :meth:`is_stable`.

    References
    ----------
    Thesis Sec. 5.1, eqs. (5.1)-(5.32); docs/errata.md items 18-22.
    G. Hewer, "An iterative technique for the computation of the steady state
    gains for the discrete optimal regulator", IEEE TAC 16(4), 1971.

    Examples
    --------
    >>> m = LQR.thesis_1d()
    >>> round(float(m.optimal_gain()[0, 0]), 10)
    0.5351587706
    """

    def __init__(self, A, B, Q, R, gamma=0.99, noise_cov=None):
        A = as_matrix(A, "A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        B_raw = np.asarray(B) if not isinstance(B, (str, bytes)) else B
        if isinstance(B_raw, np.ndarray) and B_raw.ndim == 1 and B_raw.shape[0] == n:
            B_shape = (n, 1)
        elif isinstance(B_raw, np.ndarray) and B_raw.ndim == 0:
            B_shape = (n, 1)
        else:
            B_shape = None
        B = as_matrix(B, "B", B_shape)
        if B.shape[0] != n:
            raise ValueError(
                f"B must have as many rows as A, got A.shape = {A.shape} and "
                f"B.shape = {B.shape}"
            )
        m = B.shape[1]
        Q = as_matrix(Q, "Q")
        if Q.shape != (n, n):
            raise ValueError(
                f"Q must have shape {(n, n)} to match A.shape = {A.shape}, got "
                f"Q.shape = {Q.shape}"
            )
        R = as_matrix(R, "R")
        if R.shape != (m, m):
            raise ValueError(
                f"R must have shape {(m, m)} to match B.shape = {B.shape}, got "
                f"R.shape = {R.shape}"
            )
        Q = check_sym(Q, "Q", definite=False)
        R = check_sym(R, "R", definite=True)
        S = as_cov(noise_cov, n, "noise_cov", np.zeros((n, n)), f"A.shape = {A.shape}")
        self._gamma = check_gamma(gamma)
        self._A, self._B, self._Q, self._R, self._S = map(_frozen, (A, B, Q, R, S))
        self._noise_factor = _frozen(_psd_factor(S))
        self._optimal: PolicyValue | None = None

    # ------------------------------------------------------------------ basics
    A = property(lambda self: self._A, doc="State matrix, shape (n, n) (read-only).")
    B = property(lambda self: self._B, doc="Input matrix, shape (n, m) (read-only).")
    Q = property(lambda self: self._Q, doc="State weight (thesis Z1), shape (n, n).")
    R = property(lambda self: self._R, doc="Action weight (thesis Z2), shape (m, m).")
    noise_cov = property(lambda self: self._S, doc="Noise covariance Sigma, (n, n).")
    gamma = property(lambda self: self._gamma, doc="Discount factor in [0, 1).")

    @property
    def state_dim(self) -> int:
        """n, the state dimension."""
        return self._A.shape[0]

    @property
    def action_dim(self) -> int:
        """m, the action dimension."""
        return self._B.shape[1]

    def __repr__(self) -> str:
        return (
            f"LQR(state_dim={self.state_dim}, action_dim={self.action_dim}, "
            f"gamma={self._gamma}, noise={'yes' if np.any(self._S) else 'no'})"
        )

    @classmethod
    def thesis_1d(cls) -> LQR:
        """The 1-D example of thesis Sec. 6.1.

        :math:`s' = 0.9 s + a + w`, :math:`\\operatorname{Var} w = 0.01`,
        :math:`\\gamma = 0.99`, :math:`Q = R = 1` (docs/errata.md item 23).
        """
        return cls(0.9, 1.0, 1.0, 1.0, gamma=0.99, noise_cov=0.01)

    @classmethod
    def dean_3d(cls, noise_std: float = 1.0, gamma: float = 0.99) -> LQR:
        """The 3-state graph-Laplacian system of Dean et al. (2019).

        ``A = [[1.01, 0.01, 0], [0.01, 1.01, 0.01], [0, 0.01, 1.01]]``, ``B = I``.
        Dean et al. use ``Q = 1e-3 I, R = I`` and ``Q = I, R = 1e3 I``; we choose
        ``Q = R = I`` (an in-between, well-conditioned choice), noise
        :math:`\\Sigma = \\sigma^2 I` with ``sigma = noise_std`` and the given
        ``gamma``.  The open loop is unstable (eigenvalues up to 1.024).

        References
        ----------
        S. Dean, H. Mania, N. Matni, B. Recht, S. Tu, "On the sample complexity
        of the linear quadratic regulator", Found. Comput. Math., 2019.
        """
        noise_std = check_real(noise_std, "noise_std", low=0)
        A = np.array([[1.01, 0.01, 0.0], [0.01, 1.01, 0.01], [0.0, 0.01, 1.01]])
        eye = np.eye(3)
        return cls(A, eye, eye, eye, gamma=gamma, noise_cov=float(noise_std) ** 2 * eye)

    def _gain(self, K, name: str = "K") -> np.ndarray:
        m, n = self.action_dim, self.state_dim
        arr = np.asarray(K) if not isinstance(K, (str, bytes)) else K
        shape = (m, n)
        if isinstance(arr, np.ndarray) and arr.ndim == 0 and (m, n) != (1, 1):
            raise ValueError(f"{name} must have shape {shape}, got a scalar")
        return as_matrix(K, name, shape)

    # ---------------------------------------------------------- spectral tests
    def spectral_radius(self, K, discounted: bool = False) -> float:
        """Spectral radius of the closed loop :math:`A - BK`.

        Parameters
        ----------
        K : array_like, shape (m, n)
            Gain of the policy ``a = -K s``.
        discounted : bool, default False
            If True, return :math:`\\rho(\\sqrt\\gamma (A - BK))`, the quantity that
            decides whether the discounted value is finite.
        """
        K = self._gain(K)
        rho = float(np.max(np.abs(np.linalg.eigvals(self._A - self._B @ K))))
        return float(np.sqrt(self._gamma)) * rho if discounted else rho

    def is_stable(self, K) -> bool:
        """Whether the closed loop is stable, :math:`\\rho(A - BK) < 1` (Sec. 5.1.1)."""
        return self.spectral_radius(K) < 1.0

    def finite_value(self, K) -> bool:
        """Whether the discounted value of ``K`` is finite, :math:`\\rho(\\sqrt\\gamma(A-BK)) < 1`.

        Weaker than :meth:`is_stable` (docs/errata.md item 22).
        """
        return self.spectral_radius(K, discounted=True) < 1.0

    # ------------------------------------------------------------ evaluation
    def policy_value(self, K) -> PolicyValue:
        """Exact value of the policy ``a = -K s``.

        Parameters
        ----------
        K : array_like, shape (m, n)
            Gain (a scalar for 1-D systems).

        Returns
        -------
        PolicyValue
            ``P`` and ``c`` with :math:`V(s) = -(s^\\top P s + c)`.

        Raises
        ------
        InfiniteValueError
            If :math:`\\rho(\\sqrt\\gamma(A-BK)) \\ge 1` (the value is infinite).

        Notes
        -----
        Solves (thesis 5.20-5.21, docs/errata.md item 18)

        .. math::

            P = Q + K^\\top R K + \\gamma (A-BK)^\\top P (A-BK), \\qquad
            c = \\frac{\\gamma}{1-\\gamma} \\operatorname{tr}(\\Sigma P)

        as ``control.dlyap(F.T, Q + K.T R K)`` with :math:`F = \\sqrt\\gamma(A-BK)`
        (dlyap solves :math:`X = F^\\top X F + \\ldots` only with the transpose).
        """
        K = self._gain(K)
        rho = self.spectral_radius(K, discounted=True)
        if not rho < 1.0:
            raise InfiniteValueError(
                f"the value of K is infinite: the discounted closed-loop spectral "
                f"radius rho(sqrt(gamma)(A - B K)) = {rho:.6g} must be < 1 "
                f"(closed-loop stability rho(A - B K) < 1 is a separate question)",
                rho,
            )
        F = np.sqrt(self._gamma) * (self._A - self._B @ K)
        QK = self._Q + K.T @ self._R @ K
        QK = (QK + QK.T) / 2  # dlyap checks symmetry exactly
        P = np.asarray(control.dlyap(F.T, QK), dtype=np.float64)
        P = (P + P.T) / 2
        c = self._gamma / (1.0 - self._gamma) * float(np.trace(self._S @ P))
        return PolicyValue(K=_frozen(K), P=_frozen(P), c=c)

    def q_matrix(self, K) -> QFunction:
        """Exact Q-function of ``a = -K s`` as a quadratic form (thesis 5.24).

        Returns
        -------
        QFunction
            ``H`` (shape (n+m, n+m)) and ``c`` with
            :math:`Q(s, a) = -([s;a]^\\top H [s;a] + c)`.  Mind the sign:
            :meth:`cvxlspi.bases.Quadratic.quadratic_form` writes
            :math:`Q = +(z^\\top H z + c)`; use
            :meth:`QFunction.to_quadratic_weights` to get that basis' weights.

        Raises
        ------
        InfiniteValueError
            If the value of ``K`` is infinite.

        Notes
        -----
        docs/errata.md item 19: the reward enters with a minus sign and
        :math:`+\\gamma\\mathbb E[V(s')]` outside the bracket; (5.24) itself is right.
        """
        v = self.policy_value(K)
        A, B, P, g = self._A, self._B, v.P, self._gamma
        H = np.block(
            [
                [self._Q + g * A.T @ P @ A, g * A.T @ P @ B],
                [g * B.T @ P @ A, self._R + g * B.T @ P @ B],
            ]
        )
        H = (H + H.T) / 2
        return QFunction(H=_frozen(H), c=v.c, state_dim=self.state_dim, action_dim=self.action_dim)

    def greedy_gain(self, K) -> np.ndarray:
        """Policy-improvement step: the gain greedy w.r.t. the Q-function of ``K``.

        .. math::

            K^+ = \\gamma (R + \\gamma B^\\top P_K B)^{-1} B^\\top P_K A

        (thesis 5.31 corrected: the printed formula has :math:`Z_2` twice, docs/errata.md
        item 20).

        Raises
        ------
        InfiniteValueError
            If the value of ``K`` is infinite.
        """
        P = self.policy_value(K).P
        B, g = self._B, self._gamma
        return g * np.linalg.solve(self._R + g * B.T @ P @ B, B.T @ P @ self._A)

    # --------------------------------------------------------------- optimum
    def optimal_value(self) -> PolicyValue:
        """Value of the optimal policy (discounted Riccati equation 5.32).

        Returns
        -------
        PolicyValue
            The stabilizing solution :math:`P^*` of the discounted DARE and its
            gain :math:`K^*`: the best gain **among gains with finite value**
            (:math:`\\rho(\\sqrt\\gamma(A - BK)) < 1`, our finite-value rule).

        Raises
        ------
        ValueError
            If the discounted Riccati equation has no stabilizing solution, e.g.
            when :math:`(\\sqrt\\gamma A, \\sqrt\\gamma B)` is not stabilizable.

        Warns
        -----
        UserWarning
            If :math:`(\\sqrt\\gamma A, Q^{1/2})` is not detectable (once per model).

        Notes
        -----
        For every gain K with finite value, :math:`P_K - P^*` solves a discounted
        Lyapunov equation with a PSD right-hand side
        :math:`(K - K^*)^\\top (R + \\gamma B^\\top P^* B)(K - K^*)`, so
        :math:`P_K \\succeq P^*`: :math:`K^*` is optimal among finite-value gains.
        When :math:`(\\sqrt\\gamma A, Q^{1/2})` is detectable it is optimal among
        all policies.  When it is not, a mode with :math:`\\sqrt\\gamma|\\lambda| \\ge 1`
        that costs nothing can be left alone at no cost (e.g.
        ``LQR(diag(1.2, 0.5), I, diag(0, 1), I)``: doing nothing on the first
        coordinate costs 0), yet such a gain has "infinite value" by our rule;
        :math:`P^*` then pays for stabilizing that mode and is larger than the
        infimum of the cost over all policies.  A warning says so.
        """
        if self._optimal is None:
            sg = np.sqrt(self._gamma)
            bad = _undetectable_modes(sg * self._A, self._Q)
            if bad.size:
                warnings.warn(
                    "(sqrt(gamma) A, Q^(1/2)) is not detectable: the mode(s) with discounted "
                    f"eigenvalue(s) {np.round(bad, 6).tolist()} are unstable and cost-free; "
                    "optimal_gain() is optimal only among gains with finite value "
                    "(rho(sqrt(gamma)(A - B K)) < 1), not among all policies",
                    UserWarning,
                    stacklevel=2,
                )
            try:
                X, _, G = control.dare(sg * self._A, sg * self._B, self._Q, self._R)
            except Exception as exc:  # python-control / scipy raise various types
                raise ValueError(
                    "the discounted Riccati equation (5.32) has no stabilizing "
                    "solution; (sqrt(gamma) A, sqrt(gamma) B) must be stabilizable "
                    f"and (sqrt(gamma) A, Q) detectable ({type(exc).__name__}: {exc})"
                ) from exc
            X = np.asarray(X, dtype=np.float64)
            X = (X + X.T) / 2
            c = self._gamma / (1.0 - self._gamma) * float(np.trace(self._S @ X))
            self._optimal = PolicyValue(K=_frozen(np.asarray(G)), P=_frozen(X), c=c)
        return self._optimal

    def optimal_gain(self) -> np.ndarray:
        """Optimal gain :math:`K^* = \\gamma (R + \\gamma B^\\top P^* B)^{-1} B^\\top P^* A`.

        :math:`P^*` solves the discounted DARE (thesis 5.32, docs/errata.md item 21),
        i.e. the standard DARE of :math:`(\\sqrt\\gamma A, \\sqrt\\gamma B, Q, R)`.
        The optimal closed loop can be unstable although its value is finite
        (docs/errata.md item 22).
        """
        return np.array(self.optimal_value().K)

    def policy_iteration(self, K0, n_iter: int = 50, tol: float = 1e-12) -> PolicyIterationResult:
        """Exact policy iteration (Hewer's algorithm) from ``K0``.

        Parameters
        ----------
        K0 : array_like, shape (m, n)
            Initial gain; its value must be finite.
        n_iter : int, default 50
            Maximum number of improvement steps.
        tol : float, default 1e-12
            Stop when :math:`\\|K_{i+1} - K_i\\|_F \\le tol \\cdot \\max(1, \\|K_i\\|_F)`.

        Returns
        -------
        PolicyIterationResult
            ``gains[0] = K0``, ``gains[i]`` after ``i`` steps (:meth:`greedy_gain`).

        Raises
        ------
        InfiniteValueError
            If the value of ``K0`` is infinite.

        Notes
        -----
        Every iterate has finite value and the sequence of value matrices
        :math:`P_{K_i}` is non-increasing, converging quadratically to :math:`P^*`
        (Hewer 1971, applied to the :math:`\\sqrt\\gamma`-scaled system).
        """
        n_iter = check_int(n_iter, "n_iter", minimum=0)
        tol = check_real(tol, "tol", low=0.0)
        K = self._gain(K0, "K0")
        self.policy_value(K)  # raises InfiniteValueError for a bad start
        gains = [K]
        converged = False
        for _ in range(n_iter):
            K_new = self.greedy_gain(K)
            gains.append(K_new)
            step = np.linalg.norm(K_new - K)
            K = K_new
            if step <= tol * max(1.0, float(np.linalg.norm(gains[-2]))):
                converged = True
                break
        return PolicyIterationResult(
            gains=_frozen(np.stack(gains)), converged=converged, n_iter=len(gains) - 1
        )

    def cost_gap(self, K, s0_cov=None) -> float:
        """Expected loss of value of ``K`` against the optimum.

        .. math::

            \\Delta(K) = \\mathbb E_{s_0 \\sim \\mathcal N(0, S_0)}[V^*(s_0) - V_K(s_0)]
            = \\operatorname{tr}(S_0 (P_K - P^*)) + c_K - c^* \\;\\ge 0.

        Parameters
        ----------
        K : array_like, shape (m, n)
            Gain to assess.
        s0_cov : array_like, shape (n, n), optional
            Second moment :math:`S_0` of the initial state (symmetric PSD); only
            :math:`\\mathbb E[s_0 s_0^\\top]` matters.  Default: the identity.

        Returns
        -------
        float
            :math:`\\Delta(K) \\ge 0`; 0 exactly at :math:`K^*`.  Values below 0
            within round-off, :math:`\\Delta \\ge -10^{-9}\\,\\mathrm{scale}` with
            :math:`\\mathrm{scale} = |\\operatorname{tr}(S_0P_K)| + |c_K|
            + |\\operatorname{tr}(S_0P^*)| + |c^*|`, are clipped to 0.

        Raises
        ------
        InfiniteValueError
            If the value of ``K`` is infinite (the gap would be infinite).
        ValueError
            If the gap is negative beyond round-off.  This cannot happen for an
            exact :math:`P^*` (see :meth:`optimal_value`), so it means an
            inaccurate Riccati or Lyapunov solution (ill-conditioned model).

        Notes
        -----
        :math:`K^*` is optimal among gains with finite value; when
        :math:`(\\sqrt\\gamma A, Q^{1/2})` is not detectable the gap is measured
        against that restricted optimum (:meth:`optimal_value` warns).
        """
        n = self.state_dim
        S0 = as_cov(s0_cov, n, "s0_cov", np.eye(n), f"A.shape = {self._A.shape}")
        vK = self.policy_value(K)
        vs = self.optimal_value()
        tK, ts = float(np.trace(S0 @ vK.P)), float(np.trace(S0 @ vs.P))
        gap = float(np.trace(S0 @ (vK.P - vs.P))) + vK.c - vs.c
        scale = abs(tK) + abs(vK.c) + abs(ts) + abs(vs.c)
        if gap < -_GAP_RTOL * scale:
            raise ValueError(
                f"cost_gap is negative beyond round-off: {gap:.6g} (tolerance "
                f"{_GAP_RTOL:g} * {scale:.6g}); the value of K cannot beat the optimum, so "
                "P* or P_K is inaccurate (ill-conditioned Riccati/Lyapunov equation)"
            )
        return max(gap, 0.0)

    # -------------------------------------------------------------- sampling
    def reward(self, states, actions) -> np.ndarray:
        """Rewards :math:`-(s^\\top Q s + a^\\top R a)` row-wise."""
        S, U = state_action_rows(states, actions, self.state_dim, self.action_dim)
        return -(np.einsum("ij,jk,ik->i", S, self._Q, S) + np.einsum("ij,jk,ik->i", U, self._R, U))

    def sample(self, states, actions, rng=None) -> np.ndarray:
        """Draw next states :math:`s' = A s + B a + w`, one per row.

        Parameters
        ----------
        states : array_like, shape (N, n)
        actions : array_like, shape (N, m)
        rng : numpy.random.Generator or int or None
            Source of the noise :math:`w \\sim \\mathcal N(0, \\Sigma)`.

        Returns
        -------
        ndarray, shape (N, n)
        """
        S, U = state_action_rows(states, actions, self.state_dim, self.action_dim)
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        W = rng.standard_normal(S.shape) @ self._noise_factor.T
        return S @ self._A.T + U @ self._B.T + W

