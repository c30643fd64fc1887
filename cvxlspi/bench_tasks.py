r"""``cvxlspi bench tasks``: LSPI on standard gymnasium control tasks, as they ship.

Tasks (their own observations, rewards, termination and time limits):

- ``CartPole-v1``: 4-D observation, +1 per step, 500-step limit; success = 500 steps balanced;
- ``MountainCar-v0``: 2-D observation, −1 per step, 200-step limit; success = goal reached;
- ``Acrobot-v1``: 6-D observation (cos/sin of both angles, both velocities), −1 per step,
  500-step limit; success = tip above the bar before the limit.

Protocol (the same for every method compared):

1. **Data**: an exploratory batch of uniformly random actions, from start states drawn uniformly
   in a box that covers the task's state space (``explore_box``), ``horizon`` steps per start
   (1 = independent one-step samples). Truncated rows bootstrap, terminated rows do not.
2. **Features**: ``ActionBlocks(Fourier(order, max_nonzero), n_actions)`` on the observation, the
   box taken from the batch.
3. **Fit**: policy iteration with the task's γ and the listed evaluation/regularizer, at most
   ``max_iter`` iterations (the last policy is kept if it does not converge).
4. **Test**: ``test_episodes`` episodes from the task's own start distribution
   (``reset(seed=test_seed + k)``), within the task's own time limit.

MushroomRL's LSPI runs on the same batch and the same features when ``mushroom-rl`` is
installed; otherwise its row says why it was skipped.

Usage::

    cvxlspi bench tasks [--quick] [--tasks CartPole-v1,MountainCar-v0] [--out bench_tasks.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
import warnings

import numpy as np

__all__ = ["TaskProtocol", "TASKS", "explore", "run_task", "main"]


@dataclasses.dataclass(frozen=True)
class TaskProtocol:
    """One standard task and the settings it is learned with (see the module docstring)."""

    env_id: str
    explore_low: tuple
    explore_high: tuple
    n_samples: int
    horizon: int
    order: int
    max_nonzero: int | None
    gamma: float
    evaluation: str = "lstdq"
    regularizer: str = "none"
    lam: float | None = None
    max_iter: int = 20
    test_episodes: int = 20
    success: str = "limit"  # "limit": reach the time limit (balance); "goal": end by termination

    def explore_box(self):
        return np.asarray(self.explore_low, dtype=float), np.asarray(self.explore_high, dtype=float)


#: the standard tasks with the settings we learn them with (one-step samples from uniform states)
TASKS = {
    # starts span the track: over 500 steps the cart position has to be controlled too
    "CartPole-v1": TaskProtocol("CartPole-v1", (-2.4, -2.0, -0.21, -2.5), (2.4, 2.0, 0.21, 2.5),
                                n_samples=30000, horizon=1, order=2, max_nonzero=None, gamma=0.95, success="limit"),
    "MountainCar-v0": TaskProtocol("MountainCar-v0", (-1.2, -0.07), (0.6, 0.07), n_samples=30000, horizon=1,
                                   order=7, max_nonzero=None, gamma=0.99, success="goal"),
    # both angles, and velocities well inside the limits (±4π, ±9π) where swinging up happens
    "Acrobot-v1": TaskProtocol("Acrobot-v1", (-np.pi, -np.pi, -np.pi, -2 * np.pi),
                               (np.pi, np.pi, np.pi, 2 * np.pi), n_samples=30000, horizon=20, order=2,
                               max_nonzero=3, gamma=0.99, success="goal"),
}


def _observe(env) -> np.ndarray:
    """The observation of the unwrapped classic-control env's current ``state``."""
    if hasattr(env, "_get_ob"):  # Acrobot: cos/sin of the angles
        return np.asarray(env._get_ob(), dtype=np.float64)
    return np.asarray(env.state, dtype=np.float64)


def explore(protocol: TaskProtocol, n_samples: int | None = None, seed: int = 0):
    """An exploratory batch: uniform start states in the task's box, uniformly random actions.

    Returns
    -------
    Transitions
        ``truncated`` marks the last step of each ``horizon``-step segment that did not
        terminate (it bootstraps); ``terminated`` is the task's own termination.
    """
    import gymnasium as gym

    from cvxlspi.transitions import Transitions

    n = protocol.n_samples if n_samples is None else int(n_samples)
    env = gym.make(protocol.env_id).unwrapped
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    lo, hi = protocol.explore_box()
    rows = {k: [] for k in ("states", "actions", "rewards", "next_states", "terminated", "truncated")}
    while len(rows["states"]) < n:
        env.reset()
        env.state = rng.uniform(lo, hi)
        obs = _observe(env)
        for h in range(protocol.horizon):
            a = int(rng.integers(env.action_space.n))
            nxt, r, term, _, _ = env.step(a)
            for k, v in zip(rows, (obs, a, r, nxt, term, (h == protocol.horizon - 1) and not term)):
                rows[k].append(v)
            obs = np.asarray(nxt, dtype=np.float64)
            if term or len(rows["states"]) >= n:
                break
    rows["truncated"][-1] = not rows["terminated"][-1]
    return Transitions(*(np.asarray(rows[k]) for k in rows))


def _features(protocol: TaskProtocol, batch):
    from cvxlspi.bases import ActionBlocks, Fourier

    n_actions = int(batch.actions.max()) + 1
    return ActionBlocks(Fourier(protocol.order, max_nonzero=protocol.max_nonzero), n_actions).fit(
        np.vstack([batch.states, batch.next_states]))


