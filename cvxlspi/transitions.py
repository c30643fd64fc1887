"""Batches of transitions ``(s, a, r, s', terminated, truncated)`` and their collection."""

from __future__ import annotations

import numbers
import os
import zipfile
import zlib
from dataclasses import dataclass
from collections.abc import Callable, Iterable

import numpy as np

from cvxlspi._files import atomic_path
from cvxlspi._validation import as_array, check_flags, check_rows, check_seed

__all__ = ["Transitions", "ShardedTransitions", "collect", "exploring_box", "FORMAT_VERSION", "EXPLORING_BOXES", "EXPLORING_HORIZONS"]

#: Version of the ``.npz`` layout written by :meth:`Transitions.save`.
FORMAT_VERSION = 1

#: Start-state boxes of exploring starts for gymnasium's classic-control tasks, in the env's own
#: state coordinates (``env.unwrapped.state``): positions over the whole track, angles over the
#: circle, velocities well inside the limits (where the tasks' interesting motion happens).
EXPLORING_BOXES = {
    "CartPole-v0": ((-2.4, -2.0, -0.21, -2.5), (2.4, 2.0, 0.21, 2.5)),
    "CartPole-v1": ((-2.4, -2.0, -0.21, -2.5), (2.4, 2.0, 0.21, 2.5)),
    "MountainCar-v0": ((-1.2, -0.07), (0.6, 0.07)),
    "MountainCarContinuous-v0": ((-1.2, -0.07), (0.6, 0.07)),
    "Acrobot-v1": ((-np.pi, -np.pi, -np.pi, -2 * np.pi), (np.pi, np.pi, np.pi, 2 * np.pi)),
    "Pendulum-v1": ((-np.pi, -8.0), (np.pi, 8.0)),
}

#: Steps per exploring start where one-step samples do not suffice (swinging the Acrobot up needs
#: segments of several steps); 1 elsewhere.
EXPLORING_HORIZONS = {"Acrobot-v1": 20}

#: Default safety cap on the total number of steps of ``collect(..., n_episodes=...)``.
DEFAULT_MAX_STEPS = 10**6

_FIELDS = ("states", "actions", "rewards", "next_states", "terminated", "truncated")
#: optional fields of the second (double) sample
_OPTIONAL_FIELDS = ("next_states2", "rewards2", "terminated2")
_SECOND_FIELDS = ("rewards2", "terminated2")


def _readonly(x: np.ndarray) -> np.ndarray:
    x = np.array(x, copy=True)
    x.setflags(write=False)
    return x


def _check_declared_size(data, field: str, path: str) -> None:
    """Refuse a member whose header declares more bytes than the member holds, before allocating them."""
    name = field + ".npy"
    try:
        info = data.zip.getinfo(name)
        with data.zip.open(name) as fh:
            version = np.lib.format.read_magic(fh)
            shape, _, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                               else np.lib.format.read_array_header_2_0(fh))
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, zlib.error, EOFError):
        return  # missing or unreadable: reading the field reports it
    declared = int(np.prod(shape, dtype=np.float64)) * dtype.itemsize if dtype.itemsize else 0
    if declared > info.file_size:
        raise ValueError(f"{path}: field {field!r} is truncated or corrupted: it declares shape {shape} ({declared} "
                         f"bytes) but holds {info.file_size} bytes")


class _hybridmethod:
    """``Transitions.concatenate([t1, t2])`` and ``t1.concatenate(t2, ...)``."""

    def __init__(self, func):
        self.func = func
        self.__doc__ = func.__doc__

    def __get__(self, obj, cls):
        if obj is None:
            return lambda items: self.func(cls, items)
        return lambda *others: self.func(
            cls, [obj, *(others[0] if len(others) == 1 and isinstance(others[0], (list, tuple)) else others)]
        )


