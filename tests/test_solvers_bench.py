"""Smoke tests of the in-loop helpers of cvxlspi_bench/solve.py (no timing is asserted)."""

from __future__ import annotations

import numpy as np

import solvers
from cvxlspi_bench import solve as bench


def test_policy_iteration_sequences_and_the_in_loop_table(tmp_path):
    seq = bench.cartpole_pi_sequence(n=300, M=3, steps=2, seed=0)
    assert len(seq) == 2 and seq[0][2] is None and seq[1][2].shape == (20,)
    res = bench.in_loop(seq, "tiny", repeat=1)
    assert res["all_optimal"] and len(res["steps"]) == 2
    assert all(r["warm_over_gram"] > 0 and r["warm_stage"] for r in res["steps"])
    # a captured sequence round-trips through an .npz without pickle
    out = {"n": 2}
    for k, (A, b, w) in enumerate(seq):
        out.update({f"A{k}": A, f"b{k}": b, f"w{k}": np.zeros(A.shape[1]) if w is None else w, f"has_w{k}": w is not None})
    np.savez(tmp_path / "seq.npz", **out)
    back = bench.load_sequence(tmp_path / "seq.npz")
    assert back[0][2] is None and np.array_equal(back[1][0], seq[1][0])


def test_lqr_sequence_kinds():
    seq = bench.lqr_pi_sequence(n=200, M=3, steps=2, kind="sqrt-lasso", lam=0.05, n_actions=5)
    A, b, _ = seq[1]
    sol = solvers.solve(solvers.SqrtLasso(A, b, lam=0.05), "cd")
    assert A.shape == (200, 10) and sol.status == "optimal"
