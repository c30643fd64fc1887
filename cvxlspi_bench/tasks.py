r"""``cvxlspi bench tasks``: LSPI on standard gymnasium control tasks, as they ship.

Tasks (their own observations, rewards, termination and time limits):

- ``CartPole-v1``: 4-D observation, +1 per step, 500-step limit; success = 500 steps balanced;
- ``MountainCar-v0``: 2-D observation, −1 per step, 200-step limit; success = goal reached;
- ``Acrobot-v1``: 6-D observation (cos/sin of both angles, both velocities), −1 per step,
  500-step limit; success = tip above the bar before the limit;
- ``Pendulum-v1`` (continuous torque in [−2, 2]): 3-D observation (cos θ, sin θ, θ̇), reward
  −(θ² + 0.1 θ̇² + 0.001 u²) per step, 200-step limit, no termination; success = an episode
  return ≥ −250 (the target: mean return ≥ −250 over the 20 test episodes; random actions
  reach about −1200);
- ``MountainCarContinuous-v0`` (continuous force in [−1, 1]): 2-D observation, −0.1 u² per step
  and +100 at the goal, 999-step limit; success = goal reached (target: ≥ 90 % of the episodes).

Protocol (the same for every method compared):

1. **Data**: an exploratory batch of uniformly random actions (uniform in the ``Box`` bounds for
   continuous actions), from start states drawn uniformly in a box that covers the task's state
   space (``explore_box``), ``horizon`` steps per start (1 = independent one-step samples).
   Truncated rows bootstrap, terminated rows do not.
2. **Features**: ``ActionBlocks(Fourier(order, max_nonzero), n_actions)`` on the observation for
   discrete actions, ``Fourier(order, max_nonzero)`` on ``[observation, action]`` for continuous
   ones; the box taken from the batch.
3. **Fit**: policy iteration with the task's γ and the listed evaluation/regularizer, at most
   ``max_iter`` iterations (the last policy is kept if it does not converge). Continuous
   actions are maximised over ``action_points`` evenly spaced actions spanning the ``Box``.
4. **Test**: ``test_episodes`` episodes from the task's own start distribution
   (``reset(seed=test_seed + k)``), within the task's own time limit.

Anchors, on request, on the same batch and test episodes: ``--with-mushroom`` runs MushroomRL's own
``LSPI`` on the same features in a virtualenv of its own (:mod:`cvxlspi_bench.mushroom`), as it
ships and with the features of terminal next states zeroed (our ``"none"`` LSTD-Q);
``--with-fqi`` runs fitted Q-iteration with extremely randomized trees (:mod:`cvxlspi_bench.fqi`)
on the discrete tasks. Otherwise their rows say they were not requested, or why they were skipped.

Usage::

    cvxlspi bench tasks [--quick] [--tasks CartPole-v1,Pendulum-v1] [--out bench_tasks.json]
                        [--with-mushroom] [--with-fqi]
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings

import numpy as np

from cvxlspi.transitions import EXPLORING_HORIZONS

__all__ = ["TaskProtocol", "TASKS", "explore", "run_task", "main"]


@dataclasses.dataclass(frozen=True)
class TaskProtocol:
    """One standard task and the settings it is learned with (see the module docstring)."""

    env_id: str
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
    success: str = "limit"  # "limit": reach the time limit (balance); "goal": end by termination;
    # "return": an episode return >= target_return
    target_return: float | None = None
    action_points: int = 201  # greedy candidates per action dimension (continuous actions)

    def explore_box(self):
        """The start-state box of the exploring starts (:data:`cvxlspi.transitions.EXPLORING_BOXES`)."""
        from cvxlspi.transitions import EXPLORING_BOXES

        return tuple(np.asarray(b, dtype=float) for b in EXPLORING_BOXES[self.env_id])


#: the standard tasks with the settings we learn them with (one-step samples from uniform states)
TASKS = {
    # starts span the track: over 500 steps the cart position has to be controlled too
    "CartPole-v1": TaskProtocol("CartPole-v1", n_samples=30000, horizon=1, order=2, max_nonzero=None, gamma=0.95,
                                success="limit"),
    "MountainCar-v0": TaskProtocol("MountainCar-v0", n_samples=30000, horizon=1,
                                   order=7, max_nonzero=None, gamma=0.99, success="goal"),
    # both angles, and velocities well inside the limits (±4π, ±9π) where swinging up happens
    "Acrobot-v1": TaskProtocol("Acrobot-v1", n_samples=30000, horizon=EXPLORING_HORIZONS["Acrobot-v1"], order=2,
                               max_nonzero=3, gamma=0.99, success="goal"),
    # continuous torque: Q on [cos θ, sin θ, θ̇, u], starts over the circle and the speed limits
    "Pendulum-v1": TaskProtocol("Pendulum-v1", n_samples=30000, horizon=1, order=3,
                                max_nonzero=None, gamma=0.95, success="return", target_return=-250.0,
                                action_points=41),
    "MountainCarContinuous-v0": TaskProtocol("MountainCarContinuous-v0", n_samples=30000, horizon=1, order=5,
                                             max_nonzero=None, gamma=0.99,
                                             success="goal", action_points=21),
}


def _observe(env) -> np.ndarray:
    """The observation of the unwrapped classic-control env's current ``state``."""
    if hasattr(env, "_get_ob"):  # Acrobot: cos/sin of the angles
        return np.asarray(env._get_ob(), dtype=np.float64)
    if hasattr(env, "_get_obs"):  # Pendulum: cos/sin of the angle
        return np.asarray(env._get_obs(), dtype=np.float64)
    return np.asarray(env.state, dtype=np.float64)


