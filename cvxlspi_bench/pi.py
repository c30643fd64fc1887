"""The ``pi`` benchmark: policy-iteration fit times on the thesis' configurations and the
separable-vs-naive greedy speed-up, measured side by side in one run, written as JSON.

Run as ``cvxlspi bench pi [--quick] [--out FILE]`` or ``python -m cvxlspi_bench.pi``.

Configurations (thesis §6.1.2 and §6.2):

- 1-D LQR, one 2000-step random-action trajectory: LSPI (LSTD-Q + ridge λ = 0.01, the
  thesis' best ℓ2 setting) with 100 / 200 / 500 Gaussian RBFs; BRPI + weighted
  square-root LASSO (WL1) with 26 / 101 / 401 Laplace features (M = 5, 10, 20);
  greedy step on the 201-point action grid.
- CartPoleBalance, 200 random episodes (~4400 transitions): BRPI + WL1 with 202 / 802
  Laplace features (``ActionBlocks(Laplace(M=10 | 20), 2)``), LSPI + ridge λ = 0.1 with
  200 / 400 / 800 RBFs (``ActionBlocks(GaussianRBF(100 | 200 | 400 centers,
  constant=False), 2)``).
- Linear system per iteration on Cart-Pole with 802 Laplace features: a fresh build
  against the incremental update over the rows whose next action changed.
- Scaling with N: fit time and peak memory of the chunked route for N = 10⁴, 10⁵ (and 10⁶
  with ``--max-n 1000000``), Cart-Pole data repeated to N, 802 features.
- The chunked route of ``chunk_size="auto"`` against the in-memory one, side by side
  (N = 10⁵; 2·10⁴ with ``--quick``), and with ``--max-n 1000000`` the peak memory of the
  defaults on 10⁶ LQR transitions × 401 features in a fresh process.
- With ``--dask-n N``: N Cart-Pole transitions (the batch tiled, jittered) written as ``.npz``
  shards and fitted from :meth:`~cvxlspi.Transitions.from_shards` on a ``LocalCluster`` of 2
  worker processes with ``memory_limit="2GiB"`` each: wall time and the peak resident memory
  of each worker and of this process (the client, with the scheduler) during the fit.
- Greedy step, n = 2000 states, 201 actions, p = 401 (Laplace M = 20 on (s, a)): the
  separable route (``basis.q_grid``, and the LSPI path with the cached state factor)
  against building every feature vector (``method="naive"``).

Every fit reports its iterations, convergence and the time split features / solve / greedy
from :attr:`cvxlspi.LSPI.history_`.
"""

from __future__ import annotations

import json
import platform
import time
import warnings

import numpy as np

__all__ = ["run_pi_bench", "main"]


def _lqr_data(seed=0):
    from cvxlspi.envs.lqr_env import LQREnv
    from cvxlspi.transitions import collect

    return collect(LQREnv(), n_steps=2000, seed=seed)


def _cartpole_data(seed=0):
    from cvxlspi.transitions import collect

    return collect("cvxlspi/CartPoleBalance-v0", n_episodes=200, seed=seed)


def _configs(quick: bool):
    from cvxlspi.bases import ActionBlocks, GaussianRBF, Laplace

    lqr_rbf = [100] if quick else [100, 200, 500]
    lqr_lap = [5] if quick else [5, 10, 20]
    cp_lap = [10] if quick else [10, 20]
    cp_rbf = [100] if quick else [100, 200, 400]
    out = []
    for n in lqr_rbf:
        out.append(("lqr", f"GaussianRBF x{n}", lambda n=n: GaussianRBF.uniform(n, low=[-8, -4], high=[8, 4], seed=0),
                    dict(evaluation="lstdq", regularizer="ridge", lam=0.01, solver="closed-form", gamma=0.99)))
    for M in lqr_lap:
        out.append(("lqr", f"Laplace M={M}", lambda M=M: Laplace(M=M),
                    dict(evaluation="brm", regularizer="wsqrt-lasso", solver="cd", gamma=0.99)))
    for M in cp_lap:
        out.append(("cartpole", f"ActionBlocks(Laplace M={M})", lambda M=M: ActionBlocks(Laplace(M=M), 2),
                    dict(evaluation="brm", regularizer="wsqrt-lasso", solver="cd", gamma=0.95, terminal="bootstrap")))
    for n in cp_rbf:
        out.append(("cartpole", f"ActionBlocks(GaussianRBF x{n})",
                    lambda n=n: ActionBlocks(GaussianRBF.uniform(n, low=[-0.25, -3.0], high=[0.25, 3.0], seed=0,
                                                                 constant=False, action_dim=0), 2),
                    dict(evaluation="lstdq", regularizer="ridge", lam=0.1, solver="closed-form", gamma=0.95)))
    return out


