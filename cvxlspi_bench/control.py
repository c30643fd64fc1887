r"""``cvxlspi bench control``: do the learned policies balance Cart-Pole, with no hand-tuning?

The protocol, read top to bottom:

1. **Data.** ``n_datasets`` batches of 200 episodes of the uniformly random policy on
   ``cvxlspi/CartPoleBalance-v0`` (time limit 200), collected with seeds
   ``data_seed + i`` (default 90001, …: seeds no test uses), cached per process.
2. **Features.** ``ActionBlocks(Laplace(M=10), n_actions=2)`` (202 features), γ = 0.95,
   ``max_iter = 20``.
3. **Settings.** Each is a set of :class:`~cvxlspi.LSPI` keyword arguments
   (:data:`SETTINGS`): the defaults (ridge, ``lam="auto"``) and ridge with ``lam="cv"``,
   each with the three ``select`` rules, the former default (fixed λ = 1e-6), LASSO with
   ``lam="auto"``, unregularized LSTD-Q, the hyper-parameter-free SPICE-weighted
   square-root LASSO, and the thesis' settings.
4. **Test.** Each learned policy runs ``n_test = 10`` greedy episodes on
   ``gymnasium.make("cvxlspi/CartPoleBalance-v0", max_episode_steps=500)``, reset with
   seeds ``test_seed + k`` (the same for every setting and dataset).
5. **Figures.** Per setting: the share of datasets whose *median* test episode reaches
   500 steps with its Wilson 95 % interval, the median and the 10th percentile of the
   datasets' medians, the share of all test episodes that reach 500, and the data seeds
   (``--data-seed``: choose on some seeds, report on others).

MushroomRL's LSPI is reported as skipped, with the reason (:func:`run_mushroom`): the
package cannot be installed next to numpy 2; its algorithm is the ``"none"`` setting.

Run ``cvxlspi bench control [--quick] [--out FILE.json] [--n-datasets N] [--settings a,b]``.
``--quick`` is a smoke run (2 datasets, 3 test episodes of up to 100 steps, 5 iterations).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import warnings

import numpy as np

__all__ = ["SETTINGS", "ControlProtocol", "control_dataset", "main", "run", "run_setting", "test_episodes",
           "wilson_interval"]

ENV_ID = "cvxlspi/CartPoleBalance-v0"

#: name -> (LSPI keyword arguments beyond basis and gamma, description)
SETTINGS: dict[str, tuple[dict, str]] = {
    "defaults": ({}, "LSPI(basis, gamma): LSTD-Q, ridge, lam='auto' (one run per λ in {0, 1e-9, …, 1e-3} per sample; "
                     "the policy with the best return in a linear model of the batch), closed form"),
    "defaults-average": ({"select": "average"}, "defaults, select='average' (mean weights of the cycle)"),
    "defaults-best-residual": ({"select": "best-residual"},
                               "defaults, select='best-residual' (lowest Bellman optimality residual)"),
    "defaults-model-return": ({"select": "model-return"},
                              "defaults, select='model-return' (the iterate whose policy earns most in the batch model)"),
    "ridge-1e-6": ({"lam": None}, "ridge, fixed λ = 1e-6 per sample (lam=None; the default before lam='auto')"),
    "lasso-auto": ({"regularizer": "lasso"}, "LASSO on LSTD-Q, lam='auto' (7 λ from λ_max down to 1e-3·λ_max), cd"),
    "ridge-cv": ({"lam": "cv"}, "ridge, lam='cv': 5-fold CV by episode at every step (projected Bellman error)"),
    "ridge-cv-average": ({"lam": "cv", "select": "average"}, "ridge, lam='cv', select='average'"),
    "ridge-cv-best-residual": ({"lam": "cv", "select": "best-residual"}, "ridge, lam='cv', select='best-residual'"),
    "none": ({"regularizer": "none"}, "unregularized LSTD-Q (what MushroomRL's LSPI computes)"),
    "lstdq-wsqrt-lasso": ({"regularizer": "wsqrt-lasso"},
                          "hyper-parameter-free: SPICE-weighted sqrt-LASSO on the LSTD-Q system (former default)"),
    "thesis-lspi-l2": ({"regularizer": "ridge", "lam": 0.01, "scale": "sum"},
                       "thesis: LSPI L2-0.01 on the unnormalised A (scale='sum')"),
    "thesis-brpi-wl1": ({"evaluation": "brm", "regularizer": "wsqrt-lasso"},
                        "thesis: BRPI with the weighted square-root LASSO (SPICE weights, hyper-parameter-free)"),
}


@dataclasses.dataclass(frozen=True)
class ControlProtocol:
    """Budgets of the benchmark (full protocol or ``--quick`` smoke run)."""

    n_datasets: int = 10
    n_episodes: int = 200
    M: int = 10
    gamma: float = 0.95
    max_iter: int = 20
    n_test: int = 10
    test_steps: int = 500
    data_seed: int = 90001
    test_seed: int = 12345

    @classmethod
    def quick(cls) -> ControlProtocol:
        """The smoke-run budgets of ``--quick``."""
        return cls(n_datasets=2, n_episodes=50, max_iter=5, n_test=3, test_steps=100)

    def to_dict(self) -> dict:
        """The budgets as written to the JSON, with the environment and the basis."""
        return dict(dataclasses.asdict(self), env=ENV_ID, basis=f"ActionBlocks(Laplace(M={self.M}), n_actions=2)")


@functools.lru_cache(maxsize=32)
def control_dataset(n_episodes: int, seed: int):
    """``n_episodes`` random-policy episodes of ``cvxlspi/CartPoleBalance-v0`` (cached per process)."""
    import gymnasium as gym

    from cvxlspi.transitions import collect

    return collect(gym.make(ENV_ID), n_episodes=n_episodes, seed=seed)


def make_basis(M: int = 10):
    from cvxlspi import bases

    return bases.ActionBlocks(bases.Laplace(M, action_dim=0), n_actions=2)


def test_episodes(predict, n_test: int, max_steps: int, seed: int) -> np.ndarray:
    """Steps of ``n_test`` greedy episodes (reset seeds ``seed + k``), run in lockstep.

    ``predict`` maps a batch of observations ``(m, 2)`` to actions; it is called once per
    time step for all live episodes.
    """
    import gymnasium as gym

    envs = [gym.make(ENV_ID, max_episode_steps=max_steps) for _ in range(n_test)]
    obs = np.array([env.reset(seed=seed + k)[0] for k, env in enumerate(envs)], dtype=np.float64)
    steps = np.zeros(n_test, dtype=np.int64)
    alive = np.ones(n_test, dtype=bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        acts = np.asarray(predict(obs[idx])).reshape(-1)
        for j, a in zip(idx, acts):
            o, _r, terminated, truncated, _ = envs[j].step(int(a))
            obs[j] = o
            steps[j] += 1
            alive[j] = not (terminated or truncated)
    for env in envs:
        env.close()
    return steps


def wilson_interval(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval of a binomial share ``k/n`` (95 % by default): the share of data sets."""
    if n <= 0:
        return (0.0, 1.0)
    p, z2 = k / n, z * z
    denom = 1.0 + z2 / n
    center = (p + z2 / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / denom
    return (float(max(0.0, center - half)), float(min(1.0, center + half)))


def _summary(name, description, per_dataset, protocol) -> dict:
    steps = np.array([d["steps"] for d in per_dataset])
    medians = np.median(steps, axis=1)
    at_limit = int(np.sum(medians >= protocol.test_steps))
    return {
        "setting": name,
        "description": description,
        "datasets_at_limit": at_limit,
        "n_datasets": len(per_dataset),
        # robustness over data sets, not one draw: the spread of the medians and an interval on the share
        "median_of_medians": float(np.median(medians)),
        "p10_of_medians": float(np.percentile(medians, 10)),
        "share_datasets_wilson95": list(wilson_interval(at_limit, len(per_dataset))),
        "data_seeds": [protocol.data_seed + i for i in range(len(per_dataset))],
        "share_datasets_at_limit": float(np.mean(medians >= protocol.test_steps)),
        "share_episodes_at_limit": float(np.mean(steps >= protocol.test_steps)),
        "medians": medians.tolist(),
        "runs": per_dataset,
    }


def run_setting(name: str, kwargs: dict, protocol: ControlProtocol, description: str = "") -> dict:
    """Fit and test one setting on every dataset of the protocol."""
    from cvxlspi import LSPI

    per = []
    for i in range(protocol.n_datasets):
        data = control_dataset(protocol.n_episodes, protocol.data_seed + i)
        model = LSPI(make_basis(protocol.M), gamma=protocol.gamma, max_iter=protocol.max_iter, **kwargs)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # non-convergence is recorded in the run, not printed
            model.fit(data)
        t_fit = time.perf_counter() - t0
        steps = test_episodes(model.predict, protocol.n_test, protocol.test_steps, protocol.test_seed)
        lams = [getattr(r, "lam", None) for r in model.history_]
        per.append({"data_seed": protocol.data_seed + i, "n_samples": len(data), "steps": steps.tolist(),
                    "median": float(np.median(steps)), "n_iter": model.n_iter_, "converged": model.converged_,
                    "stop_reason": model.stop_reason_, "selected_iteration": getattr(model, "selected_iteration_", None),
                    "lam": lams if any(v is not None for v in lams) else None, "fit_time": round(t_fit, 3)})
    return _summary(name, description, per, protocol)


def run_mushroom(protocol: ControlProtocol) -> dict:
    """MushroomRL's LSPI on the same data and features — or a ``skipped`` record saying why.

    mushroom-rl 1.10 pins ``numpy==1.24.4`` and ``torch==2.5.1``, which cannot be installed
    next to this project's numpy 2, so the row is skipped when the package is absent. Its
    ``LSPI.fit`` (``mushroom_rl/algorithms/value/batch_td/lspi.py``) solves the unregularized
    LSTD-Q system ``A = ΦᵀC`` (``np.linalg.solve``, ``pinv`` when singular) with the next
    Q zeroed at absorbing states and stops when ``‖w − w_old‖ ≤ 0.01``: the ``"none"``
    setting computes the same fixed points.
    """
    try:
        import mushroom_rl  # noqa: F401  (optional)
    except ImportError:
        return {"setting": "mushroomrl-lspi", "skipped": (
            "mushroom-rl is not installed (1.10 pins numpy==1.24.4 and torch==2.5.1, incompatible with numpy 2); "
            "its LSPI is unregularized LSTD-Q, as in the 'none' setting")}
    return {"setting": "mushroomrl-lspi", "skipped": "mushroom-rl is installed but no adapter to its "
            "Dataset/Features API is shipped for this version; compare with the 'none' setting"}


def run(protocol: ControlProtocol, settings=None, mushroom: bool = True, progress=print) -> dict:
    names = list(SETTINGS) if settings is None else list(settings)
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown}; known: {list(SETTINGS)}")
    out = {"benchmark": "control", "protocol": protocol.to_dict(), "settings": []}
    for name in names:
        kwargs, desc = SETTINGS[name]
        t0 = time.perf_counter()
        res = run_setting(name, kwargs, protocol, desc)
        res["time"] = round(time.perf_counter() - t0, 2)
        out["settings"].append(res)
        if progress:
            lo, hi = res["share_datasets_wilson95"]
            progress(f"{name:18s} datasets at {protocol.test_steps}: {res['datasets_at_limit']}/{res['n_datasets']}"
                     f" (95 % {lo:.0%}-{hi:.0%})  episodes at {protocol.test_steps}: {res['share_episodes_at_limit']:.0%}"
                     f"  median of medians {res['median_of_medians']:.0f}, 10th pct {res['p10_of_medians']:.0f}"
                     f"  ({res['time']:.0f} s)")
    if mushroom:
        res = run_mushroom(protocol)
        out["settings"].append(res)
        if progress:
            if "skipped" in res:
                progress(f"mushroomrl-lspi    skipped: {res['skipped']}")
            else:
                progress(f"mushroomrl-lspi    datasets at {protocol.test_steps}: {res['datasets_at_limit']}/"
                         f"{res['n_datasets']}  episodes at {protocol.test_steps}: {res['share_episodes_at_limit']:.0%}")
    return out