def _box(space):
    return space.low.astype(np.float64), space.high.astype(np.float64)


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
    discrete = hasattr(env.action_space, "n")
    rows = {k: [] for k in ("states", "actions", "rewards", "next_states", "terminated", "truncated")}
    while len(rows["states"]) < n:
        env.reset()
        env.state = rng.uniform(lo, hi)
        obs = _observe(env)
        for h in range(protocol.horizon):
            a = int(rng.integers(env.action_space.n)) if discrete else rng.uniform(*_box(env.action_space))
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

    if not batch.discrete:  # Q on [s, a]; LSPI fits the box on the batch
        return Fourier(protocol.order, max_nonzero=protocol.max_nonzero)
    n_actions = int(batch.actions.max()) + 1
    return ActionBlocks(Fourier(protocol.order, max_nonzero=protocol.max_nonzero), n_actions).fit(
        np.vstack([batch.states, batch.next_states]))


def _candidates(protocol: TaskProtocol, env_id: str):
    """Greedy candidates of a continuous task: ``action_points`` per dimension over the ``Box``."""
    import gymnasium as gym

    from cvxlspi.greedy import action_grid

    space = gym.make(env_id).action_space
    if hasattr(space, "n"):
        return None
    lo, hi = _box(space)
    return action_grid(lo, hi, n=protocol.action_points, action_dim=lo.size)


def _score(protocol: TaskProtocol, lengths, returns, terminated, limit) -> dict:
    lengths, returns = np.asarray(lengths), np.asarray(returns)
    if protocol.success == "return":
        ok = returns >= protocol.target_return
    else:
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
    from cvxlspi_reproduction.config import default_solver
    from cvxlspi.policy_iteration import LSPI

    basis = _features(protocol, batch)
    model = LSPI(basis, gamma=protocol.gamma, evaluation=protocol.evaluation, regularizer=protocol.regularizer,
                 lam=protocol.lam, solver=default_solver(protocol.regularizer), max_iter=protocol.max_iter,
                 actions=_candidates(protocol, protocol.env_id))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(batch)
    fit_time = time.perf_counter() - t0
    policy = model.policy()
    if batch.discrete:
        act = lambda o: int(policy(np.asarray(o, dtype=np.float64)[None])[0])  # noqa: E731
    else:
        act = lambda o: np.asarray(policy(np.asarray(o, dtype=np.float64)[None])[0], dtype=np.float32)  # noqa: E731
    L, R, T, limit = _rollout(protocol.env_id, act, protocol.test_episodes, test_seed)
    return {"method": f"cvxlspi LSPI ({protocol.evaluation}, {protocol.regularizer})", "iterations": model.n_iter_,
            "stop_reason": model.stop_reason_, "fit_time_s": round(fit_time, 3),
            **_score(protocol, L, R, T, limit)}