def _fit_one(env, name, make_basis, kw, data, max_iter):
    from cvxlspi.policy_iteration import LSPI

    model = LSPI(make_basis(), max_iter=max_iter, **kw)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(data)
    total = time.perf_counter() - t0
    h = model.history_
    return {
        "env": env,
        "basis": name,
        "n_features": int(model.n_features_),
        "n_samples": int(len(data.rewards)),
        **{k: v for k, v in kw.items()},
        "iterations": int(model.n_iter_),
        "converged": bool(model.converged_),
        "cycle_detected": bool(model.cycle_detected_),
        "stop_reason": getattr(model, "stop_reason_", None),
        "fit_time": total,
        "time_features": float(sum(r.time_features for r in h)),
        "time_solve": float(sum(r.time_solve for r in h)),
        "time_greedy": float(sum(r.time_greedy for r in h)),
        "time_per_iteration": total / max(1, model.n_iter_),
        "last_changed_share": float(h[-1].changed),
    }


def _best_of(fn, repeat):
    best = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _greedy_ratio(quick: bool):
    from cvxlspi.bases import Laplace
    from cvxlspi.greedy import GreedyStep, action_grid

    n = 200 if quick else 2000
    rng = np.random.default_rng(0)
    S = rng.uniform(-5, 5, (n, 1))
    A = rng.uniform(-3.3, 3.3, (n, 1))
    basis = Laplace(M=20).fit(np.vstack([S, [[6.0]]]), np.vstack([A, [[3.5]]]))
    w = rng.standard_normal(basis.n_features)
    grid = action_grid()  # 201 points in [-3, 3]
    sep = GreedyStep(basis, actions=grid, method="grid")
    naive = GreedyStep(basis, actions=grid, method="naive")
    sf = basis.state_factor(S)
    t_sep, i_sep = _best_of(lambda: sep.indices(w, S), 5)
    t_cached, i_cached = _best_of(lambda: sep.indices(w, None, state_factor=sf), 5)
    t_naive, i_naive = _best_of(lambda: naive.indices(w, S), 1 if not quick else 2)
    return {
        "n_states": n,
        "n_actions": int(len(grid)),
        "n_features": int(basis.n_features),
        "time_separable_q_grid": t_sep,
        "time_separable_cached_state_factor": t_cached,
        "time_naive_all_features": t_naive,
        "ratio_naive_over_separable": t_naive / t_sep,
        "ratio_naive_over_cached": t_naive / t_cached,
        "same_actions": bool(np.array_equal(i_sep, i_naive) and np.array_equal(i_cached, i_naive)),
        # the quick run's n = 200 is dominated by fixed overheads: its ratio is not the speed-up
        "representative": not quick,
        "note": ("quick run (n=200 states): NOT representative of the speed-up at the thesis' n=2000; "
                 "run without --quick") if quick else "thesis size n=2000",
    }


