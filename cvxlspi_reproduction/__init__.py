"""Reproduction of the thesis' numerical examples (chapter 6) and parallel sweeps.

- :func:`reproduce` — every figure and table of §6.1 (LQR) and §6.2 (Cart-Pole), with
  ``comparison.md`` and ``manifest.json`` (``cvxlspi reproduce``);
- :func:`run_one` — one configuration, a JSON-able summary (``cvxlspi run``);
- :func:`run_sweep` / :class:`Task` — joblib (loky or dask) sweeps with per-task seeds
  derived from (base seed, configuration key, data set index), independent of ``n_jobs``;
- :class:`LQRConfig`, :class:`CartPoleConfig` — frozen configurations of one learning run.
"""

from cvxlspi_reproduction.config import CartPoleConfig, LQRConfig
from cvxlspi_reproduction.reproduce import reproduce, run_one
from cvxlspi_reproduction.sweep import Task, TaskResult, TaskSeeds, derive_seed, run_sweep

__all__ = ["reproduce", "run_one", "run_sweep", "Task", "TaskResult", "TaskSeeds", "derive_seed", "LQRConfig",
           "CartPoleConfig"]