def _random(protocol, test_seed):
    """The uniformly random policy on the same test starts: the floor to beat."""
    import gymnasium as gym

    space = gym.make(protocol.env_id).action_space
    rng = np.random.default_rng(test_seed)
    if hasattr(space, "n"):
        act = lambda o: int(rng.integers(space.n))  # noqa: E731
    else:
        act = lambda o: rng.uniform(*_box(space)).astype(np.float32)  # noqa: E731
    L, R, T, limit = _rollout(protocol.env_id, act, protocol.test_episodes, test_seed)
    return {"method": "uniformly random actions", **_score(protocol, L, R, T, limit)}


def _greedy_act(basis, w):
    return lambda o: int(np.argmax(basis.q_values(w, np.asarray(o, dtype=np.float64)[None])[0]))


def _mushroom(protocol, batch, test_seed, requested: bool = False):
    """MushroomRL's LSPI on the same batch and features (:mod:`cvxlspi_bench.mushroom`), or skipped rows.

    Two rows: as it ships, and with ψ(s') = 0 at terminated rows (the LSTD-Q of our ``"none"``).
    """
    from cvxlspi_bench import mushroom as mr

    methods = ("MushroomRL LSPI", "MushroomRL LSPI (terminal features zeroed)")
    if not requested:
        return [{"method": m, "skipped": "not requested (--with-mushroom makes MushroomRL's own venv once and runs it)"}
                for m in methods]
    if not batch.discrete:
        return [{"method": m, "skipped": "MushroomRL's LSPI has discrete actions only"} for m in methods]
    try:
        python = mr.ensure_venv(create=True)
    except mr.MushroomUnavailable as exc:
        return [{"method": m, "skipped": str(exc)} for m in methods]
    basis = _features(protocol, batch)  # fitted on states and next states, as LSPI fits its copy
    rows = []
    for method, zero in zip(methods, (False, True)):
        try:
            (res,) = mr.run_lspi([(batch, basis, protocol.gamma, protocol.max_iter)], python=python,
                                 zero_terminal_features=zero)
        except mr.MushroomUnavailable as exc:
            rows.append({"method": method, "skipped": str(exc)})
            continue
        L, R, T, limit = _rollout(protocol.env_id, _greedy_act(basis, res.weights[-1]), protocol.test_episodes, test_seed)
        rows.append({"method": method, "iterations": res.n_iter, "stop_reason": res.stop, "fit_time_s": round(res.fit_time, 3),
                     "feature_rel_diff": res.feature_error, "versions": res.versions, **_score(protocol, L, R, T, limit)})
    return rows


def _fqi(protocol, batch, test_seed, requested: bool = False, seed: int = 0):
    """Tree-based fitted Q-iteration (:class:`cvxlspi_bench.fqi.FQI`) on the same batch, or a skipped row."""
    from cvxlspi_bench.fqi import FQI, sklearn_missing

    method = "FQI extra trees (Ernst et al. 2005)"
    if not requested:
        return {"method": method, "skipped": "not requested (--with-fqi; needs the fqi extra, scikit-learn)"}
    if not batch.discrete:
        return {"method": method, "skipped": f"discrete tasks only here: the max over {protocol.action_points} candidate "
                "actions would cost that many forest predictions per sample and iteration"}
    reason = sklearn_missing()
    if reason:
        return {"method": method, "skipped": reason}
    model = FQI(protocol.gamma, seed=seed).fit(batch)
    L, R, T, limit = _rollout(protocol.env_id, lambda o: int(model.predict(np.asarray(o, dtype=np.float64))[0]),
                              protocol.test_episodes, test_seed)
    return {"method": method, "iterations": model.n_iter, "fit_time_s": round(model.fit_time_, 3),
            **_score(protocol, L, R, T, limit)}