def _incremental_routes(data, quick: bool):
    """Per iteration: a fresh build of the linear system against the incremental update.

    Cart-Pole with ``ActionBlocks(Laplace(M=20), 2)`` (802 features, M = 10 / 202 features
    with ``quick``): an LSPI run gives the sequence of evaluated policies; both routes of
    :class:`~cvxlspi.evaluation.Evaluator` then build the systems of the same sequence, timed
    side by side (best of 3), with their largest relative difference.
    """
    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.evaluation import EvaluationData, Evaluator
    from cvxlspi.greedy import GreedyStep
    from cvxlspi.policy_iteration import LSPI, Improver

    M = 10 if quick else 20
    out = []
    for evaluation, kw in (("lstdq", dict(regularizer="ridge", lam=0.1)),
                           ("brm", dict(regularizer="ridge", lam=0.1, terminal="bootstrap"))):
        model = LSPI(ActionBlocks(Laplace(M=M), 2), gamma=0.95, evaluation=evaluation, max_iter=6, **kw)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit(data)
        ev_data = EvaluationData(data, model.basis_, 0.95, terminal=model.terminal)
        improve = Improver(GreedyStep(model.basis_), ev_data, 1)
        policies = [[np.zeros(len(data), dtype=np.int64)]] + [improve(r.weights).actions for r in model.history_]
        inc, ref = Evaluator(ev_data, evaluation), Evaluator(ev_data, evaluation, incremental=False)
        rows = []
        for k, acts in enumerate(policies, start=1):
            t_ref, s_ref = _best_of(lambda: ref.system(acts), 3)
            if k == 1:  # the first system is a fresh build on both routes
                t0 = time.perf_counter()
                s_inc = inc.system(acts)
                best = time.perf_counter() - t0
            else:  # timed from the previous policy's state, at each repeat
                best = np.inf
                for _ in range(3):
                    inc.system(policies[k - 2])
                    t0 = time.perf_counter()
                    s_inc = inc.system(acts)
                    best = min(best, time.perf_counter() - t0)
            diff = float(np.linalg.norm(s_inc.A - s_ref.A) / np.linalg.norm(s_ref.A))
            rows.append({"iteration": k, "rows_updated": inc.rows_updated, "time_fresh": t_ref,
                         "time_incremental": best, "ratio_incremental_over_fresh": best / t_ref,
                         "max_rel_diff": diff})
        out.append({"evaluation": evaluation, "n_features": int(model.n_features_), "n_samples": len(data),
                    "iterations": rows})
    return out


def _tiled_batch(base, n: int, seed: int = 0):
    """``n`` transitions: the Cart-Pole batch repeated, states jittered by 1e-3 (same layout and ranges)."""
    from cvxlspi.transitions import Transitions

    rng = np.random.default_rng(seed)
    idx = np.resize(np.arange(len(base)), n)
    jitter = 1e-3 * rng.standard_normal((n, base.states.shape[1]))
    return Transitions(base.states[idx] + jitter, base.actions[idx], base.rewards[idx],
                       base.next_states[idx] + jitter, base.terminated[idx], base.truncated[idx])


def _scale_with_n(base, sizes, chunk_size: int = 10_000, max_iter: int = 3):
    """Fit time and peak traced memory of the chunked route for each N (Cart-Pole, 802 features).

    LSPI (LSTD-Q, ridge λ = 0.1, γ = 0.95) with ``ActionBlocks(Laplace(M=20), 2)`` on
    :func:`_tiled_batch` data; the peak is measured by ``tracemalloc`` (numpy reports its
    buffers to it) over the fit alone, the batch itself excluded. The smallest N is also
    fitted in memory (``chunk_size=None``) for reference.
    """
    import tracemalloc

    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.policy_iteration import LSPI

    rows = []
    for n in sizes:
        data = _tiled_batch(base, n)
        # the in-memory reference holds several N x p matrices: only at the smallest N, and N <= 1e5
        for chunk in ([None, chunk_size] if n == sizes[0] and n <= 10**5 else [chunk_size]):
            model = LSPI(ActionBlocks(Laplace(M=20), 2), gamma=0.95, regularizer="ridge", lam=0.1,
                         max_iter=max_iter, chunk_size=chunk)
            tracemalloc.start()
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(data)
            elapsed = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1]
            tracemalloc.stop()
            h = model.history_
            rows.append({"n_samples": n, "n_features": int(model.n_features_), "chunk_size": chunk,
                         "iterations": len(h), "fit_time": elapsed, "peak_memory_mib": peak / 2**20,
                         "time_features": float(sum(r.time_features for r in h)),
                         "time_solve": float(sum(r.time_solve for r in h)),
                         "time_greedy": float(sum(r.time_greedy for r in h)),
                         "rows_updated": [r.rows_updated for r in h]})
        del data
    return rows


