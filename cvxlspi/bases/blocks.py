"""One block of a state basis per discrete action (thesis eq. 3.31, docs/errata.md item 27)."""

from __future__ import annotations

import copy

import numpy as np

from cvxlspi._validation import (
    check_action_indices,
    check_int,
    check_matrix,
)

from cvxlspi.bases._core import Basis, register_basis, basis_to_dict, basis_from_dict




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
        return check_action_indices(actions, "actions", self.n_actions, n_rows)

    def fit(self, states, actions=None) -> ActionBlocks:
        """Fit the state basis on ``states``; return self.

        The actions, if given, must take every value of ``range(n_actions)``: the Q-values of
        an action the batch never takes are not identified by it, and the greedy policy would
        then pick that action on arbitrary states.

        Raises
        ------
        ValueError
            If ``actions`` leave out an action of ``range(n_actions)`` (the batch has another
            action set than the basis).
        """
        S = check_matrix(states, "states", allow_empty=False)
        if actions is not None:
            a = self._check_actions(actions, 1, S.shape[0])
            seen = np.unique(a)
            if seen.size < self.n_actions:
                missing = sorted(set(range(self.n_actions)) - set(seen.tolist()))
                top = int(seen.max()) + 1
                fewer = f"use n_actions={top} if the task has {top} actions, or " if top < self.n_actions else ""
                raise ValueError(
                    f"ActionBlocks has n_actions={self.n_actions}, but the actions take only the values "
                    f"{seen.tolist()} ({seen.size} action(s)); action(s) {missing} never appear, so their Q-values "
                    f"are not identified: {fewer}a batch in which every action is tried"
                )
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