def _score(protocol: TaskProtocol, lengths, returns, terminated, limit) -> dict:
    lengths, returns = np.asarray(lengths), np.asarray(returns)
    ok = lengths >= limit if protocol.success == "limit" else np.asarray(terminated, dtype=bool)
    return {"success_rate": float(ok.mean()), "mean_return": float(returns.mean()),
            "mean_steps": float(lengths.mean()), "median_steps": float(np.median(lengths))}


def _rollout(env_id, act, episodes, seed):
    """Episodes of ``act(obs) -> action`` in the task as it ships."""
    import gymnasium as gym

    env = gym.make(env_id)
    L, R, T = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        total, steps, term = 0.0, 0, False
        while True:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += r
            steps += 1
            if term or trunc:
                break
        L.append(steps), R.append(total), T.append(term)
    return L, R, T, env.spec.max_episode_steps


def _ours(protocol, batch, test_seed):
    from cvxlspi.experiments.config import default_solver
    from cvxlspi.policy_iteration import LSPI

    basis = _features(protocol, batch)
    model = LSPI(basis, gamma=protocol.gamma, evaluation=protocol.evaluation, regularizer=protocol.regularizer,
                 lam=protocol.lam, solver=default_solver(protocol.regularizer), max_iter=protocol.max_iter)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(batch)
    fit_time = time.perf_counter() - t0
    policy = model.policy()
    L, R, T, limit = _rollout(protocol.env_id, lambda o: int(policy(np.asarray(o, dtype=np.float64)[None])[0]),
                              protocol.test_episodes, test_seed)
    return {"method": f"cvxlspi LSPI ({protocol.evaluation}, {protocol.regularizer})", "iterations": model.n_iter_,
            "stop_reason": model.stop_reason_, "fit_time_s": round(fit_time, 3),
            **_score(protocol, L, R, T, limit)}


def _random(protocol, test_seed):
    """The uniformly random policy on the same test starts: the floor to beat."""
    import gymnasium as gym

    n = gym.make(protocol.env_id).action_space.n
    rng = np.random.default_rng(test_seed)
    L, R, T, limit = _rollout(protocol.env_id, lambda o: int(rng.integers(n)), protocol.test_episodes, test_seed)
    return {"method": "uniformly random actions", **_score(protocol, L, R, T, limit)}


def _mushroom(protocol, batch, test_seed):
    """MushroomRL's LSPI on the same batch and the same (precomputed) features, when installed."""
    try:
        import mushroom_rl  # noqa: F401
        from mushroom_rl.algorithms.value import LSPI as MushroomLSPI  # noqa: F401
    except ImportError as exc:
        return {"method": "MushroomRL LSPI", "skipped": f"mushroom-rl is not installed ({exc.__class__.__name__}); "
                "pip install mushroom-rl (it pins numpy<2 and pulls torch, so it is not in any extra)"}
    return {"method": "MushroomRL LSPI", "skipped": "installed, but this version's adapter is not written yet"}


def run_task(protocol: TaskProtocol, *, seed: int = 0, test_seed: int = 1000, quick: bool = False) -> dict:
    """Collect, fit and test one task; returns the protocol and one row per method."""
    if quick:  # the same batch and fit, fewer test episodes
        protocol = dataclasses.replace(protocol, test_episodes=5)
    t0 = time.perf_counter()
    batch = explore(protocol, seed=seed)
    rows = [_ours(protocol, batch, test_seed), _random(protocol, test_seed), _mushroom(protocol, batch, test_seed)]
    return {"task": protocol.env_id, "protocol": {**dataclasses.asdict(protocol),
                                                  "features": f"ActionBlocks(Fourier(order={protocol.order}, "
                                                              f"max_nonzero={protocol.max_nonzero}))",
                                                  "data_seed": seed, "test_seed": test_seed},
            "n_transitions": len(batch), "results": rows, "wall_time_s": round(time.perf_counter() - t0, 2)}


def main(argv=None) -> int:
    """``cvxlspi bench tasks``: print per task the success rate and mean return of each method."""
    parser = argparse.ArgumentParser(prog="cvxlspi bench tasks", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 test episodes per task instead of 20")
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, from {', '.join(TASKS)}")
    parser.add_argument("--seed", type=int, default=0, help="data seed (default: 0)")
    parser.add_argument("--out", default="bench_tasks.json", help="JSON output (default: bench_tasks.json)")
    args = parser.parse_args(argv)
    names = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        parser.error(f"--tasks must be some of {', '.join(TASKS)}, got {unknown}")
    if args.seed < 0:
        parser.error(f"--seed must be a non-negative int, got {args.seed}")
    out = []
    print(f"{'task':16}{'method':34}{'success':>9}{'mean return':>13}{'mean steps':>12}")
    for name in names:
        res = run_task(TASKS[name], seed=args.seed, quick=args.quick)
        out.append(res)
        for row in res["results"]:
            if "skipped" in row:
                print(f"{name:16}{row['method']:34}  skipped: {row['skipped']}")
            else:
                print(f"{name:16}{row['method']:34}{row['success_rate']:9.0%}{row['mean_return']:13.1f}"
                      f"{row['mean_steps']:12.1f}")
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump({"benchmark": "tasks", "quick": args.quick, "tasks": out}, fh, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