def _chunked_vs_in_memory(base, n: int, repeat: int = 2, max_iter: int = 3) -> dict:
    """The chunked route ``chunk_size="auto"`` takes beyond its memory limit against the in-memory one.

    Measured side by side, alternating A B A B on the same :func:`_tiled_batch` data (Cart-Pole,
    ``ActionBlocks(Laplace(M=20), 2)``, LSTD-Q ridge λ = 0.1, γ = 0.95): ``memory_limit=1``
    forces the chunked route with the default chunks, ``chunk_size=None`` the in-memory one.
    The ratio is of the time per iteration (the two routes round differently, so their
    iteration counts may differ).
    """
    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.policy_iteration import LSPI

    data = _tiled_batch(base, n)
    per_it = {"in_memory": [], "chunked": []}
    weights, chunk, p = {}, None, None
    for _ in range(repeat):
        for route, kw in (("in_memory", {"chunk_size": None}), ("chunked", {"memory_limit": 1.0})):
            model = LSPI(ActionBlocks(Laplace(M=20), 2), gamma=0.95, regularizer="ridge", lam=0.1, max_iter=max_iter,
                         **kw)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(data)
            per_it[route].append((time.perf_counter() - t0) / model.n_iter_)
            weights[route], p = model.weights_, model.n_features_
            if route == "chunked":
                chunk = model.chunk_size_
    ratios = [c / m for c, m in zip(per_it["chunked"], per_it["in_memory"])]
    w_m, w_c = weights["in_memory"], weights["chunked"]
    return {"n_samples": n, "n_features": int(p), "chunk_size": chunk, "repeat": repeat,
            "time_per_iteration_in_memory": per_it["in_memory"], "time_per_iteration_chunked": per_it["chunked"],
            "ratio_chunked_over_in_memory": float(np.median(ratios)), "target_ratio": 1.3,
            "max_rel_weight_diff": float(np.max(np.abs(w_c - w_m)) / max(float(np.max(np.abs(w_m))), 1e-300))}


_DEFAULTS_CHILD = """
import json, sys, time, warnings
import numpy as np
from cvxlspi import LSPI, Transitions
from cvxlspi.bases import Laplace
n = int(sys.argv[1])
rng = np.random.default_rng(0)
s = 2 * rng.standard_normal((n, 1)); a = rng.standard_normal((n, 1))
t = Transitions(s, a, -(s**2 + a**2).ravel(), 0.9 * s + a + 0.1 * rng.standard_normal((n, 1)),
                np.zeros(n, bool), np.zeros(n, bool))
def peak_mib():  # VmHWM: this process's own peak resident set (ru_maxrss would carry the parent's over exec)
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmHWM")) / 1024
before = peak_mib()
t0 = time.perf_counter()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    m = LSPI(Laplace(M=20), gamma=0.99, regularizer="ridge", lam=1e-6, solver="closed-form", max_iter=3).fit(t)
print(json.dumps({"fit_time": time.perf_counter() - t0, "chunk_size": m.chunk_size_, "n_features": m.n_features_,
                  "peak_rss_mib_before_fit": before, "peak_rss_mib": peak_mib()}))
"""


def _defaults_at_scale(n: int) -> dict:
    """Peak memory of ``LSPI(Laplace(M=20), ...)`` with no argument about memory, in a fresh process.

    1-D LQR transitions (z = [s, a], 401 features), LSTD-Q ridge, closed form, 3 iterations;
    the peak is the child process's own high-water resident set (Linux ``VmHWM``), the batch
    included.
    """
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _DEFAULTS_CHILD, str(n)], capture_output=True, text=True, check=True)
    return {"n_samples": n, **json.loads(out.stdout.strip().splitlines()[-1]), "target_peak_mib": 2048}