def run_task(protocol: TaskProtocol, *, seed: int = 0, test_seed: int = 1000, quick: bool = False,
             mushroom: bool = False, fqi: bool = False) -> dict:
    """Collect, fit and test one task; returns the protocol and one row per method (anchors skipped unless requested)."""
    if quick:  # the same batch and fit, fewer test episodes
        protocol = dataclasses.replace(protocol, test_episodes=5)
    t0 = time.perf_counter()
    batch = explore(protocol, seed=seed)
    rows = [_ours(protocol, batch, test_seed), _random(protocol, test_seed), *_mushroom(protocol, batch, test_seed, mushroom),
            _fqi(protocol, batch, test_seed, fqi)]
    fourier = f"Fourier(order={protocol.order}, max_nonzero={protocol.max_nonzero})"
    features = (f"ActionBlocks({fourier}) on the observation" if batch.discrete else
                f"{fourier} on [observation, action]; greedy over {protocol.action_points} actions per dimension "
                "spanning the action Box")
    lo, hi = protocol.explore_box()
    return {"task": protocol.env_id, "protocol": {**dataclasses.asdict(protocol), "explore_low": lo.tolist(),
                                                  "explore_high": hi.tolist(), "features": features,
                                                  "data_seed": seed, "test_seed": test_seed},
            "n_transitions": len(batch), "results": rows, "wall_time_s": round(time.perf_counter() - t0, 2)}


def main(argv=None) -> int:
    """``cvxlspi bench tasks``: print per task the success rate and mean return of each method."""
    from cvxlspi.cli import bench_parser, seed_type
    from cvxlspi.fitting import atomic_path, check_output_path

    parser = bench_parser("tasks", __doc__)
    parser.add_argument("--quick", action="store_true", help="5 test episodes per task instead of 20")
    parser.add_argument("--tasks", default=",".join(TASKS), help=f"comma-separated, from {', '.join(TASKS)}")
    parser.add_argument("--seed", type=seed_type, default=0, help="data seed, >= 0 (default: 0)")
    parser.add_argument("--out", default="bench_tasks.json", help="JSON output (default: bench_tasks.json)")
    parser.add_argument("--with-mushroom", action="store_true",
                        help="also run MushroomRL's LSPI in its own venv (made once under the user cache directory)")
    parser.add_argument("--with-fqi", action="store_true",
                        help="also run fitted Q-iteration with extra trees on the discrete tasks (the fqi extra)")
    args = parser.parse_args(argv)
    names = [t.strip() for t in args.tasks.split(",") if t.strip()]
    unknown = [t for t in names if t not in TASKS]
    if unknown:
        parser.error(f"--tasks must be some of {', '.join(TASKS)}, got {unknown}")
    try:
        check_output_path(args.out, "--out")
    except ValueError as exc:
        parser.error(str(exc))
    out = []
    w = max(16, *(len(n) + 2 for n in names))
    print(f"{'task':{w}}{'method':34}{'success':>9}{'mean return':>13}{'mean steps':>12}")
    for name in names:
        res = run_task(TASKS[name], seed=args.seed, quick=args.quick, mushroom=args.with_mushroom, fqi=args.with_fqi)
        out.append(res)
        for row in res["results"]:
            if "skipped" in row:
                print(f"{name:{w}}{row['method']:34}  skipped: {row['skipped']}")
            else:
                print(f"{name:{w}}{row['method']:34}{row['success_rate']:9.0%}{row['mean_return']:13.1f}"
                      f"{row['mean_steps']:12.1f}")
    with atomic_path(args.out) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump({"benchmark": "tasks", "quick": args.quick, "tasks": out}, fh, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
