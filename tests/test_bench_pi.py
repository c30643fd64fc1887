"""Smoke tests of cvxlspi_bench.pi's side-by-side rows (no timing is asserted)."""

import numpy as np
import pytest

from cvxlspi import collect
from cvxlspi_bench import pi


def test_chunked_vs_in_memory_row_compares_the_two_routes_on_one_batch():
    base = collect("cvxlspi/CartPoleBalance-v0", n_episodes=20, seed=0)
    row = pi._chunked_vs_in_memory(base, 600, repeat=1, max_iter=2)
    assert row["n_samples"] == 600 and row["n_features"] == 802
    assert row["chunk_size"] is not None  # the forced limit took the chunked route
    assert len(row["time_per_iteration_in_memory"]) == len(row["time_per_iteration_chunked"]) == 1
    assert np.isfinite(row["ratio_chunked_over_in_memory"]) and row["ratio_chunked_over_in_memory"] > 0
    assert row["max_rel_weight_diff"] < 1e-6  # the same statistics, summed in another order


@pytest.mark.slow  # starts a LocalCluster of worker processes
def test_dask_at_scale_row_fits_shards_on_a_local_cluster():
    base = collect("cvxlspi/CartPoleBalance-v0", n_episodes=20, seed=0)
    row = pi._dask_at_scale(base, 20_000, n_shards=3, max_iter=2)
    assert row["n_samples"] == 20_000 and row["n_shards"] == 3 and row["n_features"] == 202
    assert row["iterations"] >= 1 and len(row["worker_peak_rss_mib"]) == 2
    assert all(p >= b for p, b in zip(row["worker_peak_rss_mib"], row["worker_rss_before_mib"]))
    assert row["max_worker_peak_rss_mib"] == max(row["worker_peak_rss_mib"]) and row["target_worker_peak_mib"] == 2048
