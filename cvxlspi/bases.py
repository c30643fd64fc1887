r"""Basis functions for linear Q-functions :math:`Q(s, a) = \phi(s, a)^\top w`.

Every basis is a function of a state and an action (thesis §3.4, eq. 3.29–3.31):

- the *continuous* bases :class:`Polynomial`, :class:`GaussianRBF`, :class:`Laplace` and
  :class:`Quadratic` take the concatenated input :math:`z = [s, a]` (thesis §3.4: "the input x
  should be the vector [s, a]");
- :class:`ActionBlocks` builds a basis for a *discrete* action set from a state-only basis
  :math:`\psi`, :math:`\phi(s, a) = e_a \otimes \psi(s)` (eq. 3.31, docs/errata.md item 27).

Separable structure
-------------------
Every feature of every basis here is a product of a function of the state and a function of
the action (rank one per feature), so

.. math:: \phi(s, a) = \phi^S(s) \odot \phi^A(a) \qquad\text{(row-wise product)},

exposed as :meth:`Basis.state_factor` and :meth:`Basis.action_factor`. :meth:`Basis.q_grid`
uses it to evaluate :math:`Q(s_i, a_j)` on all pairs of ``n`` states and ``m`` actions as
``(state_factor(S) * w) @ action_factor(Acts).T`` — an ``(n, p) @ (p, m)`` product instead of an
``n × m × p`` feature array. This is what the greedy step of policy iteration uses (thesis §6.1.2
maximizes over a grid of 201 actions).

State-only bases
----------------
:class:`Polynomial`, :class:`GaussianRBF` and :class:`Laplace` also serve as functions of the
state alone: build them with ``action_dim=0`` or fit them with ``fit(states)`` (``actions=None``).
A state-only basis is called as ``basis(states)``; passing actions to it is an error (rather than
silently ignoring them). Its :meth:`~Basis.action_factor` is a row of ones. :class:`ActionBlocks`
turns any basis into a state-only copy, so ``ActionBlocks(Laplace(M=10), n_actions=2)`` works.

Dimensions and fitting
----------------------
The split of ``z`` into ``state_dim`` and ``action_dim`` is taken from the constructor arguments
``state_dim=``/``action_dim=`` (one of them suffices when the input dimension is implied by
``bounds`` or ``centers``) or from :meth:`Basis.fit`, which also sets data-dependent defaults
(the Laplace half-widths). ``fit`` returns ``self``; fitted attributes end in ``_``. Using a basis
whose dimensions are unknown, or a :class:`Laplace` without bounds before ``fit``, raises
``ValueError``. Policy iteration should always call ``basis.fit(states, actions)`` on the batch.

Array conventions: ``states`` is ``(n, state_dim)``, continuous ``actions`` ``(n, action_dim)``;
1-D arrays are accepted as one column when that dimension is 1. Discrete actions
(:class:`ActionBlocks`) are ``(n,)`` integers in ``[0, n_actions)``. All outputs are float64.

References
----------
Thesis "Regularized Least-squares Policy Iteration", §3.4 (eq. 3.29–3.35), §6.1.1 (eq. 6.3),
§6.1.2; docs/errata.md items 16, 17, 24 and 27. A. Solin and S. Särkkä, "Hilbert space methods for
reduced-rank Gaussian process regression", Statistics and Computing 30 (2020).
"""

from __future__ import annotations

import copy
import itertools
import math
import numbers
import warnings
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_matrix,
    check_positive_float,
    check_vector,
)

__all__ = [
    "Basis",
    "Polynomial",
    "GaussianRBF",
    "Laplace",
    "Quadratic",
    "QuadraticForm",
    "ActionBlocks",
    "GreedyStepUndefined",
    "BASIS_TYPES",
    "register_basis",
    "basis_to_dict",
    "basis_from_dict",
]

#: basis classes known to :func:`basis_from_dict`, by the ``"type"`` name of their dicts
BASIS_TYPES: dict = {}


def register_basis(cls):
    """Class decorator: make a :class:`Basis` subclass loadable by :func:`basis_from_dict`.

    The class implements ``to_dict()`` (a JSON-able dict with ``"type": cls.__name__`` and its
    fitted state) and the class method ``from_dict(d)`` (its inverse).
    """
    BASIS_TYPES[cls.__name__] = cls
    return cls


def basis_to_dict(basis) -> dict:
    """A JSON-able description of a registered basis, fitted state included (``basis.to_dict()``).

    Parameters
    ----------
    basis : Basis
        An instance of a type registered with :func:`register_basis`.

    Returns
    -------
    dict
        Plain JSON types; ``d["type"]`` names the class.

    Raises
    ------
    TypeError
        A basis whose type is not registered.
    """
    if not isinstance(basis, Basis) or type(basis).__name__ not in BASIS_TYPES:
        raise TypeError(f"cannot serialise a basis of type {type(basis).__name__} (known: {sorted(BASIS_TYPES)}; "
                        "register a Basis subclass with @register_basis)")
    return basis.to_dict()