def _write_shards(base, n: int, n_shards: int, directory) -> list:
    """``n`` tiled Cart-Pole transitions as ``n_shards`` ``.npz`` files, one shard in memory at a time."""
    import os

    sizes = np.diff(np.linspace(0, n, n_shards + 1).astype(np.int64))
    paths = []
    for i, k in enumerate(sizes):
        paths.append(_tiled_batch(base, int(k), seed=i).save(os.path.join(directory, f"shard{i:03d}.npz")))
    return paths


def _dask_at_scale(base, n: int, n_shards: int = 20, M: int = 10, max_iter: int = 3, n_workers: int = 2,
                   memory_limit: str = "2GiB", interval: float = 0.25) -> dict:
    """The fit of ``n`` transitions read from shards by the workers of a ``LocalCluster``.

    LSPI (LSTD-Q, ridge λ = 0.1, γ = 0.95, ``max_iter`` iterations) with
    ``ActionBlocks(Laplace(M=M), 2)`` on :func:`_tiled_batch` data written as ``n_shards``
    shards; ``chunk_size="auto"``. Every ``interval`` seconds a thread samples the resident
    memory of each worker (``client.run``) and of this process; the peaks over the fit are
    reported, with the workers' memory before it.
    """
    import os
    import tempfile
    import threading

    import distributed
    import psutil

    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.policy_iteration import LSPI
    from cvxlspi.transitions import Transitions

    rss = lambda: psutil.Process().memory_info().rss  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        paths = _write_shards(base, n, n_shards, tmp)
        t_write = time.perf_counter() - t0
        disk = sum(os.path.getsize(p) for p in paths)
        cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                           memory_limit=memory_limit, dashboard_address=None)
        with cluster, distributed.Client(cluster) as client:
            before = client.run(rss)
            peaks, client_peak, stop = dict(before), rss(), threading.Event()

            def sample():
                nonlocal client_peak
                while not stop.is_set():
                    try:
                        for w, v in client.run(rss).items():
                            peaks[w] = max(peaks.get(w, 0), v)
                    except Exception:  # noqa: BLE001 - a worker restarting: the next sample sees it
                        pass
                    client_peak = max(client_peak, rss())
                    stop.wait(interval)

            sampler = threading.Thread(target=sample, daemon=True)
            client_before = rss()
            sampler.start()
            model = LSPI(ActionBlocks(Laplace(M=M), 2), gamma=0.95, regularizer="ridge", lam=0.1,
                         max_iter=max_iter, scheduler=client)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(Transitions.from_shards(paths))
            elapsed = time.perf_counter() - t0
            stop.set()
            sampler.join()
    h = model.history_
    mib = 2.0**-20
    return {"n_samples": n, "n_shards": n_shards, "n_features": int(model.n_features_), "chunk_size": model.chunk_size_,
            "n_workers": n_workers, "threads_per_worker": 1, "worker_memory_limit": memory_limit,
            "iterations": len(h), "fit_time": elapsed, "time_per_iteration": elapsed / max(1, len(h)),
            "time_features": float(sum(r.time_features for r in h)), "time_solve": float(sum(r.time_solve for r in h)),
            "time_greedy": float(sum(r.time_greedy for r in h)), "rows_updated": [r.rows_updated for r in h],
            "shards_write_time": t_write, "shards_disk_mib": disk * mib,
            "worker_rss_before_mib": sorted(v * mib for v in before.values()),
            "worker_peak_rss_mib": sorted(v * mib for v in peaks.values()),
            "max_worker_peak_rss_mib": max(peaks.values()) * mib, "target_worker_peak_mib": 2048,
            "client_rss_before_fit_mib": client_before * mib, "client_peak_rss_mib": client_peak * mib,
            "load_average_1min": os.getloadavg()[0],
            "note": f"peaks sampled every {interval:.2f} s (client.run of psutil RSS); the client process also runs "
                    "the scheduler; it holds the greedy actions (O(N) integers) and p x p statistics"}


