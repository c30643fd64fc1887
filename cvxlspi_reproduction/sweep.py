r"""Parallel sweeps over (configuration × dataset) tasks with worker-independent seeds.

A sweep is a list of :class:`Task` objects. Each task names a module-level function, a frozen
configuration, a string ``key`` (the configuration's identity) and a dataset ``index``. Its
random numbers come from :func:`derive_seed`, a pure function of ``(base_seed, key, index)``
built on :class:`numpy.random.SeedSequence` — never from a global or per-worker stream — so the
results of :func:`run_sweep` do not depend on ``n_jobs``, on the backend or on the order in
which workers pick up tasks.

Backends
--------
``backend="loky"`` (default) runs on local processes through :class:`joblib.Parallel`;
``backend="dask"`` sends the same tasks to a ``dask.distributed`` cluster via
``joblib.parallel_config(backend="dask")`` (optional extra ``cvxlspi[dask]``); ``scheduler`` is
the scheduler address (``"tcp://host:8786"``) or an existing ``distributed.Client`` /
``LocalCluster``; ``None`` starts a local cluster for the duration of the sweep.

Examples
--------
>>> from cvxlspi_reproduction.sweep import Task, run_sweep
>>> def draw(config, index, seeds):
...     return {"x": float(seeds.rng().standard_normal())}
>>> tasks = [Task(draw, config=None, key="demo", index=i, base_seed=0) for i in range(4)]
>>> a = run_sweep(tasks, n_jobs=1, progress=False)
>>> b = run_sweep(tasks, n_jobs=2, progress=False)
>>> [r.value for r in a] == [r.value for r in b]
True
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import time
import traceback
from dataclasses import dataclass, field
from typing import Any
from collections.abc import Callable, Sequence

import numpy as np

from cvxlspi.vocabulary import SCHEDULER_TIMEOUT

__all__ = ["Task", "TaskSeeds", "TaskResult", "derive_seed", "run_sweep", "check_scheduler", "BACKENDS",
           "SCHEDULER_TIMEOUT"]

BACKENDS = ("loky", "dask")


def _key_words(key: str) -> tuple[int, ...]:
    """Stable 4 × 32-bit words from a string (sha256; Python's ``hash`` is salted per process)."""
    digest = hashlib.sha256(key.encode("utf-8")).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def _check_seed(base_seed, name: str = "base_seed") -> int:
    if isinstance(base_seed, bool) or not isinstance(base_seed, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(base_seed).__name__} {base_seed!r}")
    if base_seed < 0:
        raise ValueError(f"{name} must be >= 0, got {base_seed}")
    return int(base_seed)


def derive_seed(base_seed: int, key: str, index: int) -> np.random.SeedSequence:
    """The seed of one task: a :class:`numpy.random.SeedSequence` of ``(base_seed, key, index)``.

    Parameters
    ----------
    base_seed : int >= 0
        The sweep's seed (``cvxlspi reproduce --seed``).
    key : str
        What the randomness is for, e.g. a configuration key or ``"data:lqr"``.
    index : int >= 0
        Dataset (repetition) index.

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence(base_seed, spawn_key=(*sha256(key)[:4 words], index))``: independent
        streams for different keys or indices, identical in every process.
    """
    base_seed = _check_seed(base_seed)
    if not isinstance(key, str):
        raise TypeError(f"key must be a str, got {type(key).__name__}")
    index = _check_seed(index, "index")
    return np.random.SeedSequence(base_seed, spawn_key=(*_key_words(key), index))


@dataclass(frozen=True)
class TaskSeeds:
    """Seeds handed to a task function.

    Attributes
    ----------
    base_seed, key, index :
        What the seeds are derived from.

    Methods give the task's own stream (:meth:`rng`, :meth:`integer`) and *named* streams shared
    by every task with the same ``(base_seed, name, index)`` (:meth:`named`) — used so that all
    configurations see the same dataset ``index`` (a paired comparison).
    """

    base_seed: int
    key: str
    index: int

    @property
    def sequence(self) -> np.random.SeedSequence:
        """The task's SeedSequence, :func:`derive_seed` ``(base_seed, key, index)``."""
        return derive_seed(self.base_seed, self.key, self.index)

    def rng(self) -> np.random.Generator:
        """A fresh generator on the task's stream (same numbers on every call)."""
        return np.random.default_rng(self.sequence)

    def integer(self) -> int:
        """The task's stream as one ``int`` (for APIs that take ``seed: int``)."""
        return int(self.sequence.generate_state(1, np.uint64)[0])

    def named(self, name: str, index: int | None = None) -> int:
        """An ``int`` seed for ``(base_seed, name, index)`` (``index`` defaults to the task's)."""
        ss = derive_seed(self.base_seed, name, self.index if index is None else index)
        return int(ss.generate_state(1, np.uint64)[0])


@dataclass(frozen=True)
class Task:
    """One unit of a sweep: ``fn(config, index, seeds)`` returning a JSON-able dict.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers).
    config : object
        Usually a frozen dataclass; passed through unchanged.
    key : str
        Identity of the configuration (seeds and result tables are keyed on it).
    index : int
        Dataset index.
    base_seed : int
    label : str, optional
        Shown in the progress bar (defaults to ``key``).
    """

    fn: Callable[..., Any]
    config: Any
    key: str
    index: int = 0
    base_seed: int = 0
    label: str = ""

    def __post_init__(self):
        if not callable(self.fn):
            raise TypeError(f"fn must be callable, got {type(self.fn).__name__}")
        if not isinstance(self.key, str):
            raise TypeError(f"key must be a str, got {type(self.key).__name__}")
        _check_seed(self.index, "index")
        _check_seed(self.base_seed)

    @property
    def seeds(self) -> TaskSeeds:
        return TaskSeeds(self.base_seed, self.key, self.index)


@dataclass(frozen=True)
class TaskResult:
    """Outcome of one :class:`Task`.

    ``value`` is what the task function returned (``None`` if it raised, then ``error`` holds
    the traceback). ``wall_time`` and ``cpu_time`` (seconds, the worker's process time) and
    ``worker`` (pid) are bookkeeping and excluded from equality, so sweeps run with different
    ``n_jobs`` compare equal.
    """

    key: str
    index: int
    value: Any
    error: str | None = None
    wall_time: float = field(default=0.0, compare=False)
    worker: int = field(default=0, compare=False)
    cpu_time: float = field(default=0.0, compare=False)

    @property
    def ok(self) -> bool:
        return self.error is None


def _blas_limit(n_threads: int | None):
    """Limit BLAS/OpenMP threads inside a task (threadpoolctl, when installed).

    Multi-threaded OpenBLAS spin-waits badly when workers already occupy every core: a
    2000 × 401 least-squares solve took 2–8 s with two BLAS threads on a loaded 2-core machine
    against 0.05 s with one. Tasks are the unit of parallelism here, so one thread each.
    """
    if n_threads is None:
        return contextlib.nullcontext()
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return contextlib.nullcontext()
    return threadpool_limits(limits=n_threads)


def _execute(task: Task, position: int, blas_threads: int | None = 1) -> tuple[int, TaskResult]:
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        with _blas_limit(blas_threads):
            value, error = task.fn(task.config, task.index, task.seeds), None
    except Exception:  # a failing configuration is a result, not a crashed sweep
        value, error = None, traceback.format_exc()
    res = TaskResult(task.key, task.index, value, error, time.perf_counter() - t0, os.getpid(),
                     time.process_time() - c0)
    return position, res


def import_dask():
    try:
        import distributed  # noqa: F401
        import joblib._dask  # noqa: F401  (registers the "dask" joblib backend)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "backend='dask' needs dask.distributed; install the optional extra: "
            "pip install 'cvxlspi[dask]'"
        ) from exc
    import distributed

    return distributed


