"""The :class:`Basis` protocol, the registry of basis types and their JSON form."""

from __future__ import annotations

import copy
import numbers

import numpy as np

from cvxlspi._validation import (
    check_int,
    check_matrix,
    check_vector,
)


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

    #: the policy-iteration records up to the failed step, when policy iteration raised it
    history: list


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
        return self._finite(self._evaluate(S, A), S, A)

    def _finite(self, F: np.ndarray, S, A) -> np.ndarray:
        """``F``, or a ``ValueError`` naming the inputs when finite inputs gave non-finite features (overflow)."""
        if not np.isfinite(F).all():
            i = int(np.flatnonzero(~np.isfinite(F).all(axis=1))[0])
            z = S[i] if A is None else np.concatenate([S[i], np.ravel(A[i])])
            raise ValueError(f"the {type(self).__name__} features of the states (and actions) overflow: row {i}, "
                             f"input {np.array2string(z, precision=3)}, gives non-finite features; rescale the "
                             "states or use a bounded basis (Fourier, or Laplace with moderate bounds)")
        return F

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
