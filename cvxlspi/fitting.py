r"""Fit a user's batch and roll the saved policy out: the engine of ``cvxlspi fit`` and ``cvxlspi evaluate``.

>>> from cvxlspi.fitting import fit_batch, evaluate_model, make_basis      # doctest: +SKIP
>>> model, summary = fit_batch("minari:cartpole/random-v0", "fourier:3", regularizer="ridge", lam=1e-3)
>>> evaluate_model(model, "CartPole-v1", episodes=20, seed=0)            # doctest: +SKIP

Basis specifications (``make_basis``), built on the batch's own ranges:

- ``laplace:M`` — :class:`~cvxlspi.bases.Laplace` sines, ``M`` per input;
- ``rbf:N`` — :class:`~cvxlspi.bases.GaussianRBF` with ``N`` centers drawn uniformly in the
  box of the data (seeded);
- ``fourier:ORDER`` or ``fourier:ORDER:K`` — :class:`~cvxlspi.bases.Fourier` of that order,
  optionally with at most ``K`` non-zero frequencies per feature;
- ``quadratic`` — :class:`~cvxlspi.bases.Quadratic` (continuous actions only);
- ``auto`` — chosen from the dimension of the basis' input (:func:`auto_basis_spec`): a Fourier
  basis whose order falls as the dimension grows, as ``cvxlspi bench tasks`` uses.

For integer (discrete) actions the state basis is repeated per action
(:class:`~cvxlspi.bases.ActionBlocks`); for continuous ones it takes ``[s, a]``.

The command line's output files go through :func:`check_output_path` (before the work: a
temporary file is created and removed where the output will be written) and
:func:`atomic_path` (written beside the target and renamed over it once complete).
"""

from __future__ import annotations

import contextlib
import difflib
import json
import math
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from cvxlspi import bases as _bases
from cvxlspi._files import atomic_path
from cvxlspi._validation import check_fit_size
from cvxlspi.io import jsonable, load_batch
from cvxlspi.transitions import Transitions
from cvxlspi.vocabulary import EVALUATIONS, REGULARIZERS, TERMINALS, default_solver

__all__ = ["AUTO_FEATURES", "BASIS_SPECS", "make_basis", "auto_basis_spec", "fit_batch", "save_model", "load_model",
           "plot_history", "evaluate_model", "check_env_id", "check_name", "check_output_path", "atomic_path",
           "env_action_grid"]

#: the ``--basis`` forms accepted by :func:`make_basis`
BASIS_SPECS = ("laplace:M", "rbf:N", "fourier:ORDER[:K]", "quadratic", "auto")