@dataclass(frozen=True, eq=False)
class Transitions:
    """A validated, immutable batch of transitions.

    Parameters
    ----------
    states : array_like, shape (n, ds) or (n,)
        States :math:`s_i` (float64; 1-D input means ``ds = 1``).
    actions : array_like, shape (n,) int or (n, da) float
        Integer dtype means discrete actions (stored as int64, shape (n,), values
        >= 0); float dtype means continuous actions (stored (n, da); 1-D input
        means ``da = 1``).
    rewards : array_like, shape (n,)
    next_states : array_like, shape (n, ds)
        :math:`s'_i`.
    terminated : array_like of bool, shape (n,)
        True when :math:`s'_i` is terminal (no bootstrapping, docs/errata.md item 26).
    truncated : array_like of bool, shape (n,)
        True when the episode was cut after this transition by a time limit
        (bootstrap as usual).  Both flags can be True on the same row (failure on
        the last allowed step); ``terminated`` then decides.
    next_states2 : array_like, shape (n, ds), optional
        A second next state drawn independently from the same
        :math:`(s_i, a_i)`, for double-sampled Bellman residuals (docs/errata.md item 5).
    rewards2 : array_like, shape (n,), optional
        Reward of the second sample :math:`(s_i, a_i, s'_{i,2})`; needs ``next_states2``.
        Required for an unbiased double-sampled residual when the reward depends on
        :math:`s'` (e.g. the InvertedPendulum: :math:`r = -1` iff :math:`s'` is terminal).
        When None, ``"brm-double"`` reuses ``rewards`` for the second sample, which is
        only right when the reward is a function of :math:`(s, a)` alone.
    terminated2 : array_like of bool, shape (n,), optional
        True when :math:`s'_{i,2}` is terminal; needs ``next_states2``. When None,
        ``"brm-double"`` refuses batches with any terminated transition (the mask of the
        second sample would be unknown).

    Raises
    ------
    TypeError
        For non-numeric arrays or non-boolean flags.
    ValueError
        For an empty batch, mismatched shapes, non-finite values or negative
        discrete actions.
    """

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_states: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    next_states2: np.ndarray | None = None
    rewards2: np.ndarray | None = None
    terminated2: np.ndarray | None = None

    def __post_init__(self):
        S = check_rows(self.states, "states")
        n, ds = S.shape
        if n == 0:
            raise ValueError("states must hold at least one transition, got an empty batch")
        acts = as_array(self.actions, "actions")
        if np.issubdtype(acts.dtype, np.integer) or acts.dtype == np.bool_:
            if acts.ndim == 2 and acts.shape[1] == 1:
                acts = acts[:, 0]
            if acts.shape != (n,):
                raise ValueError(
                    f"discrete actions must have shape ({n},), got shape {np.shape(self.actions)}"
                )
            acts = acts.astype(np.int64)
            if np.any(acts < 0):
                raise ValueError(f"discrete actions must be >= 0, got minimum {acts.min()}")
        else:
            acts = check_rows(acts, "actions", n=n)
        R = as_array(self.rewards, "rewards")
        if R.ndim == 2 and R.shape[1] == 1:
            R = R[:, 0]
        if R.ndim != 1:
            raise ValueError(f"rewards must have shape ({n},), got shape {np.shape(self.rewards)}")
        R = check_rows(R, "rewards", n=n)[:, 0]
        Sn = check_rows(self.next_states, "next_states", n=n, dim=ds)
        term = check_flags(self.terminated, "terminated", n)
        trunc = check_flags(self.truncated, "truncated", n)
        Sn2 = R2 = T2 = None
        if self.next_states2 is not None:
            Sn2 = _readonly(check_rows(self.next_states2, "next_states2", n=n, dim=ds))
        for name in _SECOND_FIELDS:
            if getattr(self, name) is not None and Sn2 is None:
                raise ValueError(f"{name} needs next_states2 (it describes the second sample), got next_states2=None")
        if self.rewards2 is not None:
            R2 = as_array(self.rewards2, "rewards2")
            if R2.ndim == 2 and R2.shape[1] == 1:
                R2 = R2[:, 0]
            if R2.ndim != 1:
                raise ValueError(f"rewards2 must have shape ({n},), got shape {np.shape(self.rewards2)}")
            R2 = _readonly(check_rows(R2, "rewards2", n=n)[:, 0])
        if self.terminated2 is not None:
            T2 = _readonly(check_flags(self.terminated2, "terminated2", n))
        for name, value in zip(_FIELDS, (S, acts, R, Sn, term, trunc)):
            object.__setattr__(self, name, _readonly(value))
        object.__setattr__(self, "next_states2", Sn2)
        object.__setattr__(self, "rewards2", R2)
        object.__setattr__(self, "terminated2", T2)

    # ---------------------------------------------------------- properties
    def __len__(self) -> int:
        return self.states.shape[0]

    @property
    def n_states_dim(self) -> int:
        """State dimension ``ds``."""
        return self.states.shape[1]

    state_dim = n_states_dim

    @property
    def discrete(self) -> bool:
        """True for integer (discrete) actions."""
        return self.actions.ndim == 1

    @property
    def action_dim(self) -> int:
        """``da`` for continuous actions, 1 for discrete actions."""
        return 1 if self.discrete else self.actions.shape[1]

    @property
    def n_episodes(self) -> int:
        """Number of episodes touched: ended ones plus an unfinished last one."""
        ends = self.terminated | self.truncated
        return int(ends.sum()) + int(not ends[-1])

    def __getitem__(self, index) -> Transitions:
        """Sub-batch by slice, integer array or boolean mask; ``t[i]`` is a batch of one.

        Raises
        ------
        IndexError
            If an integer index is out of range.
        ValueError
            If the selection is empty (a batch holds at least one transition).
        """
        if isinstance(index, numbers.Integral) and not isinstance(index, (bool, np.bool_)):
            n = len(self)
            if not -n <= int(index) < n:
                raise IndexError(f"index {index} is out of range for Transitions of length {n}")
            i = int(index) % n
            index = slice(i, i + 1)
        pick = lambda x: None if x is None else x[index]  # noqa: E731
        return Transitions(*(pick(getattr(self, f)) for f in _FIELDS),
                           **{f: pick(getattr(self, f)) for f in _OPTIONAL_FIELDS})

    def __repr__(self) -> str:
        kind = "discrete" if self.discrete else f"continuous(dim={self.action_dim})"
        extra = ", double-sampled" if self.next_states2 is not None else ""
        return f"Transitions(n={len(self)}, state_dim={self.n_states_dim}, actions={kind}{extra})"

    @classmethod
    def from_shards(cls, paths) -> ShardedTransitions:
        """A batch read lazily from ``.npz`` shards written by :meth:`save` (see :class:`ShardedTransitions`)."""
        return ShardedTransitions(paths)

    # ------------------------------------------------------------ combining
    @_hybridmethod
    def concatenate(cls, items: Iterable[Transitions]) -> Transitions:
        """Concatenate batches: ``Transitions.concatenate([a, b])`` or ``a.concatenate(b)``.

        All batches must agree on the state dimension, the action kind and
        dimension, and on whether ``next_states2`` is present.
        """
        items = list(items)
        if not items:
            raise ValueError("concatenate needs at least one Transitions, got none")
        for i, t in enumerate(items):
            if not isinstance(t, Transitions):
                raise TypeError(f"item {i} must be a Transitions, got {type(t).__name__}")
        t0 = items[0]
        for i, t in enumerate(items[1:], start=1):
            if t.n_states_dim != t0.n_states_dim:
                raise ValueError(
                    f"item {i} has state_dim {t.n_states_dim}, item 0 has {t0.n_states_dim}"
                )
            if t.discrete != t0.discrete or t.action_dim != t0.action_dim:
                raise ValueError(f"item {i} has actions {t!r}, item 0 has {t0!r}")
            for f in _OPTIONAL_FIELDS:
                if (getattr(t, f) is None) != (getattr(t0, f) is None):
                    raise ValueError(f"item {i} and item 0 differ in having {f}")
        cat = {f: np.concatenate([getattr(t, f) for t in items]) for f in _FIELDS}
        for f in _OPTIONAL_FIELDS:
            cat[f] = None if getattr(t0, f) is None else np.concatenate([getattr(t, f) for t in items])
        return cls(**cat)  # type: ignore[operator]  # cls is the class (mypy does not follow _hybridmethod)

    # ---------------------------------------------------------------- I/O
    def save(self, path) -> str:
        """Write an uncompressed ``.npz`` (no pickle); returns the path written.

        numpy appends ``.npz`` when ``path`` does not end with it.
        """
        path = os.fspath(path)
        if not path.endswith(".npz"):
            path = path + ".npz"
        arrays = {f: getattr(self, f) for f in _FIELDS}
        for f in _OPTIONAL_FIELDS:
            if getattr(self, f) is not None:
                arrays[f] = getattr(self, f)
        # written next to the target and renamed over it: an interrupted save leaves no truncated file
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, format_version=np.int64(FORMAT_VERSION), **arrays)
        return path

    @classmethod
    def load(cls, path) -> Transitions:
        """Read a file written by :meth:`save` (``allow_pickle=False``).

        ``path`` may be the one given to :meth:`save`: as ``save`` appends
        ``.npz`` to a path without it, so does ``load`` when ``path`` itself does
        not exist but ``path + ".npz"`` does.

        Raises
        ------
        FileNotFoundError
            If neither ``path`` nor ``path + ".npz"`` exists.
        ValueError
            If the file is not an ``.npz`` archive (e.g. a text, ``.npy`` or
            pickle file), is corrupted (a bad checksum) or truncated, lacks a field,
            holds object arrays (they would need pickle), or has a missing, non-scalar
            or unknown ``format_version``.
        """
        if not isinstance(path, (str, os.PathLike)):
            raise TypeError(f"path must be a file path (str or os.PathLike), got {type(path).__name__}")
        path = os.fspath(path)
        if not path.endswith(".npz") and not os.path.exists(path) and os.path.exists(path + ".npz"):
            path = path + ".npz"
        if os.path.isdir(path):
            raise ValueError(f"path must be a Transitions .npz file, got the directory {path!r}")
        not_ours = f"{path} is not a cvxlspi Transitions .npz file (written by Transitions.save)"
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, zipfile.BadZipFile, EOFError) as exc:
            # numpy falls back to unpickling unknown files and then suggests pickle.load()
            raise ValueError(f"{not_ours}: it is not an .npz archive") from exc
        if not isinstance(data, np.lib.npyio.NpzFile):  # a plain .npy array
            raise ValueError(f"{not_ours}: it holds a single array of shape {np.shape(data)}, not an .npz archive")
        with data:
            if "format_version" not in data.files:
                raise ValueError(f"{not_ours}: no format_version entry")
            raw = cls._read(data, "format_version", path)
            if raw.shape != () or not np.issubdtype(raw.dtype, np.integer):
                raise ValueError(
                    f"{not_ours}: format_version must be a scalar integer, got dtype {raw.dtype} "
                    f"and shape {raw.shape}"
                )
            version = int(raw)
            if version != FORMAT_VERSION:
                raise ValueError(
                    f"unsupported Transitions format_version {version}, expected {FORMAT_VERSION}"
                )
            missing = [f for f in _FIELDS if f not in data.files]
            if missing:
                raise ValueError(f"{path} lacks the field(s) {missing}")
            fields = {f: cls._read(data, f, path) for f in _FIELDS}
            for f in _OPTIONAL_FIELDS:
                fields[f] = cls._read(data, f, path) if f in data.files else None
        return cls(**fields)

    @staticmethod
    def _read(data, field: str, path: str) -> np.ndarray:
        _check_declared_size(data, field, path)
        try:
            return data[field]
        except ValueError as exc:
            if "allow_pickle" in str(exc):  # object arrays need pickle
                raise ValueError(
                    f"{path}: field {field!r} holds an object array, which cannot be read with "
                    "allow_pickle=False (Transitions.save never writes pickled data)"
                ) from exc
            raise ValueError(f"{path}: field {field!r} is truncated or corrupted ({exc})") from exc
        except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as exc:  # CRC mismatch, cut-off member
            raise ValueError(f"{path}: field {field!r} is truncated or corrupted ({exc})") from exc

    def summary(self) -> str:
        """Human-readable overview: sizes, episodes, reward and state ranges."""
        ends_t, ends_tr = int(self.terminated.sum()), int((self.truncated & ~self.terminated).sum())
        lines = [
            repr(self),
            f"  episodes: {self.n_episodes} ({ends_t} terminated, {ends_tr} truncated, "
            f"{int(not (self.terminated[-1] or self.truncated[-1]))} unfinished)",
            f"  reward: mean {self.rewards.mean():.6g}, min {self.rewards.min():.6g}, "
            f"max {self.rewards.max():.6g}",
        ]
        lo, hi = self.states.min(axis=0), self.states.max(axis=0)
        lines.append(
            "  states: " + ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi))
        )
        if self.discrete:
            vals, counts = np.unique(self.actions, return_counts=True)
            lines.append("  actions: " + ", ".join(f"{v}: {c}" for v, c in zip(vals, counts)))
        else:
            lo, hi = self.actions.min(axis=0), self.actions.max(axis=0)
            lines.append("  actions: " + ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi)))
        return "\n".join(lines)


