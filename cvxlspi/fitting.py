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
- ``quadratic`` — :class:`~cvxlspi.bases.Quadratic` (continuous actions only).

For integer (discrete) actions the state basis is repeated per action
(:class:`~cvxlspi.bases.ActionBlocks`); for continuous ones it takes ``[s, a]``.
"""

from __future__ import annotations

import contextlib
import io as _io
import json
import math
import os
import time
import warnings
from pathlib import Path

import numpy as np

from cvxlspi import bases as _bases
from cvxlspi.io import load_batch
from cvxlspi.transitions import Transitions

__all__ = ["BASIS_SPECS", "make_basis", "fit_batch", "save_model", "load_model", "plot_history",
           "evaluate_model", "check_env_id"]

#: the ``--basis`` forms accepted by :func:`make_basis`
BASIS_SPECS = ("laplace:M", "rbf:N", "fourier:ORDER[:K]", "quadratic")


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
    from cvxlspi.experiments.reproduce import check_fit_size

    name, nums = _parse_spec(spec)
    ds = batch.n_states_dim
    discrete = batch.discrete
    da = 0 if discrete else batch.action_dim
    n_actions = int(batch.actions.max()) + 1 if discrete else None
    Z = batch.states if discrete else np.hstack([batch.states, batch.actions])
    if name == "quadratic":
        if discrete:
            raise ValueError(f"basis 'quadratic' is for continuous actions (the LQR), but the batch has discrete "
                             f"actions; use one of {', '.join(BASIS_SPECS[:3])}")
        return _bases.Quadratic(ds, da)
    n = nums[0]
    if n < 1 and not (name == "fourier" and n == 0):
        raise ValueError(f"basis {spec!r}: the number must be >= 1, got {n}")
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


class _IterationBar(_io.TextIOBase):
    """Advance a tqdm bar on each ``[LSPI] iter`` line that ``LSPI(verbose=True)`` prints.

    LSPI has no per-iteration callback; its verbose lines are the only signal, so they drive
    the bar (and are not printed).
    """

    def __init__(self, bar):
        self.bar, self._buf = bar, ""

    def write(self, text):
        self._buf += text
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            if line.startswith("[LSPI] iter"):
                self.bar.update(1)
                fields = dict(f.split("=", 1) for f in line.split() if "=" in f and not f.startswith("t="))
                self.bar.set_postfix({k: fields[k] for k in ("changed", "dw") if k in fields}, refresh=False)
        return len(text)


def fit_batch(data, basis="fourier:3", *, evaluation="lstdq", regularizer="ridge", lam="auto", gamma=0.99,
              solver=None, max_iter=20, terminal="zero", seed=0, progress=False):
    """Fit LSPI/BRPI on a batch; return ``(model, summary)``.

    Parameters
    ----------
    data : Transitions or str
        A batch, a ``.npz`` path (:meth:`Transitions.save`) or ``"minari:DATASET_ID"``.
    basis : str or Basis
        A specification for :func:`make_basis`, or a basis.
    evaluation, regularizer, lam, gamma, solver, max_iter, terminal
        As :class:`~cvxlspi.LSPI` (``solver=None``: closed form for none/ridge, ``cd`` otherwise;
        ``lam="auto"``, its default, and ``lam="cv"`` are passed through).
    seed : int, default 0
        RBF centers.
    progress : bool, default False
        A tqdm bar over the policy iterations.

    Returns
    -------
    model : LSPI
    summary : dict
        JSON-able: data size, basis, features, iterations, ``converged``, ``stop_reason``,
        ``cycle``, and the time split (features, solve, greedy, total).
    """
    from cvxlspi.experiments.config import default_solver
    from cvxlspi.policy_iteration import LSPI

    batch = load_batch(data)
    basis_obj = make_basis(basis, batch, seed=seed) if isinstance(basis, str) else basis
    if solver is None:
        solver = default_solver(regularizer) if isinstance(regularizer, str) else "cd"
    model = LSPI(basis_obj, gamma=gamma, evaluation=evaluation, regularizer=regularizer, lam=lam, solver=solver,
                 max_iter=max_iter, terminal=terminal, verbose=bool(progress))
    t0 = time.perf_counter()
    with contextlib.ExitStack() as stack:
        caught = stack.enter_context(warnings.catch_warnings(record=True))
        warnings.simplefilter("always")
        if progress:
            from tqdm.auto import tqdm

            bar = stack.enter_context(tqdm(total=max_iter, desc="policy iteration", unit="it", leave=True))
            stack.enter_context(contextlib.redirect_stdout(_IterationBar(bar)))
        model.fit(batch)
    wall = time.perf_counter() - t0
    hist = model.history_
    split = {k: round(float(sum(getattr(r, f"time_{k}") for r in hist)), 4) for k in ("features", "solve", "greedy")}
    split["total"] = round(wall, 4)
    summary = {
        "data": str(data) if not isinstance(data, Transitions) else "Transitions",
        "n_transitions": len(batch), "n_episodes": batch.n_episodes, "state_dim": batch.n_states_dim,
        "actions": "discrete" if batch.discrete else f"continuous({batch.action_dim})",
        "basis": basis if isinstance(basis, str) else repr(basis), "n_features": int(model.n_features_),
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
    path.write_text(json.dumps(_jsonable(d), indent=1, allow_nan=False), encoding="utf-8")
    return path


def _jsonable(x):
    from cvxlspi.experiments.report import jsonable

    return jsonable(x)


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
    try:
        model = LSPI.from_dict(d)
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"model file {str(path)!r} is not a saved cvxlspi model: {exc}") from None
    if not hasattr(model, "weights_"):
        raise ValueError(f"model file {str(path)!r} holds an unfitted model (no weights)")
    return model


def plot_history(model, path) -> Path:
    """A PNG of the per-iteration history: greedy actions changed, weight change, objective."""
    from cvxlspi.experiments.report import figure

    hist = model.history_
    k = [r.iteration for r in hist]
    fig, axes = figure(1, 3, figsize=(11, 3.2))
    axes[0].plot(k, [100 * r.changed for r in hist], "o-")
    axes[0].set(title="greedy actions changed", xlabel="iteration", ylabel="% of next states")
    dw = [r.weight_change if math.isfinite(r.weight_change) else np.nan for r in hist]
    axes[1].semilogy(k, dw, "o-")
    axes[1].set(title="relative weight change", xlabel="iteration", ylabel="‖w_k − w_{k−1}‖ / ‖w_k‖")
    axes[2].plot(k, [r.objective for r in hist], "o-")
    axes[2].set(title="evaluation objective", xlabel="iteration")
    fig.suptitle(f"{model.evaluation} + {model.regularizer}, {model.n_features_} features: "
                 f"{model.n_iter_} iterations, stop: {model.stop_reason_}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    import matplotlib.pyplot as plt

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