def check_name(value, choices, name: str) -> str:
    """Return ``value`` if it is one of ``choices``; otherwise a ``ValueError`` with the close match.

    Parameters
    ----------
    value : object
        The name given.
    choices : sequence of str
        The accepted names.
    name : str
        The argument's name, for the message.

    Returns
    -------
    str
        ``value``.

    Raises
    ------
    ValueError
        ``"<name> must be one of ..., got 'rigde'; did you mean 'ridge'?"``.
    """
    choices = [str(c) for c in choices]
    if isinstance(value, str) and value in choices:
        return value
    close = difflib.get_close_matches(str(value), choices, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    raise ValueError(f"{name} must be one of {', '.join(choices)}, got {value!r}{hint}")


def check_output_path(path, name: str = "out", *, directory: bool = False) -> Path:
    """Check, before any work, that an output can be written where it will be: by writing there.

    A temporary file is created (and removed) in the directory that will receive the output;
    permission bits are not consulted, as they say nothing for root, read-only mounts or the
    kernel's virtual filesystems.

    Parameters
    ----------
    path : str or os.PathLike
        The output file (or, with ``directory``, the output directory).
    name : str, default "out"
        The argument's name, for the message.
    directory : bool, default False
        ``path`` is a directory that may not exist yet: the probe goes to its nearest existing
        ancestor (where it will be created, or its staging sibling written).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TypeError
        If ``path`` is not a str or path.
    ValueError
        If ``path`` is a directory (for a file) or a file (for a directory), its directory does
        not exist (for a file), or no file can be created there.
    """
    if not isinstance(path, (str, os.PathLike)) or isinstance(path, bytes):
        raise TypeError(f"{name} must be a str or Path, got {type(path).__name__}")
    p = Path(path)
    if directory:
        if p.exists() and not p.is_dir():
            raise ValueError(f"{name} must be a directory, got {str(p)!r}, which is a file")
        probe = next((q for q in p.parents if q.exists()), Path("."))
        if not probe.is_dir():
            raise ValueError(f"{name} must be a directory, got {str(p)!r}, which is under the file {str(probe)!r}")
    else:
        if p.is_dir():
            raise ValueError(f"{name} must be a file path, got the directory {str(p)!r}")
        probe = p.parent
        if not probe.is_dir():
            raise ValueError(f"{name} must be in an existing directory, got {str(p)!r}: {str(probe)!r} "
                             f"{'is not a directory' if probe.exists() else 'does not exist'}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name or 'out'}.", suffix=".probe", dir=probe)
        os.close(fd)
        os.remove(tmp)
    except OSError as exc:
        raise ValueError(f"{name} cannot be written: no file can be created in {str(probe)!r} "
                         f"({exc.strerror or exc}), got {str(p)!r}") from None
    return p


#: the feature budget of ``--basis auto`` for inputs of up to 4 dimensions
AUTO_FEATURES = 300


def auto_basis_spec(state_dim: int, action_dim: int = 0, n_actions: int = 1) -> str:
    """The ``--basis`` chosen when none is given: a Fourier basis for this input dimension.

    The input is the state for discrete actions (``action_dim=0``, one block of features per
    action) and ``[s, a]`` for continuous ones. Up to 4 inputs, the order is the largest (at most
    7) whose ``(order + 1) ** d`` features per block times ``n_actions`` stay within
    :data:`AUTO_FEATURES` (``cvxlspi bench tasks`` learns MountainCar's 2-D state at order 7 and
    CartPole's 4-D one at order 2); 5–8 inputs get order 2 with at most 3 non-zero frequencies
    per feature (Acrobot's 6-D observation), more get order 1 with at most 2.

    Parameters
    ----------
    state_dim : int
        Dimension of the states.
    action_dim : int, default 0
        Dimension of continuous actions (0 for discrete actions).
    n_actions : int, default 1
        Number of discrete actions (feature blocks).

    Returns
    -------
    str
        A specification for :func:`make_basis`, e.g. ``"fourier:2"``.
    """
    d = int(state_dim) + int(action_dim)
    blocks = max(int(n_actions), 1)
    if d <= 4:
        order = 1
        while order < 7 and (order + 2) ** d * blocks <= AUTO_FEATURES:
            order += 1
        return f"fourier:{order}"
    return "fourier:2:3" if d <= 8 else "fourier:1:2"


def env_action_grid(space, points: int | None = None) -> np.ndarray | None:
    """Greedy candidates over a ``Box`` action space: a regular grid in its bounds.

    Parameters
    ----------
    space : gymnasium.spaces.Space
        The env's action space.
    points : int, optional
        Points per action dimension (default 201 for one dimension, 41 otherwise).

    Returns
    -------
    ndarray (m, action_dim) or None
        None for non-``Box`` spaces (discrete actions need no grid).

    Raises
    ------
    ValueError
        If the bounds are not finite (no grid can cover them).
    """
    from gymnasium import spaces

    from cvxlspi.greedy import action_grid

    if not isinstance(space, spaces.Box):
        return None
    low, high = space.low.astype(np.float64).ravel(), space.high.astype(np.float64).ravel()
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"the env's action space {space} has unbounded actions, so no grid covers it; "
                         "bound the actions (e.g. gymnasium.wrappers.ClipAction) or pass the candidate actions")
    da = low.size
    n = points if points is not None else (201 if da == 1 else 41)
    return action_grid(low, high, n=n, action_dim=da)


def _spec_error(spec) -> ValueError:
    return ValueError(f"basis must be one of {', '.join(BASIS_SPECS)} (e.g. 'fourier:3'), got {spec!r}")


def _parse_spec(spec: str) -> tuple[str, list[int]]:
    if not isinstance(spec, str):
        raise TypeError(f"basis must be a str such as 'fourier:3', got {type(spec).__name__}")
    name, *nums = [p.strip() for p in spec.strip().lower().split(":")]
    arity = {"laplace": (1,), "rbf": (1,), "fourier": (1, 2), "quadratic": (0,)}
    if name not in arity or len(nums) not in arity[name] or not all(n.isdigit() for n in nums):
        raise _spec_error(spec)
    return name, [int(n) for n in nums]


