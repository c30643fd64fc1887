"""Tests of cvxlspi.experiments: seeds, sweeps (serial = loky = dask), configs, reproduce, run_one.

Expected values come from independent routes: the seed derivation is recomputed here from
hashlib + SeedSequence, serial results are the reference for parallel ones, and the headline LQR
number is checked against the oracle's DARE gain (python-control), not against our own output.
"""

import hashlib
import json
import sys

import numpy as np
import pytest

from cvxlspi.experiments import CartPoleConfig, LQRConfig, Task, derive_seed, reproduce, run_one, run_sweep
from cvxlspi.experiments.config import config_from_dict, config_to_dict
from cvxlspi.lqr import LQR

K_STAR = float(LQR.thesis_1d().optimal_gain()[0, 0])


def _draw(config, index, seeds):
    """A task whose result depends only on its seeds (and the config)."""
    rng = seeds.rng()
    return {"x": rng.standard_normal(3).tolist(), "data": seeds.named("data"), "scale": config}


def _boom(config, index, seeds):
    raise ValueError(f"bad config {config}")


def _lqr_tasks():
    from cvxlspi.experiments.lqr import lqr_task

    cfgs = [LQRConfig(evaluation="lstdq"), LQRConfig(evaluation="brm", max_iter=5)]
    return [Task(lqr_task, c, c.key, i, base_seed=3) for c in cfgs for i in range(2)]


# ------------------------------------------------------------------------------------------ seeds
def test_derive_seed_matches_independent_construction():
    digest = hashlib.sha256(b"cfg-a").digest()
    words = tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))
    expected = np.random.SeedSequence(7, spawn_key=(*words, 2)).generate_state(4)
    np.testing.assert_array_equal(derive_seed(7, "cfg-a", 2).generate_state(4), expected)
    states = {tuple(derive_seed(b, k, i).generate_state(2)) for b in (0, 1) for k in ("a", "b") for i in (0, 1)}
    assert len(states) == 8  # distinct streams for distinct (base, key, index)


@pytest.mark.parametrize("bad, exc", [(-1, ValueError), (1.5, TypeError), (True, TypeError)])
def test_derive_seed_rejects_bad_seed(bad, exc):
    with pytest.raises(exc, match="base_seed"):
        derive_seed(bad, "k", 0)


# ------------------------------------------------------------------------------------------ sweeps
def test_sweep_results_independent_of_n_jobs():
    tasks = [Task(_draw, config=s, key=f"k{s}", index=i, base_seed=11) for s in range(3) for i in range(4)]
    serial = run_sweep(tasks, n_jobs=1, progress=False)
    parallel = run_sweep(tasks, n_jobs=2, progress=False)
    assert serial == parallel
    assert [r.key for r in serial] == [t.key for t in tasks]  # task order, whatever the completion order
    # different seeds for different tasks, same named data seed for the same index
    assert len({tuple(r.value["x"]) for r in serial}) == len(tasks)
    assert serial[0].value["data"] == serial[4].value["data"]  # index 0 of keys k0 and k1


def test_sweep_real_lspi_serial_equals_loky():
    tasks = _lqr_tasks()
    serial = run_sweep(tasks, n_jobs=1, progress=False)
    parallel = run_sweep(tasks, n_jobs=2, progress=False)
    assert all(r.ok for r in serial), [r.error for r in serial]
    strip = [{k: v for k, v in r.value.items() if k != "time"} for r in serial]
    assert strip == [{k: v for k, v in r.value.items() if k != "time"} for r in parallel]
    # LSPI with the exact basis lands near the DARE gain on every data set
    for r in serial[:2]:
        assert abs(r.value["gain"] - K_STAR) < 0.01


