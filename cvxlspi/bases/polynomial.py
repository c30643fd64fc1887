"""Polynomial, quadratic and monomial bases (thesis §3.4.1, §6.1.1)."""

from __future__ import annotations

import itertools
import math
import numbers
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_matrix,
)

from cvxlspi.bases._core import Basis, GreedyStepUndefined, register_basis, _var_names




# ---------------------------------------------------------------------------
# Monomial bases: Polynomial and Quadratic
# ---------------------------------------------------------------------------
class _MonomialBasis(Basis):
    """Features z^e = Π_j z_j^{e_j} for a list of exponent vectors e (rows of ``exponents``)."""

    def _exponents(self, d: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _count(self, d: int) -> int:
        return self._exponents(d).shape[0]

    @property
    def exponents(self) -> np.ndarray:
        """Integer matrix (n_features, input_dim): feature i is Π_j z_j ** exponents[i, j]."""
        ds, da = self._ready()
        return self._exponents(ds + da).copy()

    @staticmethod
    def _product(X: np.ndarray, E: np.ndarray) -> np.ndarray:
        # one power table per input column, indexed by the exponents (loop over dims only)
        out = np.ones((X.shape[0], E.shape[0]))
        if E.size == 0:
            return out
        top = int(E.max())
        for j in range(X.shape[1]):
            if not E[:, j].any():
                continue
            powers = X[:, j : j + 1] ** np.arange(top + 1)
            out *= powers[:, E[:, j]]
        return out

    def _features(self, Z):
        return self._product(Z, self._exponents(Z.shape[1]))

    def _state_factor(self, S):
        ds, da = self._dims()
        return self._product(S, self._exponents(ds + da)[:, :ds])

    def _action_factor(self, A):
        ds, da = self._dims()
        return self._product(A, self._exponents(ds + da)[:, ds:])

    def _feature_names(self):
        ds, da = self._dims()
        names = _var_names(ds, da)
        out = []
        for e in self._exponents(ds + da):
            terms = [names[j] if k == 1 else f"{names[j]}^{k}" for j, k in enumerate(e) if k > 0]
            out.append("*".join(terms) if terms else "1")
        return out


@register_basis
class Polynomial(_MonomialBasis):
    r"""All monomials of :math:`z = [s, a]` of total degree at most ``degree`` (thesis §3.4.1).

    .. math:: \phi_e(z) = \prod_{j=1}^{d} z_j^{e_j}, \qquad e \in \mathbb{N}^d,\ 0 \le |e| \le D,

    ``binom(d + D, D)`` features (one fewer without the constant, which is the monomial e = 0).
    Ordering: graded — the constant, then degree 1, 2, ..., D; within one degree the order of
    ``itertools.combinations_with_replacement(range(d), degree)`` (for z = [s, a]:
    ``1, s, a, s^2, s*a, a^2, ...``).

    The thesis (eq. 3.32) writes a polynomial in a scalar x, :math:`a_0 + a_1x + \dots + a_nx^n`;
    for d = 1 (e.g. a state-only basis on a 1-D state) this class gives exactly those powers,
    and for d > 1 it is the natural multivariate extension (all cross terms included).

    Parameters
    ----------
    degree : int
        Maximal total degree D >= 0 (D >= 1 if ``constant=False``).
    constant : bool, default True
        Include the constant monomial.
    state_dim, action_dim : int, optional
        Input split; otherwise set by :meth:`fit`. ``action_dim=0`` gives a state-only basis.
    """

    def to_dict(self) -> dict:
        """A JSON-able description (degree, constant and dimensions); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        return {"type": "Polynomial", "degree": self.degree, "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> Polynomial:
        return cls(d["degree"], d["constant"], state_dim=d["state_dim"], action_dim=d["action_dim"])

    def __init__(self, degree: int, constant: bool = True, *, state_dim=None, action_dim=None):
        self.degree = check_int(degree, "degree", minimum=0)
        if self.degree == 0 and not constant:
            raise ValueError("degree must be >= 1 when constant=False (otherwise there are no features), got 0")
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)
        self._cache: dict[int, np.ndarray] = {}

    def _exponents(self, d):
        if d not in self._cache:
            rows = []
            for deg in range(0 if self.constant else 1, self.degree + 1):
                for combo in itertools.combinations_with_replacement(range(d), deg):
                    rows.append(np.bincount(np.asarray(combo, dtype=int), minlength=d))
            self._cache[d] = np.asarray(rows, dtype=int).reshape(len(rows), d)
        return self._cache[d]

    def _count(self, d):
        return math.comb(d + self.degree, self.degree) - (0 if self.constant else 1)

    def _params_repr(self):
        return f"degree={self.degree}, constant={self.constant}{self._dims_repr()}"


@dataclass(frozen=True, eq=False)
class QuadraticForm:
    r"""A quadratic function :math:`q(s, a) = z^\top H z + c`, :math:`z = [s, a]`.

    Attributes
    ----------
    H : ndarray, shape (d, d)
        Symmetric; cross-term weights are halved onto the two off-diagonal entries.
    c : float
        Constant (weight of the constant feature, 0 without it).
    state_dim, action_dim : int

    Unpacks as ``H, c = form`` (the contract's ``(H, c)``).

    Sign convention: :math:`q = \mathrm{sign}\,(z^\top H z + c)` with ``sign = +1`` here
    (:meth:`Quadratic.quadratic_form`); the LQR oracle's :class:`cvxlspi.lqr.QFunction` is
    the same form with ``sign = -1`` (:math:`Q = -(z^\top H z + c)`, thesis eq. 5.24).
    """

    H: np.ndarray
    c: float
    state_dim: int
    action_dim: int

    #: the form is ``sign * (zᵀHz + c)``
    sign: ClassVar[float] = 1.0

    def __iter__(self):
        yield self.H
        yield self.c

    @property
    def H_ss(self) -> np.ndarray:
        return self.H[: self.state_dim, : self.state_dim]

    @property
    def H_sa(self) -> np.ndarray:
        return self.H[: self.state_dim, self.state_dim :]

    @property
    def H_as(self) -> np.ndarray:
        return self.H[self.state_dim :, : self.state_dim]

    @property
    def H_aa(self) -> np.ndarray:
        return self.H[self.state_dim :, self.state_dim :]

    def _rows(self, states, actions) -> np.ndarray:
        """Validated rows ``z = [s, a]``."""
        S = check_matrix(states, "states", n_cols=self.state_dim, cols_label="state_dim")
        if not self.action_dim:
            return S
        A = check_matrix(actions, "actions", n_cols=self.action_dim, n_rows=S.shape[0], cols_label="action_dim")
        return np.hstack([S, A])

    def __call__(self, states, actions=None) -> np.ndarray:
        """Evaluate ``sign * (zᵀHz + c)`` row-wise."""
        Z = self._rows(states, actions)
        return self.sign * (np.einsum("ni,ij,nj->n", Z, self.H, Z) + self.c)


@register_basis
class Quadratic(_MonomialBasis):
    r"""Exact LQR basis: the constant and all degree-2 monomials of :math:`z = [s, a]`.

    .. math:: \phi(s, a) = \big(1,\ z_1^2, \dots, z_d^2,\ z_1z_2, z_1z_3, \dots, z_{d-1}z_d\big),

    i.e. ``1 + d(d+1)/2`` features (no linear terms: the LQR Q-function, thesis eq. 5.24, is a
    quadratic form plus a constant). Ordering: the constant, the squares in input order, then the
    cross products :math:`z_iz_j` (i < j) in lexicographic order. For 1-D state and action this
    is exactly the thesis' eq. (6.3), ``(1, s^2, a^2, s*a)``, so weights compare directly with
    the docs/errata.md reference values ``(w1, w2, w3, w4)``.

    Parameters
    ----------
    state_dim : int >= 1
    action_dim : int >= 0
    constant : bool, default True
    """

    def to_dict(self) -> dict:
        """A JSON-able description (dimensions and constant); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        return {"type": "Quadratic", "state_dim": self._state_dim_arg, "action_dim": self._action_dim_arg,
                "constant": self.constant}

    @classmethod
    def from_dict(cls, d: dict) -> Quadratic:
        return cls(d["state_dim"], d["action_dim"], constant=d["constant"])

    def __init__(self, state_dim: int, action_dim: int, constant: bool = True):
        state_dim = check_int(state_dim, "state_dim", minimum=1)
        action_dim = check_int(action_dim, "action_dim", minimum=0)
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)
        d = state_dim + action_dim
        rows = [np.zeros(d, dtype=int)] if self.constant else []
        eye = np.eye(d, dtype=int)
        rows += [2 * eye[i] for i in range(d)]
        rows += [eye[i] + eye[j] for i, j in itertools.combinations(range(d), 2)]
        self._E = np.asarray(rows, dtype=int)

    def _implied_input_dim(self):
        return self._state_dim_arg + self._action_dim_arg

    def _exponents(self, d):
        return self._E

    def _params_repr(self):
        return f"state_dim={self._state_dim_arg}, action_dim={self._action_dim_arg}, constant={self.constant}"

    def quadratic_form(self, w) -> QuadraticForm:
        r"""Write :math:`\phi(s, a)^\top w = z^\top H z + c` with H symmetric.

        The weight of :math:`z_i^2` goes to :math:`H_{ii}`; the weight of :math:`z_iz_j` is halved
        onto :math:`H_{ij} = H_{ji}`; c is the constant's weight (0 without a constant).
        :meth:`weights_from_q` is the inverse.

        Returns
        -------
        QuadraticForm
            Unpacks as ``H, c``.

        Notes
        -----
        **Sign convention.** Here :math:`Q(s, a) = +(z^\top H z + c)`.  The LQR oracle's
        :meth:`cvxlspi.lqr.LQR.q_matrix` uses the opposite sign,
        :math:`Q(s, a) = -(z^\top H z + c)` (thesis 5.24), so its ``H`` is minus this one for
        the same Q-function.  Convert with :meth:`cvxlspi.lqr.QFunction.to_quadratic_weights`
        (or ``weights_from_q(-q.H, -q.c)``), never by copying ``H`` across.
        """
        w = self._check_w(w)
        d = self._E.shape[1]
        H = np.zeros((d, d))
        c = 0.0
        for e, wi in zip(self._E, w):
            idx = np.flatnonzero(e)
            if idx.size == 0:
                c = float(wi)
            elif idx.size == 1:
                H[idx[0], idx[0]] = wi
            else:
                H[idx[0], idx[1]] = H[idx[1], idx[0]] = wi / 2.0
        return QuadraticForm(H=H, c=c, state_dim=self._state_dim_arg, action_dim=self._action_dim_arg)

    def weights_from_q(self, H, c=0.0) -> np.ndarray:
        r"""Weights w with :math:`\phi(s, a)^\top w = z^\top H z + c` (inverse of :meth:`quadratic_form`).

        Parameters
        ----------
        H : array_like, shape (d, d), d = state_dim + action_dim
            Matrix of the form in **this basis' sign convention**, :math:`Q = +(z^\top H z + c)`;
            a :class:`QuadraticForm` is also accepted (then ``c`` is taken from it). H need not be
            symmetric: only :math:`(H + H^\top)/2` matters, so the weight of :math:`z_iz_j` is
            :math:`H_{ij} + H_{ji}`.
        c : float, default 0.0
            Constant; must be 0 for a basis without the constant feature.

        Returns
        -------
        ndarray, shape (n_features,)

        Raises
        ------
        ValueError
            If H has the wrong shape or is not finite, or ``c != 0`` without a constant feature.

        Notes
        -----
        For the oracle's :class:`cvxlspi.lqr.QFunction` (``Q = -(zᵀHz + c)``, thesis 5.24) pass
        ``-H, -c``, or use :meth:`cvxlspi.lqr.QFunction.to_quadratic_weights`, which does that.
        """
        if isinstance(H, QuadraticForm):
            H, c = H.H, H.c
        d = self._E.shape[1]
        H = check_matrix(H, "H", n_cols=d, n_rows=d)
        if isinstance(c, bool) or not isinstance(c, numbers.Real) or not math.isfinite(float(c)):
            raise ValueError(f"c must be a finite real number, got {c!r}")
        if not self.constant and c != 0:
            raise ValueError(f"c must be 0 for a Quadratic basis without constant (constant=False), got {c!r}")
        w = np.empty(self._E.shape[0])
        for k, e in enumerate(self._E):
            idx = np.flatnonzero(e)
            if idx.size == 0:
                w[k] = float(c)
            elif idx.size == 1:
                w[k] = H[idx[0], idx[0]]
            else:
                w[k] = H[idx[0], idx[1]] + H[idx[1], idx[0]]
        return w

    def greedy_gain(self, w) -> np.ndarray:
        r"""Gain K of the greedy policy :math:`a = -Ks = \arg\max_a \phi(s, a)^\top w`.

        With :math:`Q = z^\top H z + c`, :math:`\partial Q/\partial a = 2H_{aa}a + 2H_{as}s = 0`
        gives :math:`K = H_{aa}^{-1}H_{as}`, a maximum iff :math:`H_{aa}` is negative definite.
        In 1-D this is the thesis' :math:`L = w_4 / (2 w_3)` (eq. 6.5), defined only for
        :math:`w_3 < 0` (docs/errata.md item 24).

        Returns
        -------
        ndarray, shape (action_dim, state_dim)

        Raises
        ------
        GreedyStepUndefined
            (a ``ValueError``) If :math:`H_{aa}` is not negative definite (Q(s, ·) is unbounded
            above or flat, so the greedy step is undefined).
        ValueError
            If the basis has no action part.
        """
        form = self.quadratic_form(w)
        if form.action_dim == 0:
            raise ValueError("greedy_gain needs an action part, got a state-only Quadratic (action_dim=0)")
        eig = np.linalg.eigvalsh(form.H_aa)
        if not eig.max() < 0:
            detail = (
                f"the a^2 weight w must be < 0, got {float(form.H_aa[0, 0])!r}"
                if form.action_dim == 1
                else f"its largest eigenvalue is {float(eig.max()):.6g}"
            )
            raise GreedyStepUndefined(
                "greedy step undefined: H_aa (the action block of the quadratic form) must be negative "
                "definite so that Q(s, .) has a unique maximum over a; " + detail + " (docs/errata.md item 24)"
            )
        return np.linalg.solve(form.H_aa, form.H_as)
