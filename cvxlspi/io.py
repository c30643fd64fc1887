r"""Bring your own data: Minari datasets and batch files in, :class:`~cvxlspi.Transitions` out.

>>> from cvxlspi.io import from_minari, to_minari                      # doctest: +SKIP
>>> batch = from_minari("cartpole/random-v0")                           # doctest: +SKIP
>>> to_minari(batch, "cartpole/copy-v0", env="CartPole-v1")             # doctest: +SKIP

`Minari <https://minari.farama.org>`_ is the Farama Foundation's format for offline RL
datasets (written by ``minari.DataCollector``, read by d3rlpy and others). An episode of
``T`` steps stores ``T + 1`` observations, ``T`` actions and rewards, and per step the two
flags ``terminations`` and ``truncations``. :func:`from_minari` turns every step into one
transition ``(s_t, a_t, r_t, s_{t+1})`` and keeps both flags exactly as stored: a terminated
transition does not bootstrap, a truncated one does (as in gymnasium). Minari marks an episode
that the collector left unfinished as truncated on its last step; that is kept too.

Plain arrays need no converter: :class:`~cvxlspi.Transitions` takes numpy arrays (or anything
``numpy.asarray`` reads, such as pandas columns) directly,
``Transitions(states, actions, rewards, next_states, terminated, truncated)``.

Minari is an optional dependency: ``pip install "cvxlspi[minari]"``.
"""

from __future__ import annotations

import math
import os
import shutil
import warnings
from pathlib import Path

import numpy as np

from cvxlspi.transitions import Transitions

__all__ = ["from_minari", "to_minari", "load_batch", "jsonable"]

_INSTALL = 'pip install "cvxlspi[minari]"'


def _import_minari():
    try:
        import minari
    except ImportError:
        raise ImportError(f"Minari datasets need the optional package minari; run `{_INSTALL}`") from None
    return minari


def _check_dataset_id(dataset_id) -> str:
    """``dataset_id`` if it has Minari's form ``(namespace/)name-v(version)``; named errors otherwise."""
    if not isinstance(dataset_id, str):
        raise TypeError(f"dataset_id must be a str, got {type(dataset_id).__name__}")
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        parse_dataset_id(dataset_id)
    except (ValueError, TypeError):  # minari raises TypeError for an id without a version
        raise ValueError(f"dataset_id must have Minari's form '(namespace/)name-v(version)', e.g. "
                         f"'cartpole/random-v0', got {dataset_id!r}") from None
    return dataset_id


def _local_ids() -> list[str]:
    """The ids of the local datasets, found by their ``data`` folders (a malformed folder is skipped)."""
    from minari.storage.datasets_root_dir import get_dataset_path

    root = get_dataset_path()
    return sorted(p.parent.relative_to(root).as_posix() for p in root.rglob("data")
                  if p.is_dir() and not any(part.startswith(".") for part in p.relative_to(root).parts))


def _check_episodes(episode_indices, n_episodes: int):
    if episode_indices is None:
        return None
    if isinstance(episode_indices, (str, bytes)) or not hasattr(episode_indices, "__iter__"):
        raise TypeError(f"episode_indices must be a sequence of ints, got {type(episode_indices).__name__} "
                        f"{episode_indices!r}")
    out = []
    for i in episode_indices:
        if isinstance(i, (bool, np.bool_)) or not isinstance(i, (int, np.integer)):
            raise TypeError(f"episode_indices must hold ints, got {type(i).__name__} {i!r}")
        if not 0 <= int(i) < n_episodes:
            raise ValueError(f"episode_indices must be in [0, {n_episodes}) (the dataset's episodes), got {int(i)}")
        out.append(int(i))
    return out


def _spaces_of(dataset):
    from gymnasium import spaces

    obs, act = dataset.observation_space, dataset.action_space
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise ValueError(
            f"dataset must have a flat Box observation space (a vector per state), got {obs}; "
            "flatten Dict/Tuple or image observations first"
        )
    if isinstance(act, spaces.Discrete):
        return obs, act, int(act.start)
    if isinstance(act, spaces.Box) and len(act.shape) == 1:
        return obs, act, None
    raise ValueError(f"dataset must have a Discrete or flat Box action space, got {act}")