@pytest.mark.parametrize("processes", [False, True])
def test_sweep_on_dask_localcluster_equals_serial(processes):
    distributed = pytest.importorskip("distributed")
    tasks = [Task(_draw, config=s, key=f"k{s}", index=i, base_seed=5) for s in range(2) for i in range(3)]
    tasks += _lqr_tasks()[:2]
    serial = run_sweep(tasks, n_jobs=1, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=processes,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        on_dask = run_sweep(tasks, backend="dask", scheduler=client, progress=False)
        by_address = run_sweep(tasks[:3], backend="dask", scheduler=cluster.scheduler_address, progress=False)
    strip = lambda rs: [{k: v for k, v in r.value.items() if k != "time"} for r in rs]  # noqa: E731
    assert strip(on_dask) == strip(serial)
    assert strip(by_address) == strip(serial[:3])


def test_sweep_captures_task_errors():
    res = run_sweep([Task(_boom, config=1, key="b"), Task(_draw, config=2, key="d")], progress=False)
    assert not res[0].ok and "ValueError: bad config 1" in res[0].error and res[0].value is None
    assert res[1].ok


def test_sweep_bad_arguments():
    t = [Task(_draw, None, "k")]
    with pytest.raises(ValueError, match="n_jobs"):
        run_sweep(t, n_jobs=0, progress=False)
    with pytest.raises(TypeError, match="n_jobs"):
        run_sweep(t, n_jobs=2.0, progress=False)
    with pytest.raises(ValueError, match="backend"):
        run_sweep(t, backend="ray", progress=False)
    with pytest.raises(ValueError, match="scheduler"):
        run_sweep(t, scheduler="tcp://x:1", progress=False)
    with pytest.raises(TypeError, match="tasks\\[0\\]"):
        run_sweep([lambda: 0], progress=False)
    with pytest.raises(TypeError, match="fn"):
        Task(3, None, "k")


def test_dask_missing_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(ImportError, match=r"cvxlspi\[dask\]"):
        run_sweep([Task(_draw, None, "k")], backend="dask", progress=False)


# ------------------------------------------------------------------------------------------ configs
def test_config_validation_and_round_trip():
    with pytest.raises(ValueError, match="lam is required"):
        LQRConfig(regularizer="ridge")
    with pytest.raises(ValueError, match="lam must be None"):
        CartPoleConfig(regularizer="wsqrt-lasso", lam=0.1)
    with pytest.raises(ValueError, match="gamma"):
        LQRConfig(gamma=1.0)
    with pytest.raises(ValueError, match=r"2\*\(M\*\*2 \+ 1\)"):
        CartPoleConfig(basis="laplace", size=801)  # the thesis' header typo (docs/errata.md item 17)
    with pytest.raises(ValueError, match="regularizer"):
        LQRConfig(regularizer="l1")
    c = CartPoleConfig(evaluation="brm", basis="laplace", size=802, regularizer="sqrt-lasso", lam=0.01)
    assert (c.M, c.label) == (20, "BRPI L1-0.01-Laplace802")
    assert config_from_dict(json.loads(json.dumps(config_to_dict(c)))) == c
    q = LQRConfig(basis="rbf", size=500, regularizer="ridge", lam=0.01)
    assert (q.label, q.resolved_solver) == ("LSPI L2-0.01-RBF500", "closed-form")
    with pytest.raises(ValueError, match="unknown fields"):
        config_from_dict({"env": "lqr", "bogus": 1})


# ------------------------------------------------------------------------------------------ run_one
def test_run_one_lqr_exact_basis(tmp_path):
    path = tmp_path / "model.json"
    s = run_one({"env": "lqr", "evaluation": "lstdq", "basis": "quadratic", "regularizer": "none", "lam": None,
                 "solver": None, "gamma": None, "terminal": "zero", "max_iter": 20, "seed": 0}, save=path)
    assert abs(s["gain"] - K_STAR) < 0.01
    assert s["linear"] and 0 <= s["cost_gap"] < 1e-3
    assert {"fit", "time_features", "time_solve", "time_greedy"} <= set(s["time"])
    json.dumps(s)
    saved = json.loads(path.read_text())
    assert saved["summary"]["gain"] == s["gain"] and "model" in saved
    with pytest.raises(ValueError, match="env"):
        run_one({"env": "mujoco"})
    with pytest.raises(ValueError, match="basis"):
        run_one({"env": "lqr", "basis": "rbf"})


def test_run_one_cartpole_smoke():
    cfg = CartPoleConfig(evaluation="lstdq", basis="laplace", size=202, regularizer="ridge", lam=0.01,
                         n_episodes=30, max_iter=3, n_test=2, test_steps=300)
    s = run_one(cfg, seed=1)
    assert s["n_features"] == 202 and len(s["steps"]) == 2
    assert all(1 <= k <= 300 for k in s["steps"])
    assert s["success200"] == any(k >= 200 for k in s["steps"])


# ------------------------------------------------------------------------------------------ reproduce
def test_reproduce_quick_lqr_files_manifest_and_headline(tmp_path):
    info = reproduce("lqr", quick=True, out=tmp_path, n_jobs=2, seed=0, progress=False)
    expected = ["fig6_1_gain_per_iteration.png", "fig6_2_ranges.png", "fig6_3_lspi_rbf_best.png",
                "fig6_3_lspi_rbf_mean.png", "fig6_3_lspi_rbf_worst.png", "fig6_4_brpi_laplace_best.png",
                "fig6_5_brpi_laplace401.png", "lqr_policy_error.csv", "lqr_policy_error.md", "lqr_sparsity.md",
                "lqr_runs.json", "comparison.md", "manifest.json", "summary.json"]
    for name in expected:
        assert (tmp_path / name).stat().st_size > 0, name
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["run"]["seed"] == 0 and manifest["run"]["quick"] is True
    assert manifest["versions"]["numpy"] == np.__version__
    assert manifest["stages"]["lqr"]["wall_time_s"] > 0 and manifest["stages"]["lqr"]["failures"] == []
    assert set(expected) - {"manifest.json"} <= set(manifest["files"])
    # headline: LSPI with the exact quadratic basis converges to the DARE gain (docs/errata.md item 24)
    lspi = info["summary"]["lqr"]["exact"]["LSPI"]
    assert abs(lspi["final_mean"] - K_STAR) < 3e-3
    assert "0.5351587706" in (tmp_path / "comparison.md").read_text()
    with pytest.raises(ValueError, match="which"):
        reproduce("pendulum", out=tmp_path)


def test_cartpole_outputs_on_a_tiny_budget(tmp_path):
    from cvxlspi.experiments.cartpole import CartPoleBudget, run_cartpole
    from cvxlspi.experiments.report import OutputDir

    budget = CartPoleBudget(n_screen=1, n_fig66=1, regs=(("ridge", 0.01),), bases=(("laplace", 202),),
                            n_episodes=30, max_iter=2, n_test=2, test_steps=250,
                            ablation_bases=(("laplace", 202),), ablation_regs=(("ridge", 0.01),), n_ablation=1)
    od = OutputDir(tmp_path, run_info={"seed": 0})
    s = run_cartpole(od, budget, seed=0, progress=False)
    od.write_manifest()
    for name in ("table6_1.md", "table6_1.csv", "fig6_6_steps_balanced.png", "fig6_6.md", "cartpole_ablation.md",
                 "cartpole_runs.json", "manifest.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert s["failures"] == []
    assert len(s["ablation"]["totals"]) == 4  # γ ∈ {0.95, 0.99} × terminal ∈ {bootstrap, zero}
