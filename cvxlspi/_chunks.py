"""The parts of a chunked batch and where their work runs: in this process, or as dask tasks.

A chunked :class:`~cvxlspi.evaluation.EvaluationData` sees its batch as a list of *parts*:
row blocks of ``chunk_size`` rows of an in-memory batch, or the shards of a
:class:`~cvxlspi.transitions.ShardedTransitions`. :class:`Parts` maps a task over them, in
this process one part after another, or with a scheduler as dask tasks: a
``distributed.Client`` (in-memory parts are scattered to the workers once; shards are
loaded by the task that needs them, on its worker) or a dask scheduler name such as
``"threads"``. Sums of p × p statistics are reduced by a tree of tasks, so only the total
comes back. A task works through its part ``chunk_size`` rows at a time.
"""

from __future__ import annotations

import numpy as np

from cvxlspi._batch import BatchArrays
from cvxlspi._statistics import chunk_statistics, sum_statistics

__all__ = ["Parts", "batch_summary", "check_scheduler", "part_masks", "part_statistics", "part_statistics_change", "part_greedy",
           "part_summary"]


def check_scheduler(scheduler, name: str = "scheduler"):
    """``scheduler`` if it is None, a ``distributed.Client`` or a dask scheduler name; named errors otherwise."""
    if scheduler is None:
        return None
    if isinstance(scheduler, str):
        if not scheduler.strip():
            raise ValueError(f"{name} must be a dask scheduler name (e.g. 'threads', 'processes', 'sync') or a "
                             f"distributed.Client, got {scheduler!r}")
        return scheduler
    if hasattr(scheduler, "submit") and hasattr(scheduler, "gather"):
        return scheduler
    raise TypeError(f"{name} must be None, a distributed.Client or a dask scheduler name (str), got "
                    f"{type(scheduler).__name__} {scheduler!r:.80}")


def is_client(scheduler) -> bool:
    """True for a ``distributed.Client`` (anything with ``submit`` and ``gather``)."""
    return scheduler is not None and not isinstance(scheduler, str)


def _import_dask():
    try:
        import dask
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("scheduler= needs dask; install the optional extra: pip install 'cvxlspi[dask]'") from exc
    return dask


def _as_part(part_or_source, i: int):
    """A part as a BatchArrays: itself, or shard ``i`` of a ShardedTransitions loaded here."""
    if hasattr(part_or_source, "shard"):
        return BatchArrays.from_transitions(part_or_source.shard(i))
    return part_or_source


def _call(fn, part_or_source, i: int, *args):
    return fn(_as_part(part_or_source, i), *args)


class Parts:
    """A chunked batch as a list of parts, and the map of a task over them.

    Parameters
    ----------
    source : BatchArrays or ShardedTransitions
        An in-memory batch (parts of ``chunk_size`` rows) or shards on disk (one part each).
    chunk_size : int
        Rows per part of an in-memory batch, and rows a task handles at a time.
    scheduler : None, distributed.Client or str
        Where the tasks run (None: in this process).
    """

    def __init__(self, source, chunk_size: int, scheduler=None):
        self.source, self.chunk_size, self.scheduler = source, int(chunk_size), scheduler
        self.sharded = hasattr(source, "shard")
        if self.sharded:
            lengths = np.asarray(source.lengths, dtype=np.int64)
        else:
            n = source.n
            lengths = np.diff(np.r_[np.arange(0, n, self.chunk_size), n])
        self.offsets = np.concatenate([[0], np.cumsum(lengths)])
        # an in-memory batch is scattered to a cluster's workers once, here (threads may map at once)
        self._handles = (scheduler.scatter([self._local_handle(j) for j in range(self.n_parts)])
                         if is_client(scheduler) and not self.sharded else None)

    @property
    def n_parts(self) -> int:
        return len(self.offsets) - 1

    def rows(self, i: int) -> slice:
        """The rows of part ``i`` in the batch."""
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def split(self, x) -> list:
        """``x`` (one entry per transition) cut into the parts' rows."""
        return [x[self.rows(i)] for i in range(self.n_parts)]

    def local(self, i: int):
        """Part ``i`` in this process, as a BatchArrays (a shard is loaded)."""
        return _as_part(self._local_handle(i), i)

    def _local_handle(self, i: int):
        if self.sharded:
            return self.source
        r, s = self.rows(i), self.source
        pick = lambda x: None if x is None else x[r]  # noqa: E731
        return BatchArrays(s.states[r], s.actions[r], s.rewards[r], s.next_states[r], s.terminated[r],
                           s.truncated[r], pick(s.next_states2), s.discrete, pick(s.rewards2), pick(s.terminated2))

    def _handle(self, i: int):
        """What a task receives for part ``i``: the part, a scattered future of it, or the shards' description."""
        if self.sharded:
            return self.source
        return self._local_handle(i) if self._handles is None else self._handles[i]

    def map(self, fn, per_part=(), common=(), which=None, reduce: bool = False):
        """``fn(part, *per_part[k][i] for k, *common)`` for each part ``i`` (of ``which``, default all).

        Returns the list of results, or with ``reduce=True`` their :func:`sum_statistics`
        (a tree of tasks on a cluster), None when no part is mapped.
        """
        idx = list(range(self.n_parts)) if which is None else list(which)
        if not idx:
            return None if reduce else []
        args = [(fn, self._handle(i), i, *(a[j] for a in per_part), *common) for j, i in enumerate(idx)]
        if self.scheduler is None:
            out = [_call(*a) for a in args]
            return sum_statistics(out) if reduce else out
        if is_client(self.scheduler):
            client = self.scheduler
            futures = [client.submit(_call, *a, pure=False) for a in args]
            if not reduce:
                return client.gather(futures)
            while len(futures) > 1:  # pairwise sums: no single task holds every part's statistics
                futures = [client.submit(sum_statistics, futures[k: k + 2], pure=False)
                           for k in range(0, len(futures), 2)]
            return futures[0].result()
        dask = _import_dask()
        parts = [dask.delayed(_call, pure=False)(*a) for a in args]
        if not reduce:
            return list(dask.compute(*parts, scheduler=self.scheduler))
        while len(parts) > 1:
            parts = [dask.delayed(sum_statistics)(parts[k: k + 2]) for k in range(0, len(parts), 2)]
        return parts[0].compute(scheduler=self.scheduler)