def make_basis(spec: str, batch: Transitions, *, seed: int | None = 0) -> _bases.Basis:
    """The (unfitted) basis of a ``--basis`` specification for this batch.

    Raises
    ------
    ValueError
        For an unknown specification, ``quadratic`` on discrete actions, or a basis whose
        arrays would not fit in memory (estimated before anything is built).
    """
    ds = batch.n_states_dim
    discrete = batch.discrete
    da = 0 if discrete else batch.action_dim
    n_actions = int(batch.actions.max()) + 1 if discrete else None
    if isinstance(spec, str) and spec.strip().lower() == "auto":
        spec = auto_basis_spec(ds, da, n_actions or 1)
    name, nums = _parse_spec(spec)
    Z = batch.states if discrete else np.hstack([batch.states, batch.actions])
    if name == "quadratic":
        if discrete:
            raise ValueError(f"basis 'quadratic' is for continuous actions (the LQR), but the batch has discrete "
                             f"actions; use one of {', '.join(BASIS_SPECS[:3])}")
        return _bases.Quadratic(ds, da)
    n = nums[0]
    if n < 1 and not (name == "fourier" and n == 0):
        raise ValueError(f"basis {spec!r}: the number must be >= 1, got {n}")
    state_like: _bases.Basis
    if name == "laplace":
        state_like = _bases.Laplace(n, state_dim=ds, action_dim=da)
    elif name == "fourier":
        k = nums[1] if len(nums) > 1 else None
        if k is not None and k < 1:
            raise ValueError(f"basis {spec!r}: K (non-zero frequencies per feature) must be >= 1, got {k}")
        state_like = _bases.Fourier(n, max_nonzero=k, state_dim=ds, action_dim=da)
    else:  # rbf
        check_fit_size(len(batch), n * (n_actions or 1), f"basis {spec!r}")
        lo, hi = Z.min(axis=0), Z.max(axis=0)
        hi = np.where(hi > lo, hi, lo + 1.0)  # a constant column gets a unit-wide box
        state_like = _bases.GaussianRBF.uniform(n, lo, hi, seed=seed, state_dim=ds, action_dim=da)
    p = state_like.n_features * (n_actions or 1)
    check_fit_size(len(batch), p, f"basis {spec!r}")
    return _bases.ActionBlocks(state_like, n_actions) if discrete else state_like


def _bar_callback(bar):
    """An ``LSPI(callback=...)`` that advances a tqdm bar by one policy iteration."""

    def update(record):
        bar.update(1)
        bar.set_postfix({"changed": f"{record.changed:.3%}", "dw": f"{record.weight_change:.3g}"}, refresh=False)

    return update