def main(argv=None) -> int:
    from cvxlspi.cli import bench_parser
    from cvxlspi.fitting import atomic_path, check_output_path

    parser = bench_parser("control", __doc__)
    parser.add_argument("--quick", action="store_true", help="smoke run: 2 datasets, short episodes")
    parser.add_argument("--out", default="bench_control.json", help="JSON output (default: bench_control.json)")
    parser.add_argument("--n-datasets", type=int, default=None, help="number of datasets (default 10; quick 2)")
    parser.add_argument("--settings", default=None, help=f"comma-separated subset of {','.join(SETTINGS)}")
    parser.add_argument("--data-seed", type=int, default=None,
                        help="seed of the first data set (default 90001); choose settings on some seeds, report "
                             "on others")
    parser.add_argument("--no-mushroom", action="store_true", help="do not run MushroomRL even when installed")
    args = parser.parse_args(argv)
    protocol = ControlProtocol.quick() if args.quick else ControlProtocol()
    if args.n_datasets is not None:
        if args.n_datasets < 1:
            parser.error(f"--n-datasets must be >= 1, got {args.n_datasets}")
        protocol = dataclasses.replace(protocol, n_datasets=args.n_datasets)
    if args.data_seed is not None:
        if args.data_seed < 0:
            parser.error(f"--data-seed must be >= 0, got {args.data_seed}")
        protocol = dataclasses.replace(protocol, data_seed=args.data_seed)
    names = None if args.settings is None else [s.strip() for s in args.settings.split(",") if s.strip()]
    try:
        check_output_path(args.out, "--out")
    except ValueError as exc:
        parser.error(str(exc))
    try:
        out = run(protocol, names, mushroom=not args.no_mushroom)
    except ValueError as exc:
        parser.error(str(exc))
    with atomic_path(args.out) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(out, fh, indent=1)
    print(f"wrote {args.out}")
    return 0