@contextlib.contextmanager
def _backend_context(backend: str, n_jobs: int, scheduler):
    import joblib

    if backend == "loky":
        with joblib.parallel_config(backend="loky", n_jobs=n_jobs):
            yield
        return
    distributed = import_dask()
    with contextlib.ExitStack() as stack:
        if isinstance(scheduler, distributed.Client):
            client = scheduler
        elif scheduler is None:
            cluster = stack.enter_context(
                distributed.LocalCluster(n_workers=max(n_jobs, 1), threads_per_worker=1, processes=True,
                                         dashboard_address=None)
            )
            client = stack.enter_context(distributed.Client(cluster))
        elif isinstance(scheduler, str):
            client = stack.enter_context(_connect(distributed, scheduler, SCHEDULER_TIMEOUT))
        elif isinstance(scheduler, distributed.LocalCluster) or hasattr(scheduler, "scheduler_address"):
            client = stack.enter_context(distributed.Client(scheduler))
        else:
            raise TypeError(
                "scheduler must be None, an address string such as 'tcp://127.0.0.1:8786', a "
                f"distributed.Client or a cluster, got {type(scheduler).__name__}"
            )
        # n_jobs=-1: joblib lets dask use every worker of the cluster
        stack.enter_context(joblib.parallel_config(backend="dask", n_jobs=-1, wait_for_workers_timeout=60))
        del client
        yield