def _member_header(data, field: str, path: str) -> tuple[tuple, np.dtype]:
    """Shape and dtype of one member of an open ``.npz``, read from its header (no array is loaded)."""
    try:
        with data.zip.open(field + ".npy") as fh:
            version = np.lib.format.read_magic(fh)
            shape, _, dtype = (np.lib.format.read_array_header_1_0(fh) if version == (1, 0)
                               else np.lib.format.read_array_header_2_0(fh))
    except (KeyError, ValueError, OSError, zipfile.BadZipFile, zlib.error, EOFError) as exc:
        raise ValueError(f"{path}: field {field!r} is missing or unreadable ({exc})") from None
    return tuple(shape), dtype


class ShardedTransitions:
    """A batch of transitions kept on disk as ``.npz`` shards (:meth:`Transitions.save`), read one shard at a time.

    Only the shards' headers are read here (``allow_pickle=False``): their lengths, the state
    and action layout and which optional fields they hold, which must agree across shards.
    :meth:`shard` loads and validates one shard as a :class:`Transitions`. ``LSPI`` fits on
    it with the chunked statistics; with ``LSPI(scheduler=...)`` the shards are loaded by
    the dask workers, so the client never holds the batch (it holds the greedy actions, one
    integer or action vector per transition, and p × p statistics).

    Parameters
    ----------
    paths : sequence of str or os.PathLike
        The shard files, in batch order (episodes may span consecutive shards).

    Attributes
    ----------
    paths : tuple of str
    lengths : ndarray of int
        Transitions per shard.
    state_dim, action_dim : int
    discrete : bool
    optional_fields : tuple of str
        The optional fields every shard holds (``next_states2``, ``rewards2``, ``terminated2``).

    Raises
    ------
    TypeError
        ``paths`` is not a sequence of paths.
    ValueError
        No shard, a file that is not a Transitions ``.npz``, or shards that disagree (named).
    """

    def __init__(self, paths):
        if isinstance(paths, (str, os.PathLike)) or not isinstance(paths, Iterable):
            raise TypeError(f"paths must be a list of .npz shard paths, got {type(paths).__name__} {paths!r:.80}")
        paths = list(paths)
        if not paths:
            raise ValueError("paths must hold at least one .npz shard, got an empty list")
        for i, p in enumerate(paths):
            if not isinstance(p, (str, os.PathLike)):
                raise TypeError(f"paths[{i}] must be a file path (str or os.PathLike), got {type(p).__name__}")
        self.paths = tuple(os.fspath(p) for p in paths)
        layouts, lengths = [], []
        for p in self.paths:
            n, layout = self._layout(p)
            lengths.append(n)
            layouts.append(layout)
        for i, layout in enumerate(layouts[1:], start=1):
            if layout != layouts[0]:
                raise ValueError(f"shard {i} ({self.paths[i]}) has layout {layout}, shard 0 ({self.paths[0]}) has "
                                 f"{layouts[0]}: every shard must have the same state/action layout and optional fields")
        self.lengths = np.array(lengths, dtype=np.int64)
        self.state_dim, self.discrete, self.action_dim, self.optional_fields = layouts[0]

    @staticmethod
    def _layout(path: str):
        """``(n, (state_dim, discrete, action_dim, optional fields))`` of one shard, from its headers."""
        if not os.path.isfile(path):
            raise FileNotFoundError(f"shard {path!r} does not exist (or is not a file)")
        try:
            data = np.load(path, allow_pickle=False)
        except (ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{path} is not a cvxlspi Transitions .npz file: it is not an .npz archive") from exc
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError(f"{path} is not a cvxlspi Transitions .npz file: it holds a single array")
        with data:
            missing = [f for f in ("format_version", *_FIELDS) if f not in data.files]
            if missing:
                raise ValueError(f"{path} lacks the field(s) {missing}")
            shape, _ = _member_header(data, "states", path)
            ashape, adtype = _member_header(data, "actions", path)
            discrete = bool(np.issubdtype(adtype, np.integer) or adtype == np.bool_)
            if len(shape) not in (1, 2) or not shape[0]:
                raise ValueError(f"{path}: states must have shape (n, state_dim) with n >= 1, got {shape}")
            state_dim = 1 if len(shape) == 1 else shape[1]
            action_dim = 1 if discrete or len(ashape) == 1 else ashape[1]
            optional = tuple(f for f in _OPTIONAL_FIELDS if f in data.files)
        return shape[0], (state_dim, discrete, action_dim, optional)

    def __len__(self) -> int:
        return int(self.lengths.sum())

    @property
    def n_shards(self) -> int:
        return len(self.paths)

    def shard(self, i: int) -> Transitions:
        """Shard ``i`` loaded and validated (:meth:`Transitions.load`)."""
        t = Transitions.load(self.paths[i])
        if len(t) != self.lengths[i]:  # the file changed since its header was read
            raise ValueError(f"shard {i} ({self.paths[i]}) holds {len(t)} transitions, its header said "
                             f"{int(self.lengths[i])}")
        return t

    def __repr__(self) -> str:
        kind = "discrete" if self.discrete else f"continuous(dim={self.action_dim})"
        return (f"ShardedTransitions(n={len(self)}, shards={self.n_shards}, state_dim={self.state_dim}, "
                f"actions={kind})")


# ------------------------------------------------------------------ collect
def _positive_int(x, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(x).__name__}")
    if x < 1:
        raise ValueError(f"{name} must be >= 1, got {x}")
    return int(x)


#: random actions of ``collect`` in a ``Box``: the thesis' clipped N(0, I), or uniform in the bounds
ACTION_NOISE = ("normal", "uniform")


def _random_policy(space, rng: np.random.Generator, seed, noise: str = "normal") -> Callable:
    from gymnasium import spaces

    if isinstance(space, spaces.Discrete):
        n, start = int(space.n), int(space.start)
        return lambda obs: start + int(rng.integers(n))
    if isinstance(space, spaces.Box):
        low, high = space.low.astype(np.float64), space.high.astype(np.float64)
        if noise == "uniform":
            if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
                raise ValueError(f"action_noise='uniform' needs finite action bounds, got the action space {space}; "
                                 "use action_noise='normal'")
            return lambda obs: rng.uniform(low, high).astype(space.dtype)
        return lambda obs: np.clip(rng.standard_normal(space.shape), low, high).astype(space.dtype)
    space.seed(None if seed is None else int(rng.integers(2**31)))
    return lambda obs: space.sample()


def _second_outcome(env_unwrapped) -> Callable | None:
    r"""``(state, action, next_state) -> (reward, terminated)`` of a double sample, or None.

    The documented env hook is ``env.unwrapped.outcome(state, action, next_state)``
    returning ``(reward: float, terminated: bool)`` for the transition to ``next_state``.
    :class:`~cvxlspi.envs.LQREnv` and :class:`~cvxlspi.envs.InvertedPendulum` provide it.
    """
    hook = getattr(env_unwrapped, "outcome", None)
    if callable(hook):
        def outcome(s, a, s2):
            r, term = hook(s, a, s2)
            return float(r), bool(term)
        return outcome
    return None


def exploring_box(env) -> tuple[np.ndarray, np.ndarray]:
    """The box of start states that exploring starts draw from, in ``env.unwrapped.state`` coordinates.

    Parameters
    ----------
    env : gymnasium.Env
        The environment (its id decides for the tasks of :data:`EXPLORING_BOXES`).

    Returns
    -------
    low, high : ndarray
        :data:`EXPLORING_BOXES` for the classic-control tasks listed there; otherwise the
        observation bounds, when the env's ``state`` is its observation and the bounds are finite.

    Raises
    ------
    ValueError
        Naming the env, when neither applies (its start state cannot be set from outside).
    """
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    unwrapped = env.unwrapped
    state = getattr(unwrapped, "state", None)
    name = spec_id or type(unwrapped).__name__
    if spec_id in EXPLORING_BOXES:
        low, high = (np.asarray(b, dtype=np.float64) for b in EXPLORING_BOXES[spec_id])
        return low, high
    obs = env.observation_space
    low, high = (np.asarray(getattr(obs, b, np.nan), dtype=np.float64) for b in ("low", "high"))
    if (isinstance(state, np.ndarray) and state.shape == getattr(obs, "shape", None)
            and np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        return low, high
    why = ("it has no settable state array env.unwrapped.state" if not isinstance(state, np.ndarray) else
           f"its state (shape {state.shape}) is not its observation ({obs})" if state.shape != getattr(obs, "shape", None)
           else f"its observation bounds are not finite ({obs})")
    raise ValueError(f"exploring starts are not supported for env {name!r}: {why}; the supported ids are "
                     f"{', '.join(EXPLORING_BOXES)} and envs whose state is their bounded observation. "
                     "Collect without exploring starts")


def _observe(unwrapped) -> np.ndarray:
    """The observation of a classic-control env's current ``state``."""
    for hook in ("_get_obs", "_get_ob"):  # Pendulum: cos/sin; Acrobot: cos/sin of both angles
        if callable(getattr(unwrapped, hook, None)):
            return np.asarray(getattr(unwrapped, hook)(), dtype=np.float64)
    return np.asarray(unwrapped.state, dtype=np.float64)


def collect(
    env,
    n_steps: int | None = None,
    n_episodes: int | None = None,
    policy: Callable | None = None,
    seed: int | None = None,
    double_sample: bool = False,
    *,
    max_steps: int = DEFAULT_MAX_STEPS,
    exploring_starts: bool = False,
    horizon: int | None = None,
    action_noise: str = "normal",
) -> Transitions:
    """Run a policy in a gymnasium environment and record the transitions.

    Parameters
    ----------
    env : gymnasium.Env or str
        An environment, or an id for :func:`gymnasium.make` (e.g.
        ``"cvxlspi/CartPoleBalance-v0"``; an env made here is closed afterwards).
    n_steps, n_episodes : int, optional
        Exactly one must be given: the number of transitions, or of episodes
        (ended by ``terminated`` or ``truncated``).  With ``n_steps`` the last
        episode may be unfinished (neither flag set).
    policy : callable, optional
        ``policy(observation) -> action``.  Default: random actions, uniform for
        ``Discrete`` spaces and :math:`\\mathcal N(0, I)` clipped to the bounds
        for ``Box`` spaces (as in the thesis, Sec. 6).
    seed : int or None
        Seeds the first ``env.reset``, the random policy and the double
        sampling, each from its own stream; the same seed gives an identical
        batch.  Later resets continue the env's own generator.
    double_sample : bool, default False
        Also draw ``next_states2`` with ``env.unwrapped.sample_next(s, a, rng)``
        (an independent second next state; docs/errata.md item 5) and record the reward and
        termination flag of that second transition in ``rewards2`` / ``terminated2``.
        These come from the env hook ``env.unwrapped.outcome(s, a, s2) -> (reward,
        terminated)``; the built-in ``LQREnv`` and ``InvertedPendulum`` are handled
        without it (see ``_second_outcome``). Envs with ``sample_next`` but neither
        the hook nor built-in support are refused, since an unbiased double-sampled
        residual needs the second sample's reward and termination.
    max_steps : int, default 10**6
        Safety cap on the total number of steps when collecting ``n_episodes``
        (ignored with ``n_steps``, which is its own cap): an env whose episodes
        never end (e.g. ``LQREnv(max_episode_steps=None)``) raises once the cap
        is reached instead of looping forever.  Envs without a time limit whose
        episodes do end (``InvertedPendulum(max_episode_steps=None)`` under a
        random policy) are fine.  The default keeps the recorded batch to a few
        hundred MB.
    exploring_starts : bool, default False
        After every reset, put the env in a start state drawn uniformly from
        :func:`exploring_box` (its own stream of ``seed``), so that the batch covers the
        state space and not only the task's start distribution. An "episode" is then one
        such segment.
    horizon : int, optional
        Steps per exploring start (1: independent one-step samples); a segment cut by the
        horizon is marked ``truncated`` (it bootstraps). Default: until the episode ends.
        Only with ``exploring_starts``.
    action_noise : {"normal", "uniform"}, default "normal"
        Random actions of a ``Box`` action space: clipped :math:`\\mathcal N(0, I)`, or
        uniform in the (finite) bounds.

    Returns
    -------
    Transitions
        For a ``Discrete(n, start=s)`` action space the actions are stored as
        indices ``a - s`` in ``[0, n)`` (the convention of
        :class:`~cvxlspi.bases.ActionBlocks`); add ``s`` back to step the env.

    Raises
    ------
    ValueError
        If not exactly one of ``n_steps``/``n_episodes`` is given, if
        ``n_episodes`` episodes did not end within ``max_steps`` steps, or if
        ``double_sample`` is asked of an env without ``sample_next`` (or without a way
        to get the second sample's reward and termination, see ``double_sample``), or
        exploring starts of an env whose start state cannot be set (:func:`exploring_box`).

    Examples
    --------
    The thesis' LQR data set, one 2000-step trajectory with a ~ N(0, 1):

    >>> from cvxlspi.envs import LQREnv
    >>> t = collect(LQREnv(), n_steps=2000, seed=0)
    >>> len(t), t.n_episodes
    (2000, 1)
    """
    import gymnasium as gym

    import cvxlspi  # noqa: F401  (registers the cvxlspi/* ids)

    if (n_steps is None) == (n_episodes is None):
        raise ValueError(
            f"give exactly one of n_steps and n_episodes, got n_steps={n_steps}, n_episodes={n_episodes}"
        )
    if n_steps is not None:
        n_steps = _positive_int(n_steps, "n_steps")
    else:
        n_episodes = _positive_int(n_episodes, "n_episodes")
    max_steps = _positive_int(max_steps, "max_steps")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, numbers.Integral)):
        raise TypeError(f"seed must be an int or None, got {type(seed).__name__}")
    if policy is not None and not callable(policy):
        raise TypeError(f"policy must be callable, got {type(policy).__name__}")
    if not isinstance(exploring_starts, (bool, np.bool_)):
        raise TypeError(f"exploring_starts must be a bool, got {type(exploring_starts).__name__}")
    if horizon is not None:
        horizon = _positive_int(horizon, "horizon")
        if not exploring_starts:
            raise ValueError(f"horizon is the length of an exploring start's segment; it needs "
                             f"exploring_starts=True, got horizon={horizon} with exploring_starts=False")
    if action_noise not in ACTION_NOISE:
        raise ValueError(f"action_noise must be one of {ACTION_NOISE}, got {action_noise!r}")
    owned = isinstance(env, str)
    if owned:
        env = gym.make(env)
    elif not isinstance(env, gym.Env):
        raise TypeError(f"env must be a gymnasium.Env or an env id string, got {type(env).__name__}")
    try:
        sampler = getattr(env.unwrapped, "sample_next", None)
        if double_sample and not callable(sampler):
            raise ValueError(
                f"double_sample=True needs env.unwrapped.sample_next(s, a, rng), which "
                f"{type(env.unwrapped).__name__} does not have"
            )
        outcome2 = _second_outcome(env.unwrapped) if double_sample else None
        if double_sample and outcome2 is None:
            raise ValueError(
                f"double_sample=True needs the reward and termination of the second sample: "
                f"{type(env.unwrapped).__name__} has sample_next but no outcome(state, action, next_state) "
                "-> (reward, terminated) method"
            )
        ss = np.random.SeedSequence(check_seed(seed))
        env_ss, pol_ss, ds_ss, start_ss = ss.spawn(4)  # the first three as before the fourth existed
        env_seed = int(env_ss.generate_state(1)[0])
        pol_rng, ds_rng = np.random.default_rng(pol_ss), np.random.default_rng(ds_ss)
        if policy is None:
            policy = _random_policy(env.action_space, pol_rng, seed, action_noise)
        start_rng = np.random.default_rng(start_ss)
        box: list = []

        def begin(obs):
            if not exploring_starts:
                return obs
            if not box:  # after the first reset: some envs create their state there
                box.extend(exploring_box(env))
            env.unwrapped.state = start_rng.uniform(*box)
            return _observe(env.unwrapped).astype(np.asarray(obs).dtype, copy=False)
        discrete = isinstance(env.action_space, gym.spaces.Discrete)
        # Discrete(n, start=s): record 0-based indices a - s, as Transitions/ActionBlocks expect
        start = int(env.action_space.start) if discrete else 0

        S, A, R, Sn, Sn2, TE, TR, R2, TE2 = [], [], [], [], [], [], [], [], []
        obs, _ = env.reset(seed=env_seed)
        obs = begin(obs)
        episodes, segment = 0, 0
        while True:
            a = policy(obs)
            obs_next, r, terminated, truncated, _ = env.step(a)
            segment += 1
            if horizon is not None and segment >= horizon and not terminated:
                truncated = True  # the exploring start's segment ends here; it bootstraps
            S.append(np.asarray(obs, dtype=np.float64).reshape(-1))
            A.append(int(a) - start if discrete else np.asarray(a, dtype=np.float64).reshape(-1))
            R.append(float(r))
            Sn.append(np.asarray(obs_next, dtype=np.float64).reshape(-1))
            TE.append(bool(terminated))
            TR.append(bool(truncated))
            if double_sample:
                s2 = np.asarray(sampler(obs, a, ds_rng), dtype=np.float64).reshape(-1)
                r2, te2 = outcome2(obs, a, s2)
                Sn2.append(s2)
                R2.append(r2)
                TE2.append(te2)
            obs = obs_next
            if terminated or truncated:
                episodes += 1
                if n_episodes is not None and episodes >= n_episodes:
                    break
                obs, _ = env.reset()
                obs, segment = begin(obs), 0
            if n_steps is not None and len(S) >= n_steps:
                break
            if n_episodes is not None and len(S) >= max_steps:
                raise ValueError(
                    f"collect reached max_steps={max_steps} steps with only {episodes} of "
                    f"n_episodes={n_episodes} episode(s) finished; the episodes of "
                    f"{type(env.unwrapped).__name__} may never end (no time limit and no "
                    "termination, e.g. LQREnv(max_episode_steps=None)): use n_steps, set a time "
                    "limit, or raise max_steps"
                )
    finally:
        if owned:
            env.close()
    return Transitions(
        states=np.array(S),
        actions=np.array(A, dtype=np.int64) if discrete else np.array(A),
        rewards=np.array(R),
        next_states=np.array(Sn),
        terminated=np.array(TE, dtype=bool),
        truncated=np.array(TR, dtype=bool),
        next_states2=np.array(Sn2) if double_sample else None,
        rewards2=np.array(R2) if double_sample else None,
        terminated2=np.array(TE2, dtype=bool) if double_sample else None,
    )