def from_minari(dataset, *, episode_indices=None) -> Transitions:
    """Read a Minari dataset into one batch of transitions.

    Parameters
    ----------
    dataset : minari.MinariDataset or str
        A dataset, or the id of a local one (``minari.load_dataset(id)``; nothing is downloaded).
    episode_indices : sequence of int, optional
        Episodes to read (default: all).

    Returns
    -------
    Transitions
        Row ``t`` of episode ``e`` is ``(o_t, a_t, r_t, o_{t+1})`` with ``terminated`` and
        ``truncated`` set from Minari's ``terminations`` and ``truncations`` of that step.
        Discrete actions become indices ``a - space.start`` (0 for the usual ``Discrete(n)``).

    Raises
    ------
    ImportError
        If minari is not installed (naming the extra ``cvxlspi[minari]``).
    TypeError
        If ``dataset`` is neither a dataset nor a str, or ``episode_indices`` not a sequence of ints.
    ValueError
        If the dataset id is not a local dataset, an episode index is not one of the dataset's,
        the spaces are not a flat Box of observations with Discrete or flat Box actions, or an
        episode's arrays disagree in length.
    """
    minari = _import_minari()
    if isinstance(dataset, str):
        local = _local_ids()  # by folder: another, malformed dataset does not stop this one
        if dataset not in local:
            raise ValueError(
                f"dataset must be the id of a local Minari dataset, got {dataset!r}; local datasets: "
                f"{local or 'none'} (under MINARI_DATASETS_PATH or ~/.minari/datasets)"
            )
        dataset = minari.load_dataset(dataset)
    elif not isinstance(dataset, minari.MinariDataset):
        raise TypeError(f"dataset must be a minari.MinariDataset or a dataset id (str), got {type(dataset).__name__}")
    _, _, start = _spaces_of(dataset)
    episode_indices = _check_episodes(episode_indices, dataset.total_episodes)
    parts: dict[str, list] = {k: [] for k in ("states", "actions", "rewards", "next_states", "terminated", "truncated")}
    for ep in dataset.iterate_episodes(episode_indices):
        obs = np.asarray(ep.observations, dtype=np.float64)
        T = len(ep.rewards)
        if T == 0:
            continue
        lengths = {"observations": obs.shape[0] - 1, "actions": len(ep.actions),
                   "terminations": len(ep.terminations), "truncations": len(ep.truncations)}
        if any(v != T for v in lengths.values()):
            raise ValueError(f"episode {ep.id} must hold T + 1 observations and T of everything else, "
                             f"got T = {T} rewards and {lengths}")
        acts = np.asarray(ep.actions)
        if start is not None:
            acts = acts.astype(np.int64) - start
        parts["states"].append(obs[:-1])
        parts["next_states"].append(obs[1:])
        parts["actions"].append(acts)
        parts["rewards"].append(np.asarray(ep.rewards, dtype=np.float64))
        parts["terminated"].append(np.asarray(ep.terminations, dtype=bool))
        parts["truncated"].append(np.asarray(ep.truncations, dtype=bool))
    if not parts["states"]:
        raise ValueError("dataset must hold at least one step, got none in the selected episodes")
    return Transitions(**{k: np.concatenate(v) for k, v in parts.items()})


def _episode_ends(t: Transitions) -> np.ndarray:
    """Index of the last transition of each episode: a flag, a jump to another state, or the end."""
    ends = t.terminated | t.truncated
    jump = np.zeros(len(t), dtype=bool)
    jump[:-1] = np.any(t.next_states[:-1] != t.states[1:], axis=1)
    ends = ends | jump
    ends[-1] = True
    return np.flatnonzero(ends)


def to_minari(transitions: Transitions, dataset_id: str, *, env=None, observation_space=None,
              action_space=None, **metadata):
    """Write a batch as a local Minari dataset; returns the ``minari.MinariDataset``.

    The batch is cut into episodes after every terminated or truncated transition and wherever
    the next row does not start from the previous next state (a batch concatenated from
    several sources). Each episode stores its states plus the final next state as its
    observations, and both flags exactly as in the batch; an episode cut by a jump has neither
    flag on its last step, so reading it back gives the same batch.

    Parameters
    ----------
    transitions : Transitions
    dataset_id : str
        Minari's ``(namespace/)(env_name/)dataset_name-v(version)``, e.g. ``"cartpole/random-v0"``.
    env : str or gymnasium.Env or EnvSpec, optional
        The environment the data comes from (stored, so that the dataset can recreate it).
    observation_space, action_space : gymnasium.spaces.Space, optional
        Default: the env's, else an unbounded float64 ``Box`` and ``Discrete(max action + 1)``
        (or an unbounded ``Box`` for continuous actions). Checked against the batch.
    **metadata
        Passed to ``minari.create_dataset_from_buffers`` (``algorithm_name``, ``author``, ...).

    Raises
    ------
    ImportError
        If minari is not installed.
    TypeError
        If ``transitions`` is not a Transitions or ``dataset_id`` not a str.
    ValueError
        If ``dataset_id`` is malformed or exists already (checked before anything is written),
        the batch's states or actions do not belong to the spaces, or the batch holds a second
        next state (``next_states2``), which Minari cannot store. A write that fails leaves no
        folder behind.
    """
    minari = _import_minari()
    from gymnasium import spaces
    from minari.data_collector import EpisodeBuffer
    from minari.storage.datasets_root_dir import get_dataset_path

    if not isinstance(transitions, Transitions):
        raise TypeError(f"transitions must be a cvxlspi.Transitions, got {type(transitions).__name__}")
    _check_dataset_id(dataset_id)  # before anything touches the datasets folder
    target = get_dataset_path(dataset_id)
    if target.exists():
        raise ValueError(f"dataset_id {dataset_id!r} exists already (at {str(target)!r}); choose another name or "
                         "version, or delete it with minari.delete_dataset")
    if transitions.next_states2 is not None:
        raise ValueError("transitions must not hold next_states2: Minari has no field for a second next state; "
                         "drop it with Transitions(t.states, t.actions, t.rewards, t.next_states, "
                         "t.terminated, t.truncated)")
    t = transitions
    if env is not None:  # the env's spaces, checked against the data below
        import gymnasium as gym

        made = gym.make(env) if isinstance(env, (str, gym.envs.registration.EnvSpec)) else env
        observation_space = made.observation_space if observation_space is None else observation_space
        action_space = made.action_space if action_space is None else action_space
        if made is not env:
            made.close()
    if observation_space is None:
        observation_space = spaces.Box(-np.inf, np.inf, shape=(t.n_states_dim,), dtype=np.float64)
    if action_space is None:
        action_space = (spaces.Discrete(int(t.actions.max()) + 1) if t.discrete else
                        spaces.Box(-np.inf, np.inf, shape=(t.action_dim,), dtype=np.float64))
    _check_spaces(t, observation_space, action_space)
    obs_dtype = (observation_space.dtype if observation_space is not None else None) or np.float64
    buffers, first = [], 0
    for k, last in enumerate(_episode_ends(t)):
        sl = slice(first, last + 1)
        obs = np.vstack([t.states[sl], t.next_states[last:last + 1]]).astype(obs_dtype)
        buffers.append(EpisodeBuffer(
            id=k, observations=obs, actions=np.array(t.actions[sl]), rewards=np.array(t.rewards[sl]),
            terminations=np.array(t.terminated[sl]), truncations=np.array(t.truncated[sl]), infos={}))
        first = last + 1
    try:
        with warnings.catch_warnings():
            # minari nags about every metadata field left empty (author, email, description, ...)
            warnings.filterwarnings("ignore", message=r".*(is set to None|env_spec is None)", category=UserWarning)
            return minari.create_dataset_from_buffers(dataset_id, buffers, env=env,
                                                      observation_space=observation_space,
                                                      action_space=action_space, **metadata)
    except BaseException:
        shutil.rmtree(target, ignore_errors=True)  # a failed write leaves nothing behind
        raise


