"""Tests of cvxlspi_reproduction: seeds, sweeps (serial = loky = dask), configs, reproduce, run_one.

Expected values come from independent routes: the seed derivation is recomputed here from
hashlib + SeedSequence, serial results are the reference for parallel ones, and the headline LQR
number is checked against the oracle's DARE gain (python-control), not against our own output.
"""

import dataclasses
import hashlib
import json
import sys

import numpy as np
import pytest

from cvxlspi_reproduction import CartPoleConfig, LQRConfig, Task, derive_seed, reproduce, run_one, run_sweep
from cvxlspi_reproduction.config import config_from_dict, config_to_dict
from cvxlspi.lqr import LQR

K_STAR = float(LQR.thesis_1d().optimal_gain()[0, 0])


def _draw(config, index, seeds):
    """A task whose result depends only on its seeds (and the config)."""
    rng = seeds.rng()
    return {"x": rng.standard_normal(3).tolist(), "data": seeds.named("data"), "scale": config}


def _boom(config, index, seeds):
    raise ValueError(f"bad config {config}")


def _lqr_tasks():
    from cvxlspi_reproduction.lqr import lqr_task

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


def test_config_scale_select_and_lspi_options():
    c = CartPoleConfig(evaluation="lstdq", regularizer="ridge", lam="cv", scale="sum", select="best-residual",
                       lspi_options=(("cv", 3),))
    assert c.label == "LSPI L2-cv-Laplace202 [best-residual, cv=3]"
    assert config_from_dict(json.loads(json.dumps(config_to_dict(c)))) == c
    assert c.key != dataclasses.replace(c, scale="mean").key != dataclasses.replace(c, select="last").key
    kw = c.lspi_kwargs()
    assert (kw["scale"], kw["select"], kw["lam"], kw["cv"]) == ("sum", "best-residual", "cv", 3)
    old = config_to_dict(LQRConfig())
    for k in ("scale", "select", "lspi_options"):
        del old[k]
    assert config_from_dict(old) == LQRConfig()  # a configuration saved before these fields loads at their defaults
    with pytest.raises(ValueError, match=r"scale must be one of \['mean', 'sum'\], got 'both'"):
        LQRConfig(scale="both")
    with pytest.raises(TypeError, match="scale must be a string"):
        CartPoleConfig(scale=1)
    with pytest.raises(ValueError, match=r"select must be one of \['auto', 'last', 'average', 'best-residual', "
                                         r"'model-return', 'joint'\], got 'best'"):
        CartPoleConfig(select="best")
    with pytest.raises(ValueError, match="lam must be a number > 0, 'auto' .* or 'cv' .*got 'CV!'"):
        LQRConfig(regularizer="ridge", lam="CV!")
    with pytest.raises(ValueError, match="lam must be None for regularizer='none'.*got 'cv'"):
        LQRConfig(lam="cv")
    with pytest.raises(ValueError, match="lspi_options names must be LSPI parameters .* got 'lam'"):
        CartPoleConfig(lspi_options=(("lam", 1.0),))
    with pytest.raises(TypeError, match="lspi_options must be a tuple"):
        CartPoleConfig(lspi_options={"cv": 3})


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
    from cvxlspi_reproduction.cartpole import BEYOND, CartPoleBudget, run_cartpole
    from cvxlspi_reproduction.report import OutputDir

    budget = CartPoleBudget(n_screen=1, n_fig66=1, regs=(("none", None), ("ridge", 0.01)), bases=(("laplace", 202),),
                            n_episodes=30, max_iter=2, n_test=2, test_steps=250,
                            ablation_bases=(("laplace", 202),), ablation_regs=(("ridge", 0.01),), n_ablation=1,
                            beyond_bases=(("laplace", 202),), beyond_max_iter=2)
    od = OutputDir(tmp_path, run_info={"seed": 0})
    s = run_cartpole(od, budget, seed=0, progress=False)
    od.write_manifest()
    for name in ("table6_1.md", "table6_1.csv", "fig6_6_steps_balanced.png", "fig6_6_steps_balanced_sum.png",
                 "fig6_6.md", "cartpole_ablation.md", "cartpole_beyond.md", "cartpole_runs.json", "manifest.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert s["failures"] == []
    assert len(s["ablation"]["totals"]) == 4  # γ ∈ {0.95, 0.99} × terminal ∈ {bootstrap, zero}
    # both scales in one table; the scale-free row is one run shared by both sections
    import csv

    rows = list(csv.DictReader((tmp_path / "table6_1.csv").open()))
    assert sorted({r["scale"] for r in rows}) == ["mean", "sum"]
    assert {r["run_scale"] for r in rows if r["regularizer"] == "None"} == {"mean"}
    assert {(r["scale"], r["run_scale"]) for r in rows if r["regularizer"] == "L2-0.01"} == {("mean", "mean"),
                                                                                           ("sum", "sum")}
    runs = json.loads((tmp_path / "cartpole_runs.json").read_text())["data"]
    screen_keys = [r["result"]["key"] for r in runs if r["index"] == 0 and r["config"]["gamma"] == 0.95
                   and r["config"]["terminal"] == "bootstrap" and r["config"]["evaluation"] == "lstdq"
                   and r["config"]["regularizer"] in ("none", "ridge") and r["config"]["max_iter"] == 2]
    assert len(screen_keys) == len(set(screen_keys)) == 3  # None once, L2-0.01 at mean and at sum
    # the counts of the table are those of the runs' episodes, by each criterion
    by_key = {r["result"]["key"]: r["result"]["steps"] for r in runs if r["index"] == 0}
    from cvxlspi_reproduction.cartpole import table61_plan

    cfg = next(c for c in table61_plan(budget, "sum") if c.regularizer == "ridge" and c.evaluation == "brm")
    row = next(r for r in rows if r["scale"] == "sum" and r["method"] == "BRPI" and r["regularizer"] == "L2-0.01")
    steps = by_key[cfg.key]
    assert int(row["success200_any"]) == int(max(steps) >= 200)
    assert int(row["success200_first"]) == int(steps[0] >= 200)
    assert int(row["success200_median"]) == int(sorted(steps)[0] + sorted(steps)[1] >= 400)  # n_test = 2
    assert set(s["table61"]["by_scale"]) == {"mean", "sum"}
    assert [r["row"] for r in s["beyond"]["rows"]] == list(BEYOND)


# ------------------------------------------------------------------------ completion criteria, scales
@pytest.mark.parametrize("steps, expected", [
    ([150, 250, 199, 500], {"any": True, "first": False, "median": True}),   # median (199 + 250) / 2 = 224.5
    ([200, 10, 20], {"any": True, "first": True, "median": False}),          # median 20
    ([199, 199, 199, 199, 199], {"any": False, "first": False, "median": False}),
    ([10, 300, 400], {"any": True, "first": False, "median": True}),         # median 300
    ([500], {"any": True, "first": True, "median": True}),
])
def test_completion_criteria_by_hand(steps, expected):
    from cvxlspi_reproduction.cartpole import CRITERIA, completed

    assert {c: completed(np.array(steps), c) for c in CRITERIA} == expected
    assert completed(steps, "any", threshold=501) is False


def test_completion_criteria_bad_input():
    from cvxlspi_reproduction.cartpole import completed

    with pytest.raises(ValueError, match=r"criterion must be one of \['any', 'first', 'median'\], got 'mean'"):
        completed([1, 2], "mean")
    with pytest.raises(ValueError, match=r"steps must be a non-empty 1-D array .* got shape \(0,\)"):
        completed([], "any")


@pytest.fixture(scope="module")
def small_cartpole():
    """A Cart-Pole data set of the reproduction (30 episodes) and a 20-feature Laplace basis."""
    from cvxlspi_reproduction.cartpole import DATA_KEY, cartpole_dataset
    from cvxlspi_reproduction.sweep import TaskSeeds

    seeds = TaskSeeds(0, "k", 0)
    return seeds, cartpole_dataset(30, seeds.named(DATA_KEY))


@pytest.mark.parametrize("evaluation, power", [("lstdq", 2), ("brm", 1)])
def test_scale_sum_is_lambda_on_the_unnormalised_system(small_cartpole, evaluation, power):
    """A ``scale="sum"`` configuration fits the ridge of the thesis' sums: λ_sum = N^power · λ_mean."""
    from cvxlspi import LSPI
    from cvxlspi_reproduction.cartpole import cartpole_fit, make_basis

    seeds, data = small_cartpole
    N = len(data)
    lam_sum = 1e-3 * N**power  # bites: 1e-3 per sample
    cfg = CartPoleConfig(evaluation=evaluation, basis="laplace", size=20, regularizer="ridge", lam=lam_sum,
                         scale="sum", n_episodes=30, max_iter=1, n_test=1, test_steps=5)
    _, model = cartpole_fit(cfg, 0, seeds)
    basis = make_basis(cfg, data.states, None)

    def fit(scale, lam):
        return LSPI(basis, gamma=cfg.gamma, evaluation=evaluation, regularizer="ridge", lam=lam, scale=scale,
                    terminal="bootstrap", max_iter=1).fit(data).weights_

    np.testing.assert_allclose(model.weights_, fit("mean", lam_sum / N**power), rtol=1e-7, atol=1e-10)
    # the test can fail: the same number at the other scale is another penalty
    assert np.linalg.norm(fit("mean", lam_sum) - model.weights_) > 1e-2 * np.linalg.norm(model.weights_)
    # and by hand, the first evaluation step (π0 = action 0, every transition bootstraps) on the sums
    bf = model.basis_
    Phi = bf(data.states, data.actions)
    Phi1 = bf(data.next_states, np.zeros(N, dtype=np.int64))
    C = Phi - cfg.gamma * Phi1
    A, b = (Phi.T @ C, Phi.T @ data.rewards) if evaluation == "lstdq" else (C, data.rewards)
    w = np.linalg.solve(A.T @ A + lam_sum * np.eye(A.shape[1]), A.T @ b)
    np.testing.assert_allclose(model.weights_, w, rtol=1e-6, atol=1e-9 * np.abs(w).max())


def test_scale_free_rows_run_once_for_both_tables():
    from cvxlspi_reproduction.cartpole import CartPoleBudget, table61_plan

    budget = CartPoleBudget()
    mean, total = table61_plan(budget, "mean"), table61_plan(budget, "sum")
    assert len(mean) == len(total) == 80
    assert {c.scale for c in mean} == {"mean"}
    assert {(c.regularizer, c.scale) for c in total} == {("none", "mean"), ("wsqrt-lasso", "mean"),
                                                         ("ridge", "sum"), ("sqrt-lasso", "sum")}
    assert len({c.key for c in mean + total}) == 80 + 60  # λ rows differ by scale in the key
    assert table61_plan(CartPoleBudget(scales=("sum",)))[0].scale == "sum"
    with pytest.raises(ValueError, match="scales must be one of"):
        CartPoleBudget(scales=("mean", "half"))
    with pytest.raises(ValueError, match="scales must not repeat"):
        CartPoleBudget(scales=("sum", "sum"))


def test_beyond_defaults_row_is_lspi_with_nothing_else_given(small_cartpole):
    from cvxlspi import LSPI
    from cvxlspi_reproduction.cartpole import CartPoleBudget, beyond_plan, cartpole_fit, make_basis

    seeds, data = small_cartpole
    budget = CartPoleBudget(n_episodes=30, beyond_bases=(("laplace", 20),), beyond_max_iter=None)
    budget = dataclasses.replace(budget, beyond_bases=(("laplace", 202),), beyond_max_iter=2)
    (name, cfg), *_ = beyond_plan(budget)
    assert name == "defaults"
    cfg = dataclasses.replace(cfg, basis="laplace", size=20, n_test=1, test_steps=5)
    _, model = cartpole_fit(cfg, 0, seeds)
    ref = LSPI(make_basis(cfg, data.states, None), gamma=budget.gamma, max_iter=2).fit(data)  # its own defaults
    np.testing.assert_array_equal(model.weights_, ref.weights_)
    assert model.n_iter_ == ref.n_iter_
    assert [n for n, _ in beyond_plan(dataclasses.replace(budget, beyond_bases=(("laplace", 802),)))] == [
        "ridge-1e-6", "ridge-1e-6-best-residual"]  # defaults and ridge-cv: 202 only
    cfgs = dict(beyond_plan(CartPoleBudget()))
    assert (cfgs["ridge-cv"].lam, cfgs["ridge-1e-6-best-residual"].select) == ("cv", "best-residual")
    assert cfgs["ridge-cv"].size == 202 and cfgs["defaults"].terminal == "zero"


def test_samples_are_counted_once_per_data_set():
    from cvxlspi_reproduction.cartpole import _samples

    results = {("a", 0): {"n_samples": 100}, ("b", 0): {"n_samples": 100}, ("c", 0): {"n_samples": 100},
               ("a", 1): {"n_samples": 300}, ("a", 2): None}
    assert _samples(results) == {"n_datasets": 2, "mean": 200.0, "min": 100, "max": 300}  # not 150 (per run)


def test_scale_verdict_counts_cells_and_fig66_deviation():
    from cvxlspi_reproduction.report import THESIS
    from cvxlspi_reproduction.reproduce import _scale_verdict

    crit = ("any", "first", "median")
    names = list(THESIS["fig66"])  # completed 8, 8, 6, 7 in the thesis
    fig = {"mean": [{"setting": names[0], **{f"completed200_{c}": 2 for c in crit}}],  # |Δ| 6 + 8 + 6 + 7 = 27
           "sum": [{"setting": n, **{f"completed200_{c}": THESIS["fig66"][n]["completed"] for c in crit}}
                   for n in names[:3]]}  # |Δ| 0 + 0 + 0 + 7 = 7
    table = {"mean": {"agree": {"any": 40, "first": 30, "median": 30}, "compared": 75},
             "sum": {"agree": {"any": 35, "first": 30, "median": 45}, "compared": 75}}
    text = _scale_verdict({"table61": {"by_scale": table}, "fig66": {"by_scale": fig}})
    assert "| any | 40/75 | 27 (1/4 re-run) | 35/75 | 7 (3/4 re-run) | Table 6.1: mean; Fig 6.6: sum |" in text
    assert "| first | 30/75 | 27 (1/4 re-run) | 30/75 | 7 (3/4 re-run) | Table 6.1: tie; Fig 6.6: sum |" in text
    assert 'Verdict: scale "sum" agrees better (4 of 6 comparisons against 1)' in text


def test_cd_sweeps_auto_caps_cd_at_the_sum_scale_only():
    from cvxlspi_reproduction.config import AUTO_SUM_CD_SWEEPS, _solver_options, resolved_cd_sweeps

    mean = CartPoleConfig(evaluation="brm", regularizer="sqrt-lasso", lam=0.001, solver="cd")
    assert mean.cd_sweeps == "auto" and resolved_cd_sweeps(mean) is None and _solver_options(mean) is None
    total = dataclasses.replace(mean, scale="sum")
    assert resolved_cd_sweeps(total) == AUTO_SUM_CD_SWEEPS == 500
    assert _solver_options(total) == {"max_iter": 500}
    assert _solver_options(dataclasses.replace(mean, cd_sweeps=40)) == {"max_iter": 40}
    assert _solver_options(dataclasses.replace(total, solver="clarabel")) is None  # a budget of cd only
    assert config_from_dict(json.loads(json.dumps(config_to_dict(total)))) == total
    with pytest.raises(ValueError, match="cd_sweeps must be an int >= 1, None or 'auto', got 'all'"):
        CartPoleConfig(cd_sweeps="all")
    with pytest.raises(ValueError, match="cd_sweeps"):
        LQRConfig(cd_sweeps=0)