def _connect(distributed, address: str, timeout: float):
    """``distributed.Client(address)``, or a ``ValueError`` naming the address if it does not answer in time."""
    try:
        return distributed.Client(address, timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ValueError(f"scheduler {address!r} did not answer within {timeout:g} s ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]}); start one with `dask scheduler` or omit "
                         "--scheduler for a local cluster") from None


def check_scheduler(scheduler, timeout: float = SCHEDULER_TIMEOUT) -> None:
    """Contact a dask scheduler address once; a ``ValueError`` if it does not answer within ``timeout`` s.

    Clients and clusters (not addresses) are accepted as they are.
    """
    if not isinstance(scheduler, str):
        return
    distributed = import_dask()
    _connect(distributed, scheduler, timeout).close()


def check_parallel_options(n_jobs, backend, scheduler) -> None:
    """Validate the parallel options shared by :func:`run_sweep` and ``reproduce``."""
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)):
        raise TypeError(f"n_jobs must be an int, got {type(n_jobs).__name__} {n_jobs!r}")
    if n_jobs == 0 or n_jobs < -1:
        raise ValueError(f"n_jobs must be >= 1 or -1 (all cores), got {n_jobs}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if scheduler is not None and backend != "dask":
        raise ValueError(f"scheduler is only used with backend='dask', got backend={backend!r}")


def run_sweep(
    tasks: Sequence[Task],
    n_jobs: int = 1,
    backend: str = "loky",
    scheduler=None,
    progress: bool = True,
    desc: str = "sweep",
    blas_threads: int | None = 1,
) -> list[TaskResult]:
    """Run tasks, serially or in parallel, and return their results in task order.

    Parameters
    ----------
    tasks : sequence of Task
    n_jobs : int, default 1
        Local worker processes (``backend="loky"``); ``1`` runs in this process, ``-1`` uses
        every core. With ``backend="dask"`` and no ``scheduler``, the size of the local cluster.
    backend : {"loky", "dask"}
    scheduler : str or distributed.Client or cluster, optional
        Only for ``backend="dask"``: where to send the tasks (``None``: a temporary local cluster).
    progress : bool, default True
        A tqdm bar with the label of the last finished task.
    desc : str
        Progress-bar title.
    blas_threads : int or None, default 1
        BLAS threads per task (via threadpoolctl); ``None`` leaves the library default. One
        thread per task avoids oversubscription (tasks are the unit of parallelism).

    Returns
    -------
    list of TaskResult
        One per task, in the order of ``tasks``; equal (``==``) for any ``n_jobs``/backend.
        A task that raised has ``value=None`` and its traceback in ``error``.

    Raises
    ------
    TypeError, ValueError
        Bad arguments. ``ImportError`` naming the extra ``cvxlspi[dask]`` if dask is missing.
    """
    tasks = list(tasks)
    for i, t in enumerate(tasks):
        if not isinstance(t, Task):
            raise TypeError(f"tasks[{i}] must be a Task, got {type(t).__name__}")
    check_parallel_options(n_jobs, backend, scheduler)
    n_jobs = int(n_jobs)
    if n_jobs == -1:
        n_jobs = os.cpu_count() or 1

    from tqdm.auto import tqdm

    results: list[TaskResult | None] = [None] * len(tasks)
    bar = tqdm(total=len(tasks), desc=desc, disable=not progress, dynamic_ncols=True, leave=True)
    try:
        if backend == "loky" and n_jobs == 1:
            for i, t in enumerate(tasks):
                bar.set_postfix_str(t.label or t.key, refresh=False)
                pos, res = _execute(t, i, blas_threads)
                results[pos] = res
                bar.update(1)
        else:
            import joblib

            with _backend_context(backend, n_jobs, scheduler):
                par = joblib.Parallel(return_as="generator_unordered")
                for pos, res in par(joblib.delayed(_execute)(t, i, blas_threads) for i, t in enumerate(tasks)):
                    results[pos] = res
                    bar.set_postfix_str(tasks[pos].label or tasks[pos].key, refresh=False)
                    bar.update(1)
    finally:
        bar.close()
    return results  # type: ignore[return-value]

