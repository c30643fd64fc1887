"""The validated arrays of a batch of transitions, and the check of a basis against them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cvxlspi.transitions import Transitions

__all__ = ["BatchArrays", "check_basis_matches"]


@dataclass(frozen=True, eq=False)
class BatchArrays:
    """Validated arrays of a batch of transitions (read from a ``Transitions`` or a duck-typed object).

    Attributes
    ----------
    next_state_sets : list of ndarray
        ``[next_states]``, or ``[next_states, next_states2]`` for a double-sampled batch.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_states2: np.ndarray | None
    discrete: bool
    rewards2: np.ndarray | None = None
    terminated2: np.ndarray | None = None

    @property
    def n(self) -> int:
        return self.states.shape[0]

    @property
    def state_dim(self) -> int:
        return self.states.shape[1]

    @property
    def action_dim(self) -> int:
        return 1 if self.actions.ndim == 1 else self.actions.shape[1]

    @property
    def next_state_sets(self) -> list:
        return [self.next_states] + ([] if self.next_states2 is None else [self.next_states2])

    @classmethod
    def from_transitions(cls, transitions) -> BatchArrays:
        """Read a ``cvxlspi.Transitions``, or any object with the same attributes.

        A duck-typed batch goes through the validation of :class:`~cvxlspi.transitions.Transitions`
        (boolean flags, finite real arrays, integer discrete actions); missing ``terminated`` /
        ``truncated`` mean False. An attribute ``discrete`` is honoured: ``discrete=True`` needs
        integer actions, ``discrete=False`` reads integer actions as real numbers.
        """
        if isinstance(transitions, BatchArrays):
            return transitions
        if not isinstance(transitions, Transitions):
            transitions = _as_transitions(transitions, Transitions)
        t = transitions
        return cls(t.states, t.actions, t.rewards, t.next_states, t.terminated, t.truncated, t.next_states2,
                   t.discrete, t.rewards2, t.terminated2)


def _as_transitions(obj, Transitions):
    """A duck-typed batch as a validated ``Transitions`` (named errors prefixed ``transitions.``)."""
    missing = [k for k in ("states", "actions", "rewards", "next_states") if not hasattr(obj, k)]
    if missing:
        raise TypeError(
            "transitions must be a cvxlspi.Transitions (attributes states, actions, rewards, next_states, "
            f"terminated, truncated), got {type(obj).__name__} without {missing}"
        )
    actions = obj.actions
    discrete = getattr(obj, "discrete", None)
    if discrete is not None:
        if not isinstance(discrete, (bool, np.bool_)):
            raise TypeError(f"transitions.discrete must be a bool, got {type(discrete).__name__} {discrete!r}")
        raw = np.asarray(actions)
        if discrete and not (np.issubdtype(raw.dtype, np.integer) or raw.dtype == np.bool_):
            raise TypeError(
                f"transitions.actions must be integer action indices when transitions.discrete is True, got "
                f"dtype {raw.dtype}"
            )
        if not discrete and np.issubdtype(raw.dtype, np.integer):
            actions = raw.astype(np.float64)
    n = np.shape(obj.states)[0] if np.ndim(obj.states) else 0
    fields = {k: getattr(obj, k) for k in ("states", "rewards", "next_states")}
    for k in ("terminated", "truncated"):
        v = getattr(obj, k, None)
        fields[k] = np.zeros(n, dtype=bool) if v is None else v
    for k in ("next_states2", "rewards2", "terminated2"):
        fields[k] = getattr(obj, k, None)
    try:
        return Transitions(actions=actions, **fields)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"transitions.{exc}") from None


def check_basis_matches(basis, batch: BatchArrays) -> None:
    """Raise ``ValueError`` if a (fitted) basis does not fit the batch's dimensions/action type."""
    b_discrete = bool(getattr(basis, "discrete", False))
    if b_discrete != batch.discrete:
        if b_discrete:
            raise ValueError(
                f"basis {basis!r} is for discrete actions (integer indices) but the transitions have continuous "
                f"actions of shape {batch.actions.shape}"
            )
        raise ValueError(
            f"basis {basis!r} is for continuous actions but the transitions have discrete (integer) actions; "
            "use ActionBlocks(state_basis, n_actions)"
        )
    ds = basis.state_dim
    if ds is not None and ds != batch.state_dim:
        raise ValueError(
            f"basis state_dim={ds} does not match the transitions' state dimension {batch.state_dim} "
            f"(states shape {batch.states.shape})"
        )
    if not b_discrete:
        da = basis.action_dim
        if da is not None and da != batch.action_dim:
            raise ValueError(
                f"basis action_dim={da} does not match the transitions' action dimension {batch.action_dim} "
                f"(actions shape {batch.actions.shape})"
            )
    else:
        na = basis.n_actions
        if batch.actions.size and (batch.actions.min() < 0 or batch.actions.max() >= na):
            raise ValueError(
                f"transitions.actions must be in [0, {na}) for {basis!r}, got values in "
                f"[{batch.actions.min()}, {batch.actions.max()}]"
            )