def part_masks(part, terminal: str) -> list:
    """Per next-state set: 1.0 where the next state bootstraps, 0.0 for a terminated one under ``"zero"``."""
    zero = terminal == "zero"
    mask = (~part.terminated).astype(np.float64) if zero else np.ones(part.n)
    if part.terminated2 is not None and zero:
        mask2 = (~part.terminated2).astype(np.float64)
    else:
        mask2 = np.ones(part.n) if part.terminated2 is not None else mask
    return [mask] + ([mask2] if part.next_states2 is not None else [])


def _chunk_args(part, rows, basis, gamma, evaluation, terminal, actions, gram):
    """The :func:`chunk_statistics` arguments of ``rows`` of a part (``actions``: of those rows)."""
    masks = part_masks(part, terminal)
    n_sets = len(actions)
    r2 = part.rewards2 if part.rewards2 is not None else part.rewards
    return (basis, gamma, evaluation, part.states[rows], part.actions[rows], part.rewards[rows],
            [S[rows] for S in part.next_state_sets[:n_sets]], actions, [m[rows] for m in masks[:n_sets]],
            r2[rows], gram)


def part_statistics(part, actions, basis, gamma, evaluation, terminal, gram, chunk_size) -> dict:
    """The statistics of a part (:func:`chunk_statistics` summed over its chunks) under its next ``actions``."""
    stats = []
    for i in range(0, part.n, chunk_size):
        r = slice(i, min(i + chunk_size, part.n))
        stats.append(chunk_statistics(*_chunk_args(part, r, basis, gamma, evaluation, terminal,
                                                   [a[r] for a in actions], gram)))
    return sum_statistics(stats)


def part_statistics_change(part, rows_new_old, basis, gamma, evaluation, terminal, chunk_size) -> dict:
    """What the statistics of a part gain when ``rows`` change from the ``old`` next actions to the ``new``.

    ``rows_new_old`` is ``(rows, new, old)``: local row indices and the actions of those rows.
    """
    rows, new, old = rows_new_old
    out = []
    for i in range(0, rows.size, chunk_size):
        u, k = rows[i: i + chunk_size], slice(i, i + chunk_size)
        a = chunk_statistics(*_chunk_args(part, u, basis, gamma, evaluation, terminal, [x[k] for x in new], False))
        b = chunk_statistics(*_chunk_args(part, u, basis, gamma, evaluation, terminal, [x[k] for x in old], False))
        out.append({key: a[key] - b[key] for key in a})
    return sum_statistics(out)


def part_greedy(part, step, w, n_sets: int, chunk_size: int) -> list:
    """Greedy candidate indices of ``step`` at the part's next-state sets, chunk by chunk (one array per set)."""
    sets = part.next_state_sets[:n_sets]
    return [np.concatenate([step.indices(w, S[i: i + chunk_size]) for i in range(0, part.n, chunk_size)])
            for S in sets]


def part_summary(part) -> dict:
    """Column ranges of the states (with next states) and actions, the discrete actions seen, the terminations."""
    S = [part.states, *part.next_state_sets]
    A = part.actions.reshape(part.n, -1).astype(np.float64)
    return {"lo": np.min([s.min(axis=0) for s in S], axis=0), "hi": np.max([s.max(axis=0) for s in S], axis=0),
            "a_lo": A.min(axis=0), "a_hi": A.max(axis=0),
            "seen": np.unique(part.actions) if part.discrete else None,
            "n_terminated": int(part.terminated.sum()), "n": part.n}


def batch_summary(parts: Parts) -> dict:
    """:func:`part_summary` of every part, combined: what fitting a basis reads from a batch.

    Returns ``lo``/``hi`` (column ranges of states and next states), ``a_lo``/``a_hi`` (of the
    actions), ``seen`` (sorted discrete actions, or None), ``n_terminated`` and ``n``.
    """
    out = parts.map(part_summary)
    seen = None if out[0]["seen"] is None else np.unique(np.concatenate([o["seen"] for o in out]))
    return {"lo": np.min([o["lo"] for o in out], axis=0), "hi": np.max([o["hi"] for o in out], axis=0),
            "a_lo": np.min([o["a_lo"] for o in out], axis=0), "a_hi": np.max([o["a_hi"] for o in out], axis=0),
            "seen": seen, "n_terminated": sum(o["n_terminated"] for o in out), "n": sum(o["n"] for o in out)}