def basis_from_dict(d):
    """Inverse of :func:`basis_to_dict`: a named ``ValueError`` for anything malformed.

    Parameters
    ----------
    d : dict
        A description from :func:`basis_to_dict` (e.g. read back from JSON).

    Returns
    -------
    Basis
        A new basis of the registered type ``d["type"]``, in the saved (fitted) state.

    Raises
    ------
    ValueError
        ``d`` is not a dict, names an unknown type, lacks a key or holds a bad value.
    """
    if not isinstance(d, dict):
        raise ValueError(f"a basis description must be a dict, got {type(d).__name__}")
    kind = d.get("type")
    cls = BASIS_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown basis type {kind!r} (known: {sorted(BASIS_TYPES)})")
    try:
        return cls.from_dict(d)
    except KeyError as exc:
        raise ValueError(f"basis description (type {kind!r}) lacks the key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"basis description (type {kind!r}) is malformed: {exc}") from None


def _json_array(x, name: str) -> np.ndarray:
    """A saved list of numbers as a float array (named error for anything else)."""
    if isinstance(x, bool) or not isinstance(x, (list, numbers.Real)):
        raise ValueError(f"{name} must be a list of numbers, got {type(x).__name__}")
    try:
        arr = np.asarray(x)
    except (ValueError, TypeError, RecursionError) as exc:
        raise ValueError(f"{name} must be a rectangular (nested) list of numbers: {exc}") from None
    real = np.issubdtype(arr.dtype, np.number) and not np.issubdtype(arr.dtype, np.complexfloating)
    if arr.dtype == object or not real:
        raise ValueError(f"{name} must be a (nested) list of real numbers, got dtype {arr.dtype}")
    return arr.astype(np.float64)


class GreedyStepUndefined(ValueError):
    """The greedy action is undefined: Q(s, ·) has no unique maximum (e.g. H_aa not negative definite).

    Raised by :meth:`Quadratic.greedy_gain` (and re-exported as
    :class:`cvxlspi.greedy.GreedyStepUndefined`); a ``ValueError`` subclass, so code that
    catches ``ValueError`` keeps working.
    """


def _fmt(values) -> str:
    """Short list formatting for reprs: ``[4.4, 3.3]``."""
    return "[" + ", ".join(f"{float(v):.4g}" for v in np.ravel(values)) + "]"


def _var_names(state_dim: int, action_dim: int) -> list[str]:
    """Input names ``s``/``a`` in 1-D, ``s0, s1, ...``/``a0, ...`` otherwise."""
    s = ["s"] if state_dim == 1 else [f"s{i}" for i in range(state_dim)]
    a = ["a"] if action_dim == 1 else [f"a{i}" for i in range(action_dim)]
    return s + a


def _check_dim_arg(value, name: str, minimum: int):
    return None if value is None else check_int(value, name, minimum=minimum)


class Basis:
    r"""Base class of all bases: :math:`\phi(s, a) = \phi^S(s) \odot \phi^A(a)`.

    Subclasses implement the direct (joint) evaluation ``_features(Z)`` on ``z = [s, a]``,
    ``_state_factor(S)``, ``_action_factor(A)``, ``_feature_names()``, ``_params_repr()`` and,
    if needed, ``_fit_data(S, A)`` and ``_implied_input_dim()``.

    Attributes
    ----------
    constant : bool
        Whether the first feature is the constant 1 (thesis eq. 3.30).
    state_dim_, action_dim_ : int
        Set by :meth:`fit`.
    """

    #: discrete-action basis (integer actions); only :class:`ActionBlocks`.
    discrete = False

    def __init__(self, *, constant: bool = True, state_dim=None, action_dim=None):
        if not isinstance(constant, (bool, np.bool_)):
            raise TypeError(f"constant must be a bool, got {type(constant).__name__} {constant!r}")
        self.constant = bool(constant)
        self._state_dim_arg = _check_dim_arg(state_dim, "state_dim", 1)
        self._action_dim_arg = _check_dim_arg(action_dim, "action_dim", 0)
        self._check_dims_consistent()

    # ------------------------------------------------------------------ (de)serialisation
    def _saved_dims(self) -> dict:
        dims = self._dims()
        ds, da = (None, None) if dims is None else dims
        return {"state_dim": ds, "action_dim": da}

    def to_dict(self) -> dict:
        """A JSON-able description, fitted state included (inverse: :meth:`from_dict`)."""
        raise TypeError(f"{type(self).__name__} does not implement to_dict (register it with @register_basis)")

    @classmethod
    def from_dict(cls, d: dict) -> Basis:
        """Rebuild a basis from :meth:`to_dict` (on :class:`Basis`: any registered type)."""
        return basis_from_dict(d)

    # ------------------------------------------------------------------ hooks
    def _implied_input_dim(self) -> int | None:
        """Input dimension d of z implied by the parameters (bounds, centers), if any."""
        return None

    def _needs_data(self) -> bool:
        """True if evaluation needs :meth:`fit` for something other than dimensions."""
        return False

    def _fit_data(self, S: np.ndarray, A: np.ndarray | None) -> None:
        """Set data-dependent fitted attributes (default: nothing)."""

    def _features(self, Z: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _state_factor(self, S: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _action_factor(self, A: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _feature_names(self) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _count(self, d: int) -> int:  # pragma: no cover - abstract
        """Number of features for input dimension d."""
        raise NotImplementedError

    def _params_repr(self) -> str:  # pragma: no cover - abstract
        raise NotImplementedError

    # ------------------------------------------------------------- dimensions
    def _check_dims_consistent(self) -> None:
        d = self._implied_input_dim()
        ds, da = self._state_dim_arg, self._action_dim_arg
        if d is not None and ds is not None and da is not None and ds + da != d:
            raise ValueError(
                f"state_dim + action_dim must equal the input dimension {d} implied by the "
                f"parameters, got state_dim={ds}, action_dim={da}"
            )
        if d is not None and ds is not None and ds > d:
            raise ValueError(f"state_dim must be <= the input dimension {d}, got {ds}")
        if d is not None and da is not None and da >= d:
            raise ValueError(f"action_dim must be < the input dimension {d}, got {da}")

    def _arg_dims(self) -> tuple[int | None, int | None]:
        """(state_dim, action_dim) from the constructor (and the implied input dimension)."""
        ds, da = self._state_dim_arg, self._action_dim_arg
        d = self._implied_input_dim()
        if d is not None:
            if ds is None and da is not None:
                ds = d - da
            elif da is None and ds is not None:
                da = d - ds
        return ds, da

    def _dims(self) -> tuple[int, int] | None:
        """(state_dim, action_dim) if known, else None."""
        if hasattr(self, "state_dim_"):
            return self.state_dim_, self.action_dim_
        ds, da = self._arg_dims()
        if ds is None or da is None:
            return None
        return ds, da

    @property
    def state_dim(self) -> int | None:
        """Dimension of the state part of the input (None until known)."""
        dims = self._dims()
        return None if dims is None else dims[0]

    @property
    def action_dim(self) -> int | None:
        """Dimension of the action part of the input; 0 for a state-only basis (None until known)."""
        dims = self._dims()
        return None if dims is None else dims[1]

    @property
    def input_dim(self) -> int | None:
        """Dimension d of z = [s, a] (None until known)."""
        dims = self._dims()
        if dims is not None:
            return dims[0] + dims[1]
        return self._implied_input_dim()

    @property
    def n_features(self) -> int:
        """Number of features p (columns of ``basis(states, actions)``)."""
        d = self.input_dim
        if d is None:
            raise ValueError(
                f"{type(self).__name__}.n_features is unknown: the input dimension is not set; "
                "call fit(states, actions) first or pass state_dim= and action_dim="
            )
        return self._count(d)

    @property
    def feature_names(self) -> list[str]:
        """Human-readable name of each feature, e.g. ``['1', 's^2', 'a^2', 's*a']``."""
        self._ready()
        return self._feature_names()

    def _ready(self) -> tuple[int, int]:
        dims = self._dims()
        if dims is None:
            raise ValueError(
                f"{self!r} is not fitted: state_dim/action_dim are unknown; "
                "call fit(states, actions) first or pass state_dim= and action_dim="
            )
        if self._needs_data() and not hasattr(self, "state_dim_"):
            raise ValueError(f"{self!r} is not fitted: {self._needs_data_reason()}; call fit(states, actions) first")
        return dims

    def _needs_data_reason(self) -> str:  # pragma: no cover - overridden where used
        return "it has data-dependent parameters"

    # ---------------------------------------------------------------- checks
    def _check_states(self, states, ds: int | None, *, allow_empty: bool = True) -> np.ndarray:
        return check_matrix(states, "states", n_cols=ds, cols_label="state_dim", allow_empty=allow_empty)

    def _check_actions(self, actions, da: int, n_rows: int | None) -> np.ndarray | None:
        if da == 0:
            if actions is not None:
                raise ValueError(
                    f"actions must be None for a state-only basis (action_dim=0), got "
                    f"{type(actions).__name__} of shape {np.shape(actions)}"
                )
            return None
        if actions is None:
            raise ValueError(f"actions must be an array of shape (n, {da}) (action_dim), got None")
        return check_matrix(actions, "actions", n_cols=da, n_rows=n_rows, cols_label="action_dim")

    def _check_w(self, w) -> np.ndarray:
        return check_vector(w, "w", length=self.n_features)

    # ------------------------------------------------------------- public API
    def fit(self, states, actions=None) -> Basis:
        """Set the dimensions and data-dependent defaults from a batch; return ``self``.

        Parameters
        ----------
        states : array_like, shape (n, state_dim)
            States of the batch (n >= 1).
        actions : array_like, shape (n, action_dim), or None
            Actions of the batch. ``None`` makes the basis state-only (``action_dim_ = 0``).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            If the shapes disagree with the constructor's ``state_dim``/``action_dim`` or with
            ``bounds``/``centers``, the batch is empty, or holds NaN/inf.
        """
        ds_arg, da_arg = self._arg_dims()
        S = self._check_states(states, ds_arg, allow_empty=False)
        if actions is None:
            if da_arg not in (None, 0):
                raise ValueError(
                    f"actions must be an array of shape (n, {da_arg}) (action_dim), got None; "
                    "a state-only fit needs action_dim=0"
                )
            A = None
        else:
            if da_arg == 0:
                raise ValueError(
                    f"actions must be None for a state-only basis (action_dim=0), got shape {np.shape(actions)}"
                )
            A = check_matrix(actions, "actions", n_cols=da_arg, n_rows=S.shape[0], cols_label="action_dim")
        ds, da = S.shape[1], (0 if A is None else A.shape[1])
        d = self._implied_input_dim()
        if d is not None and ds + da != d:
            raise ValueError(
                f"states and actions must have {d} columns in total (the input dimension implied by "
                f"the parameters), got state_dim={ds} + action_dim={da} = {ds + da}"
            )
        self._fit_data(S, A)
        self.state_dim_, self.action_dim_ = ds, da
        return self

    def __call__(self, states, actions=None) -> np.ndarray:
        """Feature matrix Φ with rows φ(s_i, a_i).

        Parameters
        ----------
        states : array_like, shape (n, state_dim)
        actions : array_like, shape (n, action_dim); None for a state-only basis

        Returns
        -------
        ndarray, shape (n, n_features), float64
        """
        ds, da = self._ready()
        S = self._check_states(states, ds)
        A = self._check_actions(actions, da, S.shape[0])
        return self._evaluate(S, A)

    def _evaluate(self, S, A) -> np.ndarray:
        Z = S if A is None else np.hstack([S, A])
        return self._features(Z)

    def state_factor(self, states) -> np.ndarray:
        r"""State factor :math:`\phi^S(s)`, shape (n, n_features), with φ(s, a) = φ^S(s) ⊙ φ^A(a)."""
        ds, _ = self._ready()
        return self._state_factor(self._check_states(states, ds))

    def action_factor(self, actions) -> np.ndarray:
        r"""Action factor :math:`\phi^A(a)`, shape (m, n_features), with φ(s, a) = φ^S(s) ⊙ φ^A(a).

        For a state-only basis (``action_dim = 0``) pass ``None``; the result is one row of ones.
        """
        ds, da = self._ready()
        if da == 0:
            self._check_actions(actions, 0, None)
            return np.ones((1, self.n_features))
        return self._action_factor(self._check_actions(actions, da, None))

    def q_grid(self, w, states, actions) -> np.ndarray:
        r"""Q-values on all (state, action) pairs, :math:`Q_{ij} = \phi(s_i, a_j)^\top w`.

        Computed as ``(state_factor(states) * w) @ action_factor(actions).T``: cost O((n + m)p + nmp)
        flops and O((n + m)p) memory; no ``n × m × p`` array is formed.

        Parameters
        ----------
        w : array_like, shape (n_features,)
        states : array_like, shape (n, state_dim)
        actions : array_like, shape (m, action_dim) (the candidate actions, e.g. a grid)

        Returns
        -------
        ndarray, shape (n, m)
        """
        w = self._check_w(w)
        return (self.state_factor(states) * w) @ self.action_factor(actions).T

    def __repr__(self) -> str:
        try:
            tail = f" [{self.n_features} features]"
        except ValueError:
            tail = " [unfitted]"
        return f"{type(self).__name__}({self._params_repr()}){tail}"

    def _dims_repr(self) -> str:
        parts = []
        if self._state_dim_arg is not None:
            parts.append(f", state_dim={self._state_dim_arg}")
        if self._action_dim_arg is not None:
            parts.append(f", action_dim={self._action_dim_arg}")
        return "".join(parts)

    def _as_state_basis(self) -> Basis:
        """A copy of this basis used as a function of the state alone (action_dim = 0)."""
        dims = self._dims()
        if dims is not None and dims[1] != 0:
            raise ValueError(
                f"state_basis must be a state-only basis (action_dim=0), got {self!r} with action_dim={dims[1]}"
            )
        new = copy.deepcopy(self)
        new._action_dim_arg = 0
        new._check_dims_consistent()
        return new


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


# ---------------------------------------------------------------------------
# Gaussian RBFs
# ---------------------------------------------------------------------------
def _check_box(low, high) -> tuple[np.ndarray, np.ndarray]:
    lo = check_vector(low, "low")
    hi = check_vector(high, "high")
    if lo.size != hi.size:
        if lo.size == 1:
            lo = np.full(hi.size, lo[0])
        elif hi.size == 1:
            hi = np.full(lo.size, hi[0])
        else:
            raise ValueError(f"low and high must have the same length, got {lo.size} and {hi.size}")
    if np.any(hi <= lo):
        j = int(np.flatnonzero(hi <= lo)[0])
        raise ValueError(f"high must be > low in every dimension, got low[{j}]={float(lo[j])!r}, "
                         f"high[{j}]={float(hi[j])!r}")
    return lo, hi


@register_basis
class GaussianRBF(Basis):
    r"""Gaussian radial basis functions on :math:`z = [s, a]` (thesis §3.4.2, eq. 3.34).

    .. math:: \phi_j(z) = \exp\Big(-\sum_{i=1}^d \frac{(z_i - c_{ji})^2}{2\,\ell_i^2}\Big),

    with ``width`` :math:`\ell` a scalar (isotropic, :math:`\exp(-\|z-c_j\|^2/(2\ell^2))`) or a
    vector of per-dimension widths (axis-aligned; useful because states and actions have
    different ranges, thesis §6.1.2). The thesis' :math:`\exp(-\|x-\mu\|^2/l)` is the scalar case
    with :math:`l = 2\ell^2`. Features: the constant (optional) then one per center, in the
    order of ``centers``.

    Default width (``width=None``; the thesis gives no rule): per dimension, the side of the
    box spanned by the centers divided by :math:`n_c^{1/d}` — the typical spacing of ``n_c``
    centers spread over a d-dimensional box. :meth:`uniform` and :meth:`grid` use the box
    ``[low, high]`` instead (for :meth:`grid`, the exact grid spacing). A dimension in which all
    centers coincide gets width 1.

    Parameters
    ----------
    centers : array_like, shape (n_centers, d) (or (n_centers,) for d = 1)
    width : float or array_like of shape (d,), optional
        Strictly positive.
    constant : bool, default True
    state_dim, action_dim : int, optional
        Split of z; one is enough (d is known from ``centers``). Otherwise set by :meth:`fit`.

    Attributes
    ----------
    centers : ndarray (n_centers, d)
    width : ndarray (d,)
        Per-dimension widths actually used.
    """

    def to_dict(self) -> dict:
        """A JSON-able description (centers, widths, constant and dimensions); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        return {"type": "GaussianRBF", "centers": self.centers.tolist(), "width": self.width.tolist(),
                "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> GaussianRBF:
        return cls(_json_array(d["centers"], "centers"), _json_array(d["width"], "width"), d["constant"],
                   state_dim=d["state_dim"], action_dim=d["action_dim"])

    def __init__(self, centers, width=None, constant: bool = True, *, state_dim=None, action_dim=None):
        C = check_matrix(centers, "centers", allow_empty=False)
        self.centers = C
        d = C.shape[1]
        if width is None:
            span = C.max(axis=0) - C.min(axis=0)
            w = span / C.shape[0] ** (1.0 / d)
            self.width = np.where(w > 0, w, 1.0)
        else:
            # a scalar is broadcast (isotropic); a vector must have length d
            self.width = check_positive_float(width, "width", length=d)
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)

    @classmethod
    def uniform(
        cls,
        n_centers: int,
        low,
        high,
        width=None,
        seed: int | None = None,
        constant: bool = True,
        *,
        state_dim=None,
        action_dim=None,
    ) -> GaussianRBF:
        """Centers drawn uniformly in the box ``[low, high]`` (thesis §6.1.2).

        The thesis' 1-D LQR uses states in [−8, 8] and actions in [−4, 4]:
        ``GaussianRBF.uniform(100, low=[-8, -4], high=[8, 4], seed=0)``.
        Default width: ``(high − low) / n_centers ** (1/d)`` per dimension.
        """
        n_centers = check_int(n_centers, "n_centers", minimum=1)
        lo, hi = _check_box(low, high)
        rng = np.random.default_rng(seed)
        C = rng.uniform(lo, hi, size=(n_centers, lo.size))
        if width is None:
            width = (hi - lo) / n_centers ** (1.0 / lo.size)
        return cls(C, width, constant, state_dim=state_dim, action_dim=action_dim)

    @classmethod
    def grid(
        cls,
        n_per_dim,
        low,
        high,
        width=None,
        constant: bool = True,
        *,
        state_dim=None,
        action_dim=None,
    ) -> GaussianRBF:
        """Centers on a regular grid over ``[low, high]`` (endpoints included), C order.

        ``n_per_dim`` is an int (same in every dimension) or one int per dimension.
        Default width: the grid spacing ``(high − low) / (n − 1)`` per dimension
        (``high − low`` if n = 1).
        """
        lo, hi = _check_box(low, high)
        if isinstance(n_per_dim, numbers.Integral) and not isinstance(n_per_dim, bool):
            counts = [check_int(n_per_dim, "n_per_dim", minimum=1)] * lo.size
        else:
            counts = [check_int(k, "n_per_dim", minimum=1) for k in n_per_dim]
            if len(counts) != lo.size:
                raise ValueError(f"n_per_dim must have length {lo.size} (as low/high), got {len(counts)}")
        axes = [np.linspace(lo[i], hi[i], counts[i]) for i in range(lo.size)]
        C = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, lo.size)
        if width is None:
            width = np.array([(hi[i] - lo[i]) / max(counts[i] - 1, 1) for i in range(lo.size)])
        return cls(C, width, constant, state_dim=state_dim, action_dim=action_dim)

    @property
    def n_centers(self) -> int:
        return self.centers.shape[0]

    def _implied_input_dim(self):
        return self.centers.shape[1]

    def _count(self, d):
        return self.n_centers + int(self.constant)

    def _gauss(self, X: np.ndarray, cols: slice) -> np.ndarray:
        C = self.centers[:, cols]
        w = self.width[cols]
        r2 = np.zeros((X.shape[0], C.shape[0]))
        for j in range(X.shape[1]):  # loop over input dimensions only
            r2 += ((X[:, j : j + 1] - C[None, :, j]) / w[j]) ** 2
        out = np.exp(-0.5 * r2)
        if self.constant:
            out = np.hstack([np.ones((X.shape[0], 1)), out])
        return out

    def _features(self, Z):
        return self._gauss(Z, slice(None))

    def _state_factor(self, S):
        ds, _ = self._dims()
        return self._gauss(S, slice(0, ds))

    def _action_factor(self, A):
        ds, _ = self._dims()
        return self._gauss(A, slice(ds, None))

    def _feature_names(self):
        return (["1"] if self.constant else []) + [f"rbf{j}" for j in range(self.n_centers)]

    def _params_repr(self):
        return f"n_centers={self.n_centers}, width={_fmt(self.width)}, constant={self.constant}{self._dims_repr()}"


# ---------------------------------------------------------------------------
# Laplace (Hilbert-space / Dirichlet-Laplacian eigenfunction) basis
# ---------------------------------------------------------------------------
@register_basis
class Laplace(Basis):
    r"""Laplace-operator eigenfunctions on the box :math:`\prod_j [-L_j, L_j]` (thesis §3.4.3, docs/errata.md item 16).

    .. math::

        \phi_k(z) = \prod_{j=1}^{d} L_j^{-1/2} \sin\Big(\frac{\pi k_j (z_j + L_j)}{2 L_j}\Big),
        \qquad k \in \{1, \dots, M\}^d, \qquad
        \lambda_k = \sum_{j=1}^d \Big(\frac{\pi k_j}{2 L_j}\Big)^2,

    with the product over **all** d inputs of z = [s, a] (the thesis' (3.35) stops at d − 1,
    docs/errata.md item 16). :math:`M^d` functions plus the optional constant (eq. 3.30): M = 20 on the 1-D
    LQR's (s, a) gives 401 features. Ordering: the constant, then k in C order over the inputs
    (the last input's index varies fastest): ``(1,1), (1,2), ..., (1,M), (2,1), ...``.

    The functions vanish at :math:`z_j = \pm L_j` and are orthonormal on the box; outside it the
    formula is evaluated as is (no clipping): the sines continue periodically (period
    :math:`4L_j`, odd reflection at :math:`\pm L_j`), so Q-values outside the box are echoes of
    the values inside and mean nothing. In particular a greedy action grid that extends
    beyond the fitted action bounds can pick spurious maxima. Evaluating (``__call__``,
    ``state_factor``, ``action_factor``, ``q_grid``) at inputs with :math:`|z_j| > L_j` by more
    than :attr:`OUTSIDE_RTOL` (relative) emits one ``UserWarning`` per call; in-range data are
    silent. :math:`\lambda_k` are the eigenvalues of
    :math:`-\Delta` (Dirichlet); they matter only for spectral weighting / GP priors (Solin &
    Särkkä 2020). Evaluated via per-dimension sine tables combined by row-wise Kronecker
    (Khatri–Rao) products.

    Parameters
    ----------
    M : int >= 1
        Resolution (frequencies per input).
    bounds : array_like of shape (d,), optional
        Half-widths :math:`L_j > 0`. Default: set by :meth:`fit` to ``1.1 · max_i |z_ij|`` per input
        (thesis §6.1.2, docs/errata.md item 16).
    constant : bool, default True
    state_dim, action_dim : int, optional
        Split of z; otherwise set by :meth:`fit`.

    Attributes
    ----------
    bounds_ : ndarray (d,)
        Half-widths in use (after :meth:`fit`, or the given ``bounds``).
    """

    #: margin of the default bounds over the data (thesis §6.1.2)
    BOUNDS_MARGIN = 1.1
    #: inputs beyond ``bounds * (1 + OUTSIDE_RTOL)`` trigger a UserWarning (the sines are periodic)
    OUTSIDE_RTOL = 0.01

    def to_dict(self) -> dict:
        """A JSON-able description (M, the fitted bounds or None, constant and dimensions); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        L = self._L()
        return {"type": "Laplace", "M": self.M, "bounds": None if L is None else np.asarray(L).tolist(),
                "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> Laplace:
        bounds = None if d["bounds"] is None else _json_array(d["bounds"], "bounds")
        return cls(d["M"], bounds, d["constant"], state_dim=d["state_dim"], action_dim=d["action_dim"])

    def __init__(self, M: int, bounds=None, constant: bool = True, *, state_dim=None, action_dim=None):
        self.M = check_int(M, "M", minimum=1)
        self.bounds = None if bounds is None else check_positive_float(bounds, "bounds")
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)

    # -- dimensions / fitting
    def _implied_input_dim(self):
        return None if self.bounds is None else self.bounds.size

    def _needs_data(self):
        return self.bounds is None

    def _needs_data_reason(self):
        return "bounds=None are set from the data"

    def _fit_data(self, S, A):
        Z = S if A is None else np.hstack([S, A])
        if self.bounds is not None:
            self.bounds_ = self.bounds.copy()
            return
        L = self.BOUNDS_MARGIN * np.abs(Z).max(axis=0)
        if np.any(L <= 0):
            j = int(np.flatnonzero(L <= 0)[0])
            raise ValueError(
                f"input column {j} of [states, actions] is identically 0, so the default bound "
                f"1.1*max|x| would be 0; pass bounds explicitly (bounds must be > 0)"
            )
        self.bounds_ = L

    def _L(self) -> np.ndarray:
        return self.bounds_ if hasattr(self, "bounds_") else self.bounds

    def _count(self, d):
        return self.M**d + int(self.constant)

    # -- evaluation
    def _table(self, x: np.ndarray, L: float) -> np.ndarray:
        """(n, M) sine table L^{-1/2} sin(pi k (x + L) / (2L)), k = 1..M."""
        k = np.arange(1, self.M + 1)
        return np.sin(np.outer((x + L) * (np.pi / (2.0 * L)), k)) / np.sqrt(L)

    def _khatri_rao(self, X: np.ndarray, L: np.ndarray) -> np.ndarray:
        """Row-wise Kronecker product of the per-column tables: (n, M**X.shape[1])."""
        out = np.ones((X.shape[0], 1))
        for j in range(X.shape[1]):
            out = (out[:, :, None] * self._table(X[:, j], L[j])[:, None, :]).reshape(X.shape[0], -1)
        return out

    def _warn_outside(self, X: np.ndarray, L: np.ndarray, offset: int = 0, stacklevel: int = 4) -> bool:
        """One UserWarning if some |X[:, j]| exceeds L[j] by more than OUTSIDE_RTOL; True if warned."""
        if X.size == 0 or X.shape[1] == 0:
            return False
        top = np.abs(X).max(axis=0)  # vectorised, O(n d)
        over = top > L * (1.0 + self.OUTSIDE_RTOL)
        if not over.any():
            return False
        j = int(np.flatnonzero(over)[0])
        warnings.warn(
            f"Laplace basis evaluated outside its bounds: input column {offset + j} of [states, actions] "
            f"reaches |z| = {float(top[j]):.4g} > L = {float(L[j]):.4g}; the sine features continue "
            "periodically outside [-L, L], so Q-values there are meaningless (a greedy grid beyond the "
            "bounds can pick spurious maxima). Refit on data covering the range or pass larger bounds.",
            UserWarning,
            stacklevel=stacklevel,
        )
        return True

    def _evaluate(self, S, A) -> np.ndarray:
        Z = S if A is None else np.hstack([S, A])
        self._warn_outside(Z, self._L())
        return self._features(Z)

    def _with_constant(self, F: np.ndarray) -> np.ndarray:
        return np.hstack([np.ones((F.shape[0], 1)), F]) if self.constant else F

    def _features(self, Z):
        return self._with_constant(self._khatri_rao(Z, self._L()))

    def _state_factor(self, S):
        ds, da = self._dims()
        self._warn_outside(S, self._L()[:ds])
        F = self._khatri_rao(S, self._L()[:ds])
        return self._with_constant(np.repeat(F, self.M**da, axis=1))

    def _action_factor(self, A):
        ds, da = self._dims()
        self._warn_outside(A, self._L()[ds:], offset=ds)
        F = self._khatri_rao(A, self._L()[ds:])
        return self._with_constant(np.tile(F, (1, self.M**ds)))

    def q_grid(self, w, states, actions) -> np.ndarray:
        """As :meth:`Basis.q_grid`, using the low-rank form ``w0 + Ψ_S W Ψ_Aᵀ`` (W = w reshaped
        to (M**state_dim, M**action_dim)); same values, O(n M^ds M^da + n m M^da) flops.

        States or candidate actions outside the bounds :math:`[-L_j, L_j]` (by more than
        :attr:`OUTSIDE_RTOL`) give meaningless, periodically continued Q-values; a ``UserWarning``
        is emitted once per call. Keep greedy action grids inside the fitted action bounds.
        """
        w = self._check_w(w)
        ds, da = self._ready()
        if da == 0:
            return super().q_grid(w, states, actions)
        S = self._check_states(states, ds)
        A = self._check_actions(actions, da, None)
        L = self._L()
        if not self._warn_outside(S, L[:ds], stacklevel=3):  # at most one warning per call
            self._warn_outside(A, L[ds:], offset=ds, stacklevel=3)
        w0, W = (w[0], w[1:]) if self.constant else (0.0, w)
        W = W.reshape(self.M**ds, self.M**da)
        return w0 + (self._khatri_rao(S, L[:ds]) @ W) @ self._khatri_rao(A, L[ds:]).T

    # -- spectral information
    @property
    def multi_indices(self) -> np.ndarray:
        """Integer (n_features, d): the frequency vector k of each feature; the constant gets k = 0."""
        ds, da = self._ready()
        d = ds + da
        K = np.stack(np.meshgrid(*[np.arange(1, self.M + 1)] * d, indexing="ij"), axis=-1).reshape(-1, d)
        return np.vstack([np.zeros((1, d), dtype=int), K]) if self.constant else K

    @property
    def eigenvalues(self) -> np.ndarray:
        r"""Eigenvalues :math:`\lambda_k = \sum_j (\pi k_j / (2L_j))^2` aligned with the features.

        Shape (n_features,); the constant feature (if any) gets 0.
        """
        K = self.multi_indices
        lam = ((np.pi * K / (2.0 * self._L())) ** 2).sum(axis=1)
        return lam

    def _feature_names(self):
        K = self.multi_indices
        rows = K[1:] if self.constant else K
        names = ["phi(" + ",".join(str(int(v)) for v in k) + ")" for k in rows]
        return (["1"] if self.constant else []) + names

    def _params_repr(self):
        L = self._L()
        b = "None" if L is None else _fmt(L)
        return f"M={self.M}, bounds={b}, constant={self.constant}{self._dims_repr()}"


# ---------------------------------------------------------------------------
# Discrete actions
# ---------------------------------------------------------------------------
@register_basis
class ActionBlocks(Basis):
    r"""Basis for a finite action set :math:`\{0, \dots, n_a - 1\}` (thesis eq. 3.31, docs/errata.md item 27).

    .. math:: \phi(s, a) = e_a \otimes \psi(s) =
              \big(\psi(s)\mathbb 1_{a=0},\ \dots,\ \psi(s)\mathbb 1_{a=n_a-1}\big),

    one block of the state features ψ per action, so ``n_features = n_actions * k``. With a
    state basis that has a constant, every block has its own constant (thesis (3.30)–(3.31),
    docs/errata.md item 17): ``ActionBlocks(Laplace(M=10), 2)`` on a 2-d state has 2·(10²+1) = 202 features,
    M = 20 gives 802. Feature ``a * k + i`` is feature i of ψ in the block of action a.

    Separable form: ``state_factor(s)`` is ψ(s) tiled n_actions times and
    ``action_factor(a)`` is the one-hot block indicator (ones on block a), so
    ``basis(s, a) == state_factor(s) * action_factor(a)``.

    Parameters
    ----------
    state_basis : Basis
        A basis of the state alone. A copy is stored and used with ``action_dim=0`` (a basis
        built or fitted with a non-zero action part is rejected). :meth:`fit` fits that copy.
    n_actions : int >= 1

    Notes
    -----
    ``actions`` are integer arrays of shape (n,) (or (n, 1)); float arrays holding exact integers
    are accepted. ``action_dim`` is reported as 1 (one discrete action component).
    """

    discrete = True

    def to_dict(self) -> dict:
        """A JSON-able description (n_actions and the state basis's own description); inverse: :meth:`from_dict`.

        Returns
        -------
        dict
            ``{"type": ..., ...}`` of plain JSON types, as :func:`basis_to_dict`.
        """
        return {"type": "ActionBlocks", "n_actions": self.n_actions, "state_basis": basis_to_dict(self.state_basis)}

    @classmethod
    def from_dict(cls, d: dict) -> ActionBlocks:
        inner = d["state_basis"]
        if isinstance(inner, dict) and inner.get("type") == "ActionBlocks":
            raise ValueError("the state_basis of ActionBlocks cannot itself be ActionBlocks")
        return cls(basis_from_dict(inner), d["n_actions"])

    def __init__(self, state_basis: Basis, n_actions: int):
        if not isinstance(state_basis, Basis) or isinstance(state_basis, ActionBlocks):
            raise TypeError(
                "state_basis must be a Basis of the state (Laplace, GaussianRBF, Polynomial, ...), "
                f"got {type(state_basis).__name__}"
            )
        self.n_actions = check_int(n_actions, "n_actions", minimum=1)
        self.state_basis = state_basis._as_state_basis()
        self.constant = self.state_basis.constant
        self._state_dim_arg = self.state_basis._state_dim_arg
        self._action_dim_arg = 1

    def _dims(self):
        ds = self.state_basis.state_dim
        return None if ds is None else (ds, 1)

    def _implied_input_dim(self):
        return None

    @property
    def n_features(self) -> int:
        return self.n_actions * self.state_basis.n_features

    @property
    def n_state_features(self) -> int:
        """k, the number of state features per block."""
        return self.state_basis.n_features

    def _ready(self):
        self.state_basis._ready()
        return self._dims()

    def _check_actions(self, actions, da, n_rows):
        if actions is None:
            raise ValueError(f"actions must be an integer array of shape (n,) with values in [0, {self.n_actions}), "
                             "got None")
        try:
            arr = np.asarray(actions)
        except Exception as exc:
            raise TypeError(f"actions must be an integer array, got {type(actions).__name__}: {exc}") from None
        if arr.ndim == 2 and arr.shape[1] == 1:
            arr = arr[:, 0]
        if arr.ndim != 1:
            raise ValueError(f"actions must have shape (n,) (discrete action indices), got shape {arr.shape}")
        if n_rows is not None and arr.shape[0] != n_rows:
            raise ValueError(f"actions must have {n_rows} entries (one per state), got shape {arr.shape}")
        if np.issubdtype(arr.dtype, np.integer):
            idx = arr.astype(np.int64)
        elif np.issubdtype(arr.dtype, np.floating):
            if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
                bad = arr[~np.isfinite(arr) | (arr != np.round(arr))][0]
                raise ValueError(f"actions must be integer action indices, got {float(bad)!r}")
            idx = arr.astype(np.int64)
        else:
            raise TypeError(f"actions must be an integer array, got dtype {arr.dtype}")
        if idx.size and (idx.min() < 0 or idx.max() >= self.n_actions):
            bad = idx[(idx < 0) | (idx >= self.n_actions)][0]
            raise ValueError(f"actions must be in [0, {self.n_actions}) (n_actions={self.n_actions}), got {int(bad)}")
        return idx

    def fit(self, states, actions=None) -> ActionBlocks:
        """Fit the state basis on ``states`` (actions, if given, are only validated); return self."""
        S = check_matrix(states, "states", allow_empty=False)
        if actions is not None:
            self._check_actions(actions, 1, S.shape[0])
        self.state_basis.fit(S, None)
        return self

    def state_features(self, states) -> np.ndarray:
        """ψ(states), shape (n, n_state_features)."""
        return self.state_basis(states)

    def __call__(self, states, actions=None) -> np.ndarray:
        ds, _ = self._ready()
        S = self._check_states(states, ds)
        a = self._check_actions(actions, 1, S.shape[0])
        Psi = self.state_basis._evaluate(S, None)
        n, k = Psi.shape
        out = np.zeros((n, self.n_actions, k))
        out[np.arange(n), a] = Psi
        return out.reshape(n, self.n_actions * k)

    def state_factor(self, states) -> np.ndarray:
        """State factor: ψ(s) tiled ``n_actions`` times.

        Parameters
        ----------
        states : array_like, shape (n, state_dim)
            The states.

        Returns
        -------
        ndarray, shape (n, n_features)
            ``[ψ(s), …, ψ(s)]`` per row, so that ``φ(s, a) = state_factor(s) * action_factor(a)``.
        """
        return np.tile(self.state_features(states), (1, self.n_actions))

    def action_factor(self, actions) -> np.ndarray:
        """Action factor: the one-hot block indicator of each action.

        Parameters
        ----------
        actions : array_like of int, shape (m,) or (m, 1)
            Actions in ``0, …, n_actions − 1``.

        Returns
        -------
        ndarray, shape (m, n_features)
            Ones on the block of action ``a``, zeros elsewhere.
        """
        self._ready()
        a = self._check_actions(actions, 1, None)
        return np.repeat(np.eye(self.n_actions)[a], self.n_state_features, axis=1)

    def q_values(self, w, states) -> np.ndarray:
        """Q(s_i, a) for every action a: ``ψ(S) @ W.T`` with W = w reshaped (n_actions, k).

        Returns
        -------
        ndarray, shape (n, n_actions)
        """
        w = self._check_w(w)
        return self.state_features(states) @ w.reshape(self.n_actions, self.n_state_features).T

    def q_grid(self, w, states, actions=None) -> np.ndarray:
        """Q on all (state, action) pairs; ``actions=None`` means all actions (= :meth:`q_values`)."""
        Q = self.q_values(w, states)
        if actions is None:
            return Q
        return Q[:, self._check_actions(actions, 1, None)]

    def _feature_names(self):
        names = self.state_basis._feature_names()
        return [f"[a={a}] {nm}" for a in range(self.n_actions) for nm in names]

    def __repr__(self) -> str:
        try:
            tail = f" [{self.n_features} features]"
        except ValueError:
            tail = " [unfitted]"
        # the stored copy has action_dim=0 by construction; printing it would only confuse
        shown = copy.copy(self.state_basis)
        shown._action_dim_arg = None
        inner = f"{type(shown).__name__}({shown._params_repr()})"
        return f"ActionBlocks({inner}, n_actions={self.n_actions}){tail}"


# ---------------------------------------------------------------------------
# Fourier (cosine) basis of Konidaris, Osentoski & Thomas (2011)
# ---------------------------------------------------------------------------
@register_basis
class Fourier(Basis):
    r"""Fourier cosine basis on a box (Konidaris, Osentoski & Thomas 2011).

    With every input scaled to the unit interval, :math:`\bar x_j = (x_j - l_j)/(h_j - l_j)`,
    a state basis has one feature per integer frequency vector :math:`c \in \{0, \dots, n\}^{d_s}`:

    .. math:: \phi_c(s) = \cos(\pi\, c^\top \bar s),

    the "full Fourier basis of order n", :math:`(n + 1)^{d_s}` features; :math:`c = 0` is the
    constant. On the input ``[s, a]`` of a continuous action the features are products of a
    state and an action cosine,

    .. math:: \phi_{(c_s, c_a)}(s, a) = \cos(\pi\, c_s^\top \bar s)\,\cos(\pi\, c_a^\top \bar a),

    which keeps every feature a product of a function of s and one of a (the separable
    structure the greedy step uses). Konidaris et al.'s cosine of the concatenated input,
    :math:`\cos(\pi (c_s^\top\bar s + c_a^\top\bar a))`, is not separable. For a discrete
    action set use ``ActionBlocks(Fourier(n), n_actions)``, the usual choice on classic control.

    Parameters
    ----------
    order : int >= 0
        Highest frequency n per input.
    bounds : array_like of shape (d, 2), optional
        ``[low, high]`` of each input of ``z = [s, a]`` (low < high; ``[low, high]`` alone
        for a single input). Default: set by
        :meth:`fit` to the range of the data.
    max_nonzero : int, optional
        Keep only frequency vectors with at most this many non-zero entries (Konidaris et
        al.'s remedy for the :math:`(n+1)^d` growth in high dimensions); None keeps all.
    constant : bool, default True
        Keep the constant feature (c = 0), first.
    state_dim, action_dim : int, optional
        Split of z; otherwise set by :meth:`fit`.

    Attributes
    ----------
    bounds_ : ndarray (d, 2)
        The box in use (after :meth:`fit`, or the given ``bounds``).
    frequencies : ndarray (n_features, d)
        The frequency vectors c, state part then action part, in C order (the last input's
        frequency varies fastest).

    Notes
    -----
    Outside the box the cosines continue as their even reflection about the box faces
    (:math:`\cos(\pi c(1 + \epsilon)) = \cos(\pi c(1 - \epsilon))`), so a state slightly beyond
    the data range gets the features of its mirror image inside; nothing is clipped.

    References
    ----------
    G. Konidaris, S. Osentoski and P. Thomas, "Value function approximation in reinforcement
    learning using the Fourier basis", AAAI 2011.
    """

    def to_dict(self) -> dict:
        """A JSON-able description, fitted box included (inverse: :meth:`from_dict`)."""
        box = self._box()
        return {"type": "Fourier", "order": self.order, "bounds": None if box is None else np.asarray(box).tolist(),
                "max_nonzero": self.max_nonzero, "constant": self.constant, **self._saved_dims()}

    @classmethod
    def from_dict(cls, d: dict) -> Fourier:
        """Rebuild a basis from :meth:`to_dict`."""
        bounds = None if d["bounds"] is None else _json_array(d["bounds"], "bounds")
        return cls(d["order"], bounds, d["max_nonzero"], d["constant"], state_dim=d["state_dim"],
                   action_dim=d["action_dim"])

    def __init__(self, order: int, bounds=None, max_nonzero: int | None = None, constant: bool = True, *,
                 state_dim=None, action_dim=None):
        self.order = check_int(order, "order", minimum=0)
        self.max_nonzero = None if max_nonzero is None else check_int(max_nonzero, "max_nonzero", minimum=1)
        self.bounds = None if bounds is None else self._check_box(bounds, "bounds")
        super().__init__(constant=constant, state_dim=state_dim, action_dim=action_dim)
        if self.order == 0 and not self.constant:
            raise ValueError("order must be >= 1 when constant=False (order 0 has only the constant feature)")

    @staticmethod
    def _check_box(bounds, name: str) -> np.ndarray:
        if np.ndim(bounds) == 1 and np.size(bounds) == 2:  # one input: [low, high]
            bounds = [bounds]
        box = check_matrix(bounds, name, n_cols=2, allow_empty=False)
        if np.any(box[:, 1] <= box[:, 0]):
            j = int(np.flatnonzero(box[:, 1] <= box[:, 0])[0])
            raise ValueError(f"{name} must hold rows [low, high] with low < high, got {box[j].tolist()} in row {j}")
        return box

    # -- dimensions / fitting
    def _implied_input_dim(self):
        return None if self.bounds is None else self.bounds.shape[0]

    def _needs_data(self):
        return self.bounds is None

    def _needs_data_reason(self):
        return "bounds=None are set from the data range"

    def _fit_data(self, S, A):
        if self.bounds is not None:
            self.bounds_ = self.bounds.copy()
            return
        Z = S if A is None else np.hstack([S, A])
        box = np.stack([Z.min(axis=0), Z.max(axis=0)], axis=1)
        if np.any(box[:, 1] <= box[:, 0]):
            j = int(np.flatnonzero(box[:, 1] <= box[:, 0])[0])
            raise ValueError(
                f"input column {j} of [states, actions] is constant ({box[j, 0]!r}), so its range is "
                "empty; pass bounds=[[low, high], ...] explicitly"
            )
        self.bounds_ = box

    def _box(self) -> np.ndarray:
        return self.bounds_ if hasattr(self, "bounds_") else self.bounds

    def _frequencies(self, d: int) -> np.ndarray:
        cache = self.__dict__.setdefault("_freq_cache", {})
        if d not in cache:
            cache[d] = self._make_frequencies(d)
        return cache[d]

    def _make_frequencies(self, d: int) -> np.ndarray:
        grid = np.array(list(itertools.product(range(self.order + 1), repeat=d)), dtype=np.int64).reshape(-1, d)
        keep = np.ones(grid.shape[0], dtype=bool)
        if self.max_nonzero is not None:
            keep &= (grid != 0).sum(axis=1) <= self.max_nonzero
        if not self.constant:
            keep &= grid.any(axis=1)
        return grid[keep]

    def _count(self, d):
        # counted, not enumerated: a huge order must be refusable before any array exists
        kmax = d if self.max_nonzero is None else min(self.max_nonzero, d)
        total = sum(math.comb(d, j) * self.order**j for j in range(kmax + 1))
        return int(total - (0 if self.constant else 1))

    @property
    def frequencies(self) -> np.ndarray:
        """Integer (n_features, d): the frequency vector c of each feature."""
        ds, da = self._ready()
        return self._frequencies(ds + da)

    # -- evaluation
    def _scaled(self, X: np.ndarray, box: np.ndarray) -> np.ndarray:
        return (X - box[:, 0]) / (box[:, 1] - box[:, 0])

    def _cos(self, X: np.ndarray, box: np.ndarray, C: np.ndarray) -> np.ndarray:
        """cos(pi * Xbar @ C.T), shape (n, n_features); a row of ones when there are no inputs."""
        if X.shape[1] == 0:
            return np.ones((X.shape[0], C.shape[0]))
        return np.cos(np.pi * (self._scaled(X, box) @ C.T))

    def _features(self, Z):
        ds, da = self._dims()
        C, box = self._frequencies(ds + da), self._box()
        return self._cos(Z[:, :ds], box[:ds], C[:, :ds]) * self._cos(Z[:, ds:], box[ds:], C[:, ds:])

    def _state_factor(self, S):
        ds, da = self._dims()
        return self._cos(S, self._box()[:ds], self._frequencies(ds + da)[:, :ds])

    def _action_factor(self, A):
        ds, da = self._dims()
        return self._cos(A, self._box()[ds:], self._frequencies(ds + da)[:, ds:])

    def _feature_names(self):
        ds, da = self._dims()

        def cos(c, x):
            return "cos(pi*[" + ",".join(str(int(v)) for v in c) + f"].{x})"

        if da == 0:
            return [cos(c, "s") for c in self.frequencies]
        return [cos(c[:ds], "s") + "*" + cos(c[ds:], "a") for c in self.frequencies]

    def _params_repr(self):
        box = self._box()
        b = "None" if box is None else "[" + ", ".join(_fmt(r) for r in box) + "]"
        extra = "" if self.max_nonzero is None else f", max_nonzero={self.max_nonzero}"
        return f"order={self.order}, bounds={b}{extra}, constant={self.constant}{self._dims_repr()}"


__all__.append("Fourier")