def fit_batch(data, basis="auto", *, evaluation="lstdq", regularizer="ridge", lam="auto", gamma=0.99,
              solver=None, max_iter=20, terminal="zero", seed=0, progress=False, actions=None):
    """Fit LSPI/BRPI on a batch; return ``(model, summary)``.

    Parameters
    ----------
    data : Transitions or str
        A batch, a ``.npz`` path (:meth:`Transitions.save`) or ``"minari:DATASET_ID"``.
    basis : str or Basis, default "auto"
        A specification for :func:`make_basis` (``"auto"``: :func:`auto_basis_spec`), or a basis.
    evaluation, regularizer, lam, gamma, solver, max_iter, terminal
        As :class:`~cvxlspi.LSPI` (``solver=None``: closed form for none/ridge, ``cd`` otherwise;
        ``lam="auto"``, its default, and ``lam="cv"`` are passed through).
    seed : int, default 0
        RBF centers.
    progress : bool, default False
        A tqdm bar over the policy iterations.
    actions : array_like, optional
        Greedy candidates of continuous actions (e.g. :func:`env_action_grid` of the env's
        ``Box``); default :class:`~cvxlspi.LSPI`'s.

    Returns
    -------
    model : LSPI
    summary : dict
        JSON-able: data size, basis, features, iterations, ``converged``, ``stop_reason``,
        ``cycle``, and the time split (features, solve, greedy, total).
    """
    from cvxlspi.policy_iteration import LSPI

    # the names first: a typo is a named error, not a KeyError deep inside (with the close match)
    check_name(evaluation, EVALUATIONS, "evaluation")
    if isinstance(regularizer, str) or not hasattr(regularizer, "kind"):
        check_name(regularizer, REGULARIZERS, "regularizer")
    check_name(terminal, TERMINALS, "terminal")
    if isinstance(solver, str) and not solver.startswith("cvxpy:"):
        import solvers

        check_name(solver, ["auto", *solvers.available_solvers()], "solver")
    batch = load_batch(data)
    basis_obj = make_basis(basis, batch, seed=seed) if isinstance(basis, str) else basis
    if solver is None:
        solver = default_solver(regularizer) if isinstance(regularizer, str) else "cd"
    model = LSPI(basis_obj, gamma=gamma, evaluation=evaluation, regularizer=regularizer, lam=lam, solver=solver,
                 max_iter=max_iter, terminal=terminal, actions=actions)
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        caught = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.simplefilter("always")
        if progress:
            from tqdm.auto import tqdm

            bar = stack.enter_context(tqdm(desc="policy iteration", unit="it", leave=True))
            model.set_params(callback=_bar_callback(bar))
        model.fit(batch)
    model.set_params(callback=None)  # the bar is closed: the fitted model does not keep it
    wall = time.perf_counter() - t0
    hist = model.history_
    split = {k: round(float(sum(getattr(r, f"time_{k}") for r in hist)), 4) for k in ("features", "solve", "greedy")}
    split["total"] = round(wall, 4)
    summary = {
        "data": str(data) if not isinstance(data, Transitions) else "Transitions",
        "n_transitions": len(batch), "n_episodes": batch.n_episodes, "state_dim": batch.n_states_dim,
        "actions": "discrete" if batch.discrete else f"continuous({batch.action_dim})",
        "basis": (auto_basis_spec(batch.n_states_dim, 0 if batch.discrete else batch.action_dim,
                                  int(batch.actions.max()) + 1 if batch.discrete else 1) + " (auto)"
                  if isinstance(basis, str) and basis.strip().lower() == "auto"
                  else basis if isinstance(basis, str) else repr(basis)), "n_features": int(model.n_features_),
        "evaluation": evaluation, "regularizer": regularizer, "lam": lam, "gamma": gamma,
        "solver": solver if isinstance(solver, str) else getattr(solver, "name", repr(solver)),
        "iterations": int(model.n_iter_), "converged": bool(model.converged_), "stop_reason": model.stop_reason_,
        "cycle": bool(model.cycle_detected_), "time_s": split,
        "warnings": sorted({str(w.message).split(";")[0] for w in caught}),
    }
    for w in caught:  # hand the warnings on (after the bar), so that callers can still act on them
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return model, summary


def save_model(model, path, summary: dict | None = None) -> Path:
    """Write the model (:meth:`LSPI.to_dict`) plus the fit's summary as JSON (no pickle)."""
    d = model.to_dict()
    if summary is not None:
        d["fit_summary"] = summary
    path = Path(path)
    text = json.dumps(jsonable(d), indent=1, allow_nan=False)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def load_model(path):
    """Read a model written by :func:`save_model` or :meth:`LSPI.save`; named ``ValueError`` otherwise."""
    from cvxlspi.policy_iteration import LSPI

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model must be an existing JSON file, got {str(path)!r} "
                         f"({'a directory' if path.is_dir() else 'no such file'})")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"model file {str(path)!r} is not valid JSON: {exc}") from None
    except RecursionError:
        raise ValueError(f"model file {str(path)!r} is not a saved cvxlspi model: its JSON is nested too deeply "
                         "to read") from None
    try:
        model = LSPI.from_dict(d)
    except (TypeError, ValueError, KeyError, AttributeError) as exc:
        raise ValueError(f"model file {str(path)!r} is not a saved cvxlspi model: {exc}") from None
    except RecursionError:
        raise ValueError(f"model file {str(path)!r} is not a saved cvxlspi model: it is nested too deeply") from None
    if not hasattr(model, "weights_"):
        raise ValueError(f"model file {str(path)!r} holds an unfitted model (no weights)")
    return model