def _lam_candidates(base, repeat: int = 1, max_iter: int = 20) -> dict:
    """``lam="auto"`` serial against ``n_jobs=2`` (threads, the default, and processes), side by side.

    The ``bench control`` protocol on ``base`` (Cart-Pole, 200 random episodes):
    ``ActionBlocks(Laplace(M=10), 2)``, γ = 0.95, the defaults (ridge, ``lam="auto"``, 8 λ).
    Serial runs with the machine's BLAS threads and with one (threadpoolctl); ``n_jobs=2``
    in threads (BLAS limited to cores // 2 meanwhile) and in processes (joblib's loky, one BLAS
    thread each). Each configuration runs ``repeat`` times, in turn; the 1-minute load
    average before each fit is recorded (the machine may be shared).
    """
    import contextlib
    import os

    from threadpoolctl import threadpool_info, threadpool_limits

    from cvxlspi import lam_selection
    from cvxlspi.bases import ActionBlocks, Laplace
    from cvxlspi.policy_iteration import LSPI

    configs = [("serial", 1, "threading", None), ("serial, 1 BLAS thread", 1, "threading", 1),
               ("n_jobs=2 threads", 2, "threading", None), ("n_jobs=2 processes", 2, "loky", None)]
    rows, ref, default = [], None, lam_selection.N_JOBS_BACKEND
    try:
        for rep in range(repeat):
            for name, n_jobs, backend, blas in configs:
                lam_selection.N_JOBS_BACKEND = backend
                model = LSPI(ActionBlocks(Laplace(M=10), 2), gamma=0.95, max_iter=max_iter, n_jobs=n_jobs)
                load = os.getloadavg()[0]
                t0 = time.perf_counter()
                with warnings.catch_warnings(), threadpool_limits(blas) if blas else contextlib.nullcontext():
                    warnings.simplefilter("ignore")
                    model.fit(base)
                elapsed = time.perf_counter() - t0
                ref = model if ref is None else ref
                rows.append({"config": name, "n_jobs": n_jobs, "backend": backend if n_jobs > 1 else None,
                             "blas_threads": blas, "repeat": rep, "fit_time": elapsed, "lam": model.lam_search_.lam,
                             "same_lam_as_serial": bool(model.lam_search_.lam == ref.lam_search_.lam),
                             "max_rel_weight_diff": float(np.abs(model.weights_ - ref.weights_).max()
                                                          / np.abs(ref.weights_).max()),
                             "load_average_1min_before": load})
    finally:
        lam_selection.N_JOBS_BACKEND = default
    best = {name: min(r["fit_time"] for r in rows if r["config"] == name) for name, *_ in configs}
    return {"n_samples": len(base), "n_lams": len(ref.lam_search_.lams), "n_features": int(ref.n_features_),
            "cpu_count": os.cpu_count(), "blas_threads_default": [i.get("num_threads") for i in threadpool_info()],
            "runs": rows, "best_fit_time": best,
            "speedup_threads_over_serial": best["serial"] / best["n_jobs=2 threads"],
            "speedup_threads_over_serial_1_blas_thread": best["serial, 1 BLAS thread"] / best["n_jobs=2 threads"],
            "speedup_processes_over_serial_1_blas_thread": best["serial, 1 BLAS thread"] / best["n_jobs=2 processes"]}


#: the smallest N of the scaling section (``--max-n`` below it leaves nothing to scale)
MIN_SCALE_N = 10**4