def _check_spaces(t: Transitions, observation_space, action_space) -> None:
    """The batch's states and actions must belong to the spaces the dataset will declare."""
    from gymnasium import spaces

    if not isinstance(observation_space, spaces.Box) or observation_space.shape != (t.n_states_dim,):
        raise ValueError(f"observation_space must be a Box of shape ({t.n_states_dim},) (the batch's states), "
                         f"got {observation_space}")
    if t.discrete:
        if not isinstance(action_space, spaces.Discrete) or t.actions.max() >= action_space.n:
            raise ValueError(f"action_space must be a Discrete space holding the batch's actions 0..{int(t.actions.max())}, "
                             f"got {action_space}")
    elif not isinstance(action_space, spaces.Box) or action_space.shape != (t.action_dim,):
        raise ValueError(f"action_space must be a Box of shape ({t.action_dim},) (the batch's continuous actions), "
                         f"got {action_space}")
    for name, x, space in (("states", np.vstack([t.states, t.next_states]), observation_space),
                           ("actions", None if t.discrete else t.actions, action_space)):
        if x is not None and (np.any(x < space.low) or np.any(x > space.high)):
            raise ValueError(f"the batch's {name} leave the {name[:-1]} space {space}: min {x.min(axis=0)}, "
                             f"max {x.max(axis=0)}")


def load_batch(spec) -> Transitions:
    """A batch from a ``.npz`` file written by :meth:`Transitions.save` or ``"minari:DATASET_ID"``.

    Parameters
    ----------
    spec : str, os.PathLike or Transitions
        A path to a ``.npz`` batch (``.npz`` may be omitted, as for :meth:`Transitions.load`),
        ``"minari:DATASET_ID"`` for a local Minari dataset (read by :func:`from_minari`), or
        a :class:`Transitions`, returned as is.

    Returns
    -------
    Transitions
        The batch.

    Raises
    ------
    TypeError
        If ``spec`` is neither a path nor a :class:`Transitions`.
    ValueError
        If the file does not exist, is not a batch file, or the Minari id is not a local dataset.
    """
    if isinstance(spec, Transitions):
        return spec
    if not isinstance(spec, (str, os.PathLike)):
        raise TypeError(f"data must be a path to a .npz batch or 'minari:DATASET_ID', got {type(spec).__name__}")
    text = os.fspath(spec)
    if text.startswith("minari:"):
        return from_minari(text[len("minari:"):])
    path = Path(text)
    if not path.is_file() and not Path(text + ".npz").is_file():
        raise ValueError(f"data must be an existing .npz batch file or 'minari:DATASET_ID', got {text!r} "
                         f"({'a directory' if path.is_dir() else 'no such file'})")
    return Transitions.load(path)


def jsonable(x):
    """Recursively convert numpy scalars/arrays, tuples and non-finite floats for JSON.

    Parameters
    ----------
    x : object
        Dicts, lists, tuples, numpy arrays and scalars, floats; anything else is returned as is.

    Returns
    -------
    object
        The same structure with lists for arrays and tuples, Python numbers for numpy
        scalars, and ``"inf"``, ``"-inf"`` or ``"nan"`` for non-finite floats.
    """
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    return x