def plot_history(model, path) -> Path:
    """A PNG of the per-iteration history: greedy actions changed, weight change, objective."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    hist = model.history_
    k = [r.iteration for r in hist]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.2))
    axes[0].plot(k, [100 * r.changed for r in hist], "o-")
    axes[0].set(title="greedy actions changed", xlabel="iteration", ylabel="% of next states")
    dw = [r.weight_change if math.isfinite(r.weight_change) else np.nan for r in hist]
    axes[1].semilogy(k, dw, "o-")
    axes[1].set(title="relative weight change", xlabel="iteration", ylabel=r"$\Vert w_k - w_{k-1} \Vert \,/\, \Vert w_k \Vert$")
    axes[2].plot(k, [r.objective for r in hist], "o-")
    axes[2].set(title="evaluation objective", xlabel="iteration")
    fig.suptitle(f"{model.evaluation} + {model.regularizer}, {model.n_features_} features: "
                 f"{model.n_iter_} iterations, stop: {model.stop_reason_}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path


def check_env_id(env_id: str):
    """``gymnasium.make(env_id)``, with a named ``ValueError`` for ids that are not registered."""
    import gymnasium as gym

    import cvxlspi  # noqa: F401  (registers the cvxlspi/ ids)

    if not isinstance(env_id, str) or env_id not in gym.registry:
        close = sorted(k for k in gym.registry if isinstance(env_id, str) and env_id.split("-")[0].lower()
                       in k.lower())[:5]
        raise ValueError(f"env must be a registered gymnasium id such as 'CartPole-v1', got {env_id!r}"
                         + (f"; did you mean one of {close}?" if close else ""))
    return gym.make(env_id)


def _check_model_matches_env(model, env) -> None:
    from gymnasium import spaces

    basis = model.basis_
    obs, act = env.observation_space, env.action_space
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise ValueError(f"env observation space must be a flat Box, got {obs}")
    if obs.shape[0] != basis.state_dim:
        raise ValueError(f"the model's basis takes states of dimension {basis.state_dim}, but the env's "
                         f"observations have dimension {obs.shape[0]} ({obs})")
    if basis.discrete:
        if not isinstance(act, spaces.Discrete) or int(act.n) != basis.n_actions:
            raise ValueError(f"the model has {basis.n_actions} discrete actions, but the env's action space is {act}")
    elif not isinstance(act, spaces.Box) or act.shape != (basis.action_dim,):
        raise ValueError(f"the model has continuous actions of dimension {basis.action_dim}, but the env's "
                         f"action space is {act}")


def evaluate_model(model, env, *, episodes: int = 10, seed: int | None = 0, max_episode_steps=None,
                   max_steps=None) -> dict:
    """Roll the greedy policy out; return mean/median steps and return as a JSON-able dict.

    Parameters
    ----------
    model : LSPI or str or Path
        A fitted model or the JSON file of one.
    env : str or gymnasium.Env
        A registered id (``"CartPole-v1"``) or an env.
    episodes : int, default 10
    seed : int or None, default 0
        Seed of the first episode's reset (the episodes follow from it).
    max_episode_steps : int, optional
        Override the env's time limit (only with an id).
    max_steps : int, optional
        Cap on the steps of one episode; required for envs without a time limit (the LQR env).

    Raises
    ------
    ValueError
        Unknown env id, a model whose basis does not match the env's spaces, or an env without
        a time limit and no ``max_steps``.
    """
    import gymnasium as gym

    from cvxlspi._validation import check_int

    if isinstance(model, (str, os.PathLike)):
        model = load_model(model)
    episodes = check_int(episodes, "episodes", minimum=1)
    env_id = env if isinstance(env, str) else getattr(getattr(env, "spec", None), "id", repr(env))
    if isinstance(env, str):
        check_env_id(env)
        env = gym.make(env, **({} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}))
    _check_model_matches_env(model, env)
    limit = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    if limit is None and max_steps is None and getattr(env.unwrapped, "max_episode_steps", None) is None:
        raise ValueError(f"env {env_id!r} has no time limit, so episodes could run for ever; pass max_steps "
                         "(--max-steps)")
    res = model.evaluate(env, n_episodes=episodes, seed=seed, max_steps=max_steps)
    lengths, returns = np.asarray(res.lengths), np.asarray(res.returns)
    return {
        "env": env_id, "episodes": episodes, "seed": seed,
        "mean_steps": float(lengths.mean()), "median_steps": float(np.median(lengths)),
        "min_steps": int(lengths.min()), "max_steps": int(lengths.max()),
        "mean_return": float(returns.mean()), "median_return": float(np.median(returns)),
        "std_return": float(returns.std()), "terminated": int(np.sum(res.terminated)),
        "lengths": lengths.astype(int).tolist(), "returns": returns.tolist(),
    }