def run_pi_bench(quick: bool = False, out=None, max_n: int | None = None, dask_n: int | None = None,
                 lam_candidates: bool = False) -> dict:
    """Run the ``pi`` benchmark; return the results and write them as JSON to ``out`` (if given).

    Parameters
    ----------
    quick : bool, default False
        Small sizes (one configuration per family, n = 200 for the greedy ratio, 5 iterations).
    out : str or path-like, optional
        JSON output path.
    max_n : int, optional
        Largest N of the scaling section (N = 10⁴, 10⁵, 10⁶ up to it; default 10⁵, or 10⁴
        with ``quick``). ``max_n=10**6`` takes a few minutes.
    dask_n : int, optional
        N of the sharded fit on a ``LocalCluster`` (:func:`_dask_at_scale`); None: skipped.
    lam_candidates : bool, default False
        Also time ``lam="auto"`` serial against ``n_jobs=2`` (:func:`_lam_candidates`, a few minutes).

    Returns
    -------
    dict
        ``{"meta": ..., "fits": [...], "greedy": {...}, "incremental": [...], "scale_with_n": [...],
        "chunked_vs_in_memory": {...}, "defaults_at_scale": {...} or None, "dask_at_scale": {...} or None}``
        (``defaults_at_scale`` with ``max_n >= 10**6``, ``dask_at_scale`` with ``dask_n``).
    """
    import cvxlspi

    max_iter = 5 if quick else 20
    data = {"lqr": _lqr_data(), "cartpole": _cartpole_data()}
    fits = [_fit_one(env, name, make, kw, data[env], max_iter) for env, name, make, kw in _configs(quick)]
    greedy = _greedy_ratio(quick)
    incremental = _incremental_routes(data["cartpole"], quick)
    max_n = (10**4 if quick else 10**5) if max_n is None else int(max_n)
    scale = _scale_with_n(data["cartpole"], [n for n in (10**4, 10**5, 10**6) if n <= max_n] or [max_n])
    routes = _chunked_vs_in_memory(data["cartpole"], 2 * 10**4 if quick else 10**5)
    defaults = _defaults_at_scale(10**6) if max_n >= 10**6 else None
    on_dask = _dask_at_scale(data["cartpole"], int(dask_n)) if dask_n else None
    candidates = _lam_candidates(_cartpole_data(90001)) if lam_candidates else None
    result = {
        "meta": {
            "benchmark": "pi",
            "quick": bool(quick),
            "max_iter": max_iter,
            "cvxlspi": cvxlspi.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "machine": platform.machine(),
        },
        "fits": fits,
        "greedy": greedy,
        "incremental": incremental,
        "scale_with_n": scale,
        "chunked_vs_in_memory": routes,
        "defaults_at_scale": defaults,
        "dask_at_scale": on_dask,
        "lam_candidates": candidates,
    }
    if out is not None:
        with open(out, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=1)
    return result


def _print(result: dict) -> None:
    head = f"{'env':9s} {'basis':30s} {'p':>4s} {'N':>5s} {'eval':6s} {'reg':11s} {'solver':11s} {'it':>3s} " \
           f"{'conv':>4s} {'fit s':>7s} {'feat s':>7s} {'solve s':>7s} {'greedy s':>8s}"
    print(head)
    print("-" * len(head))
    for f in result["fits"]:
        print(f"{f['env']:9s} {f['basis']:30s} {f['n_features']:4d} {f['n_samples']:5d} {f['evaluation']:6s} "
              f"{f['regularizer']:11s} {f['solver']:11s} {f['iterations']:3d} {str(f['converged'])[0]:>4s} "
              f"{f['fit_time']:7.3f} {f['time_features']:7.3f} {f['time_solve']:7.3f} {f['time_greedy']:8.4f}")
    g = result["greedy"]
    print(f"\ngreedy step, n={g['n_states']} states x {g['n_actions']} actions, p={g['n_features']}: "
          f"separable {g['time_separable_q_grid'] * 1e3:.1f} ms, cached state factor "
          f"{g['time_separable_cached_state_factor'] * 1e3:.1f} ms, naive {g['time_naive_all_features']:.2f} s "
          f"-> {g['ratio_naive_over_separable']:.0f}x / {g['ratio_naive_over_cached']:.0f}x faster "
          f"(same actions: {g['same_actions']})")
    if not g.get("representative", True):
        print(f"NOTE: {g['note']}")
    print("\nscaling with N (Cart-Pole, LSTD-Q ridge, chunked statistics):")
    for r in result.get("scale_with_n", []):
        print(f"  N={r['n_samples']:8d}  p={r['n_features']}  chunk={str(r['chunk_size']):>6s}  it={r['iterations']}  "
              f"fit {r['fit_time']:7.2f} s (features {r['time_features']:.2f}, solve {r['time_solve']:.2f}, "
              f"greedy {r['time_greedy']:.2f})  peak {r['peak_memory_mib']:8.1f} MiB")
    r = result.get("chunked_vs_in_memory")
    if r:
        print(f"\nchunked (chunk_size='auto' beyond its limit, {r['chunk_size']} rows) vs in memory, N={r['n_samples']}, "
              f"p={r['n_features']}: time per iteration {r['ratio_chunked_over_in_memory']:.2f}x (target <= "
              f"{r['target_ratio']}), weights agree to {r['max_rel_weight_diff']:.1e}")
    d = result.get("dask_at_scale")
    if d:
        print(f"\nshards on a LocalCluster ({d['n_workers']} workers, {d['worker_memory_limit']} each), N={d['n_samples']}, "
              f"p={d['n_features']}: fit {d['fit_time']:.1f} s ({d['iterations']} iterations), worker peaks "
              f"{', '.join(f'{v:.0f}' for v in d['worker_peak_rss_mib'])} MiB, client peak "
              f"{d['client_peak_rss_mib']:.0f} MiB")
    c = result.get("lam_candidates")
    if c:
        print(f"\nlam='auto' on Cart-Pole ({c['n_samples']} transitions, {c['n_lams']} λ): best fit times "
              + ", ".join(f"{k} {v:.1f} s" for k, v in c["best_fit_time"].items()))
    d = result.get("defaults_at_scale")
    if d:
        print(f"defaults at N={d['n_samples']}, p={d['n_features']}: chunk_size_={d['chunk_size']}, peak "
              f"{d['peak_rss_mib']:.0f} MiB (target < {d['target_peak_mib']}), fit {d['fit_time']:.1f} s")
    for inc in result.get("incremental", []):
        print(f"\nlinear system per iteration, Cart-Pole {inc['evaluation']}, p={inc['n_features']}, "
              f"N={inc['n_samples']}: fresh build vs update over the changed rows")
        for r in inc["iterations"]:
            print(f"  iter {r['iteration']:2d}  rows {r['rows_updated']:6.1%}  fresh {r['time_fresh'] * 1e3:7.1f} ms  "
                  f"incremental {r['time_incremental'] * 1e3:7.1f} ms  ratio {r['ratio_incremental_over_fresh']:.2f}  "
                  f"rel diff {r['max_rel_diff']:.1e}")


def main(argv=None) -> int:
    """Command-line entry: ``cvxlspi bench pi [--quick] [--out FILE]``; returns 0."""
    from cvxlspi.cli import bench_parser
    from cvxlspi.fitting import atomic_path, check_output_path

    parser = bench_parser("pi", __doc__)
    parser.add_argument("--quick", action="store_true", help="small sizes")
    parser.add_argument("--out", default=None, help="JSON output path (default: bench_pi.json, bench_pi_quick.json "
                                                     "with --quick)")
    parser.add_argument("--max-n", type=int, default=None,
                        help=f"largest N of the scaling section, >= {MIN_SCALE_N} (default 1e5, 1e4 with --quick; "
                             "1000000 for 1e6)")
    parser.add_argument("--dask-n", type=int, default=None,
                        help="N of a sharded fit on a LocalCluster of 2 workers with 2 GiB each (default: skipped), "
                             "e.g. 10000000")
    parser.add_argument("--lam-candidates", action="store_true",
                        help="also time lam='auto' serial against n_jobs=2 (threads, processes)")
    args = parser.parse_args(argv)
    if args.dask_n is not None and args.dask_n < MIN_SCALE_N:
        parser.error(f"--dask-n must be >= {MIN_SCALE_N}, got {args.dask_n}")
    if args.max_n is not None and args.max_n < MIN_SCALE_N:
        parser.error(f"--max-n must be >= {MIN_SCALE_N} (the smallest N of the scaling section), got {args.max_n}")
    out = args.out or ("bench_pi_quick.json" if args.quick else "bench_pi.json")
    try:
        check_output_path(out, "--out")
    except ValueError as exc:
        parser.error(str(exc))
    result = run_pi_bench(quick=args.quick, out=None, max_n=args.max_n, dask_n=args.dask_n,
                          lam_candidates=args.lam_candidates)
    with atomic_path(out) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1)
    _print(result)
    print(f"\nwrote {out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
