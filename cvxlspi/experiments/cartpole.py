r"""Thesis §6.2: LSPI and BRPI on Cart-Pole balancing — Table 6.1 and Fig 6.6.

Read top to bottom: the budgets (:class:`CartPoleBudget`), the data (:func:`cartpole_dataset`),
one run (:func:`cartpole_task`: fit, then greedy test episodes), the grids (:func:`table61_plan`,
:func:`ablation_plan`), and :func:`run_cartpole`, which runs the screen (Table 6.1 on 3 data sets),
re-runs every setting that succeeded at least once on 10 fresh data sets (Fig 6.6), measures the
two open choices (γ and terminal handling) on a subset, and writes the outputs.

Setting (docs/errata.md item 25): ``cvxlspi/CartPoleBalance-v0`` — gymnasium's CartPole-v1 dynamics, 12°
termination, state :math:`s = [\theta, \dot\theta]`, actions {0, 1} (push left/right, the
thesis' {−1, +1}), reward :math:`-\theta_{t+1}^2`; data: 200 episodes of the uniformly random
policy (time limit 200), about 4400 transitions.

Choices the thesis leaves open (stated in the outputs)
-------------------------------------------------------
- γ = 0.95 by default (measured against 0.99 in ``cartpole_ablation.md``);
- terminal handling: ``"bootstrap"`` by default (measured against ``"zero"``);
- test: ``n_test = 10`` greedy episodes per learned policy with limit 500 steps, reset seeds
  ``derive_seed(base_seed, "test:cartpole", data set)`` + k, the same for every configuration;
  a data set *succeeds* if **any** test episode balances 200 steps (the thesis' "at least
  complete the task once"); successes at 500 (CartPole-v1's limit) are reported as well;
- RBF centers uniform (seeded) in the box ±1.1·max|s| of the batch, width = box side / √n_c.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from dataclasses import dataclass

import numpy as np

from cvxlspi.experiments.config import CartPoleConfig, regularizer_label
from cvxlspi.experiments.sweep import Task, TaskSeeds, run_sweep

__all__ = [
    "CartPoleBudget",
    "THESIS_STEPS",
    "cartpole_dataset",
    "make_basis",
    "rollouts",
    "cartpole_task",
    "table61_plan",
    "ablation_plan",
    "run_cartpole",
]

#: the thesis' success criterion (balance 200 steps); 500 is CartPole-v1's limit
THESIS_STEPS = 200
DATA_KEY = "data:cartpole"
TEST_KEY = "test:cartpole"
REGS = (("none", None), ("wsqrt-lasso", None), ("sqrt-lasso", 0.001), ("sqrt-lasso", 0.01), ("sqrt-lasso", 0.1),
        ("ridge", 0.001), ("ridge", 0.01), ("ridge", 0.1))
BASES = (("rbf", 200), ("rbf", 400), ("rbf", 800), ("laplace", 202), ("laplace", 802))


@dataclass(frozen=True)
class CartPoleBudget:
    """Sizes of the §6.2 sweep (full = the thesis' grid; quick = a smoke run with the same outputs).

    ``max_iter = 10``: almost no Cart-Pole run meets the stopping rule (the greedy actions keep
    changing on a few percent of the batch), so the cost is proportional to the cap; every run's
    convergence and cycle flags are reported.
    """

    n_screen: int = 3
    n_fig66: int = 10
    regs: tuple = REGS
    bases: tuple = BASES
    evaluations: tuple = ("lstdq", "brm")
    n_episodes: int = 200
    max_iter: int = 10
    n_test: int = 10
    test_steps: int = 500
    gamma: float = 0.95
    terminal: str = "bootstrap"
    ablation_bases: tuple = (("laplace", 202),)
    ablation_regs: tuple = (("none", None), ("wsqrt-lasso", None), ("sqrt-lasso", 0.01), ("ridge", 0.01))
    ablation_gammas: tuple = (0.95, 0.99)
    ablation_terminals: tuple = ("bootstrap", "zero")
    n_ablation: int = 3
    max_fig66_settings: int = 12

    @classmethod
    def full(cls) -> CartPoleBudget:
        return cls()

    @classmethod
    def quick(cls) -> CartPoleBudget:
        return cls(n_screen=1, n_fig66=2, max_fig66_settings=4, regs=(("none", None), ("wsqrt-lasso", None), ("ridge", 0.01)),
                   bases=(("rbf", 200), ("laplace", 202)), max_iter=6, n_test=3, test_steps=500,
                   ablation_bases=(("laplace", 202),), ablation_regs=(("wsqrt-lasso", None),), n_ablation=1)


# ---------------------------------------------------------------------------- data
@functools.lru_cache(maxsize=16)
def cartpole_dataset(n_episodes: int, seed: int):
    """``n_episodes`` episodes of the uniformly random policy (time limit 200), cached per process."""
    from cvxlspi.envs.cartpole import CartPoleBalance
    from cvxlspi.transitions import collect

    return collect(CartPoleBalance(max_episode_steps=THESIS_STEPS), n_episodes=n_episodes, seed=seed)


# ---------------------------------------------------------------------------- one run
def make_basis(cfg: CartPoleConfig, states: np.ndarray, seed: int | None):
    """ActionBlocks of a Laplace (M² + 1 per action) or Gaussian-RBF (n_c per action) state basis."""
    from cvxlspi import bases

    if cfg.basis == "laplace":
        return bases.ActionBlocks(bases.Laplace(cfg.M, action_dim=0), n_actions=2)  # bounds 1.1·max|s| from fit
    hi = 1.1 * np.abs(np.asarray(states)).max(axis=0)
    width = cfg.rbf_width_factor * (2 * hi) / np.sqrt(cfg.n_centers)
    rbf = bases.GaussianRBF.uniform(cfg.n_centers, -hi, hi, width=width, seed=seed, constant=False, action_dim=0)
    return bases.ActionBlocks(rbf, n_actions=2)


def rollouts(predict, n_episodes: int, max_steps: int, seed: int) -> np.ndarray:
    """Steps balanced by the greedy policy in ``n_episodes`` seeded episodes, run in lockstep.

    All live episodes advance together (:func:`cvxlspi.policies.run_episodes`), so ``predict``
    is called once per time step on a batch of states. Episode k is reset with ``seed + k``.
    """
    from cvxlspi.envs.cartpole import CartPoleBalance
    from cvxlspi.policies import run_episodes

    envs = [CartPoleBalance(max_episode_steps=max_steps) for _ in range(n_episodes)]
    return run_episodes(predict, envs, n_episodes, seed, discrete=True).lengths


def cartpole_task(cfg: CartPoleConfig, index: int, seeds: TaskSeeds) -> dict:
    """Fit on data set ``index``, then run ``cfg.n_test`` greedy test episodes.

    Returns a JSON-able dict: iterations, convergence, cycle flag, solver statuses, steps of every
    test episode, success at 200 (thesis) and 500 steps, zeros of w, and the time split.
    """
    return cartpole_fit(cfg, index, seeds)[0]


def cartpole_fit(cfg: CartPoleConfig, index: int, seeds: TaskSeeds):
    """:func:`cartpole_task` that also returns the fitted :class:`~cvxlspi.LSPI` model: ``(summary, model)``."""
    from cvxlspi import LSPI

    t0 = time.perf_counter()
    data = cartpole_dataset(cfg.n_episodes, seeds.named(DATA_KEY))
    t_data = time.perf_counter() - t0
    basis = make_basis(cfg, data.states, seeds.named(f"rbf-centers:cartpole:{cfg.n_centers}"))
    model = LSPI(basis, gamma=cfg.gamma, evaluation=cfg.evaluation, regularizer=cfg.regularizer, lam=cfg.lam,
                 solver=cfg.resolved_solver, max_iter=cfg.max_iter, terminal=cfg.terminal,
                 solver_options=cfg.solver_options())
    t1 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(data)
        t_fit = time.perf_counter() - t1
        steps = rollouts(model.predict, cfg.n_test, cfg.test_steps, seeds.named(TEST_KEY))
    t_test = time.perf_counter() - t1 - t_fit
    from cvxlspi.experiments.lqr import history_summary

    out = {"key": cfg.key, "label": cfg.label, "index": index, "n_samples": len(data), **history_summary(model)}
    out["warnings"] = sorted({f"{w.category.__name__}: {str(w.message)[:160]}" for w in caught})[:5]
    w = np.asarray(model.weights_, float)
    out["n_features"] = int(w.size)
    out["zeros"] = int(np.sum(np.abs(w) <= 1e-8 * max(float(np.max(np.abs(w))), 1e-300)))
    out["steps"] = steps.tolist()
    out["median_steps"] = float(np.median(steps))
    out["success200"] = bool(np.any(steps >= THESIS_STEPS))
    out["success500"] = bool(np.any(steps >= cfg.test_steps))
    out["share200"] = float(np.mean(steps >= THESIS_STEPS))
    out["time"] = {"data": round(t_data, 4), "fit": round(t_fit, 4), "test": round(t_test, 4),
                   **out.pop("time_split")}
    return out, model


# ---------------------------------------------------------------------------- grids
def _cfg(budget: CartPoleBudget, evaluation, basis, size, reg, lam, **kw) -> CartPoleConfig:
    base = dict(n_episodes=budget.n_episodes, max_iter=budget.max_iter, n_test=budget.n_test,
                test_steps=budget.test_steps, gamma=budget.gamma, terminal=budget.terminal)
    base.update(kw)
    return CartPoleConfig(evaluation=evaluation, basis=basis, size=size, regularizer=reg, lam=lam, **base)


def table61_plan(budget: CartPoleBudget) -> list[CartPoleConfig]:
    """Table 6.1: every (method, regularizer, basis). LSPI + WL1 (not run in the thesis) included."""
    return [_cfg(budget, ev, b, n, r, lam) for ev in budget.evaluations for r, lam in budget.regs
            for b, n in budget.bases]


def ablation_plan(budget: CartPoleBudget) -> list[CartPoleConfig]:
    """γ × terminal handling on a subset of settings (the thesis gives neither, docs/errata.md item 26)."""
    return [_cfg(budget, ev, b, n, r, lam, gamma=g, terminal=term)
            for ev in budget.evaluations for r, lam in budget.ablation_regs for b, n in budget.ablation_bases
            for g in budget.ablation_gammas for term in budget.ablation_terminals]


def _setting(cfg: CartPoleConfig) -> str:
    return f"{cfg.method} {regularizer_label(cfg.regularizer, cfg.lam)}-{cfg.basis_label}"


# ---------------------------------------------------------------------------- outputs
def _table61(out, stage, budget, configs, results) -> dict:
    from cvxlspi.experiments.report import THESIS, markdown_table

    cols = [f"{'RBF' if b == 'rbf' else 'Laplace'}{n}" for b, n in budget.bases]
    thesis_cols = THESIS["table61_columns"]
    rows_md, rows_csv, agree, compared = [], [], 0, 0
    cells = {}
    for ev in budget.evaluations:
        method = {"lstdq": "LSPI", "brm": "BRPI"}[ev]
        for r, lam in budget.regs:
            reg = regularizer_label(r, lam)
            row = {"method": method, "regularizer": reg}
            for (b, n), col in zip(budget.bases, cols):
                cfg = next(c for c in configs if c.evaluation == ev and c.regularizer == r and c.lam == lam
                           and c.basis == b and c.size == n)
                rs = [results.get((cfg.key, i)) for i in range(budget.n_screen)]
                rs = [x for x in rs if x is not None]
                k200 = sum(x["success200"] for x in rs)
                k500 = sum(x["success500"] for x in rs)
                conv = sum(x["converged"] for x in rs)
                ok = k200 > 0
                th = THESIS["table61"][method].get(reg, [None] * 5)
                tval = th[thesis_cols.index(col)] if col in thesis_cols else None
                mark = "✓" if ok else "✗"
                tmark = {True: "✓", False: "✗", None: "—"}[tval]
                if tval is not None:
                    compared += 1
                    agree += int(ok == tval)
                row[col] = f"{mark} {k200}/{len(rs)} ({k500}) [thesis {tmark}]"
                cells[(method, reg, col)] = ok
                rows_csv.append({"method": method, "regularizer": reg, "basis": col, "datasets": len(rs),
                                 "success200": k200, "success500": k500, "converged": conv,
                                 "cycles": sum(bool(x["cycle"]) for x in rs),
                                 "inexact_evals": sum(x.get("inexact", 0) for x in rs),
                                 "evals": sum(x["n_iter"] for x in rs),
                                 "median_steps": float(np.median([np.median(x["steps"]) for x in rs])) if rs else None,
                                 "iter_mean": float(np.mean([x["n_iter"] for x in rs])) if rs else None,
                                 "fit_s_mean": float(np.mean([x["time"]["fit"] for x in rs])) if rs else None,
                                 "thesis": tmark})
            rows_md.append(row)
    out.write_csv("table6_1.csv", rows_csv, "Table 6.1: successes (any of the test episodes balances 200 / 500 "
                  "steps) per data set of the screen", stage)
    text = (f"# Table 6.1: Cart-Pole, {budget.n_screen} data sets of {budget.n_episodes} random episodes\n\n"
            f"Cell: ✓ if the greedy policy balanced {THESIS_STEPS} steps in at least one of {budget.n_test} test "
            f"episodes on at least one data set; `k/n (m)` = data sets with a 200-step episode / data sets "
            f"(data sets with a {budget.test_steps}-step episode); [thesis mark]. γ = {budget.gamma}, terminal "
            f"= {budget.terminal}, max_iter = {budget.max_iter}. Thesis header 801 read as 802 (docs/errata.md item 17); "
            "the thesis did not run LSPI + WL1 (—).\n\n"
            + markdown_table(rows_md, ["method", "regularizer", *cols])
            + f"\nAgreement with the thesis' marks: {agree}/{compared} cells.\n")
    out.write_markdown("table6_1.md", text, "Table 6.1 with the thesis' marks", stage)
    return {"agree": agree, "compared": compared, "cells": {" ".join(k): v for k, v in cells.items()},
            "n_success": int(sum(cells.values()))}


def _fig66(out, stage, budget, configs, results) -> dict:
    from cvxlspi.experiments.report import THESIS, figure, markdown_table

    idx = list(range(budget.n_screen, budget.n_screen + budget.n_fig66))
    rows, data = [], []
    for cfg in configs:
        rs = [results.get((cfg.key, i)) for i in idx]
        rs = [x for x in rs if x is not None]
        if not rs:
            continue
        med = np.array([x["median_steps"] for x in rs])
        best = np.array([max(x["steps"]) for x in rs])
        name = _setting(cfg)
        th = THESIS["fig66"].get(name, {})
        rows.append({"setting": name, "datasets": len(rs), "completed200": int(sum(x["success200"] for x in rs)),
                     "completed500": int(sum(x["success500"] for x in rs)),
                     "median_of_medians": float(np.median(med)), "sd_of_medians": float(np.std(med, ddof=1)) if len(med) > 1 else 0.0,
                     "median_best_episode": float(np.median(best)),
                     "converged": f"{sum(x['converged'] for x in rs)}/{len(rs)}",
                     "thesis_completed": th.get("completed"), "thesis_median": th.get("median")})
        data.append((name, med, best))
    if data:
        data.sort(key=lambda d: np.median(d[1]))
        fig, ax = figure(figsize=(8, 0.45 * len(data) + 1.6))
        ax.boxplot([d[1] for d in data], vert=False, widths=0.6, showfliers=False)
        rng = np.random.default_rng(0)  # jitter only
        for k, (_n, med, best) in enumerate(data, start=1):
            y = k + rng.uniform(-0.15, 0.15, len(med))
            ax.scatter(med, y, s=14, color="tab:blue", zorder=3, label="median of test episodes" if k == 1 else None)
            ax.scatter(best, y, s=14, marker="x", color="tab:red", zorder=3, label="best test episode" if k == 1 else None)
        ax.set_yticks(range(1, len(data) + 1), [d[0] for d in data], fontsize=8)
        ax.axvline(THESIS_STEPS, color="gray", ls="--", lw=1)
        ax.set(xlabel=f"steps balanced (limit {budget.test_steps})",
               title=f"Fig 6.6: settings that succeeded in Table 6.1, {budget.n_fig66} fresh data sets")
        ax.legend(fontsize=8, loc="lower right")
    else:
        fig, ax = figure(figsize=(6, 2))
        ax.text(0.5, 0.5, "no setting succeeded in the screen", ha="center", va="center")
        ax.set_axis_off()
    out.save_figure("fig6_6_steps_balanced.png", fig, "Fig 6.6: steps balanced per data set (box = medians over "
                    "test episodes, dots = medians, crosses = best episode)", stage)
    rows.sort(key=lambda r: (-r["completed200"], -r["median_of_medians"]))
    out.write_csv("fig6_6.csv", rows, "Fig 6.6 data: completions over fresh data sets per successful setting", stage)
    out.write_markdown("fig6_6.md", f"# Fig 6.6: settings that succeeded in the screen, on {budget.n_fig66} fresh "
                       f"data sets (indices {idx[0]}–{idx[-1]})\n\ncompleted200 = data sets on which some test episode "
                       f"balanced {THESIS_STEPS} steps; medians are over the {budget.n_test} test episodes of a data "
                       "set, then over data sets.\n\n" + markdown_table(rows), "Fig 6.6 table", stage)
    return {"settings": rows}


def _ablation(out, stage, budget, configs, results) -> dict:
    from cvxlspi.experiments.report import markdown_table

    rows = []
    for cfg in configs:
        rs = [results.get((cfg.key, i)) for i in range(budget.n_ablation)]
        rs = [x for x in rs if x is not None]
        if not rs:
            continue
        rows.append({"setting": _setting(cfg), "gamma": cfg.gamma, "terminal": cfg.terminal, "datasets": len(rs),
                     "success200": int(sum(x["success200"] for x in rs)),
                     "success500": int(sum(x["success500"] for x in rs)),
                     "median_steps": float(np.median([x["median_steps"] for x in rs])),
                     "converged": f"{sum(x['converged'] for x in rs)}/{len(rs)}"})
    agg = {}
    for r in rows:
        k = (r["gamma"], r["terminal"])
        a = agg.setdefault(k, {"gamma": k[0], "terminal": k[1], "runs": 0, "success200": 0, "success500": 0, "meds": []})
        a["runs"] += r["datasets"]
        a["success200"] += r["success200"]
        a["success500"] += r["success500"]
        a["meds"].append(r["median_steps"])
    agg_rows = [{**{k: v for k, v in a.items() if k != "meds"}, "median_steps": float(np.median(a["meds"]))}
                for a in agg.values()]
    out.write_csv("cartpole_ablation.csv", rows, "γ × terminal handling on a subset of settings", stage)
    out.write_markdown("cartpole_ablation.md", "# Cart-Pole: discount and terminal handling (not given by the thesis)\n\n"
                       "`zero`: Q(terminal) = 0 (terminated rows of Φ′ are zero); `bootstrap`: terminations "
                       "bootstrap like time limits. Success = a test episode balanced 200 steps.\n\n## Totals\n\n"
                       + markdown_table(agg_rows) + "\n## Per setting\n\n" + markdown_table(rows),
                       "γ and terminal-handling ablation", stage)
    return {"totals": agg_rows}


def select_fig66(screen, results, budget: CartPoleBudget) -> list[CartPoleConfig]:
    """Settings re-run for Fig 6.6: those that succeeded on a screen data set, best first.

    Ranked by the number of screen data sets with a 200-step test episode, then by the share of
    such episodes; at most ``budget.max_fig66_settings`` of them, plus every setting the thesis
    discusses in §6.2 (if it succeeded here) so that ``comparison.md`` can put the numbers side
    by side. The thesis re-ran every successful setting; our success criterion (any of 10 test
    episodes) lets about 30 of 80 settings through, so the cap keeps the budget.
    """
    from cvxlspi.experiments.report import THESIS

    def score(c):
        rs = [results.get((c.key, i)) for i in range(budget.n_screen)]
        rs = [x for x in rs if x is not None]
        return (sum(x["success200"] for x in rs), float(np.mean([x["share200"] for x in rs])) if rs else 0.0)

    winners = [c for c in screen if score(c)[0] > 0]
    ranked = sorted(winners, key=score, reverse=True)
    chosen = ranked[: budget.max_fig66_settings]
    chosen += [c for c in ranked[budget.max_fig66_settings:] if _setting(c) in THESIS["fig66"]]
    return chosen


# ---------------------------------------------------------------------------- driver
def _tasks(configs, indices, seed):
    return [Task(cartpole_task, cfg, cfg.key, i, seed, label=f"{cfg.label} #{i}")
            for cfg in sorted(configs, key=lambda c: -c.n_features) for i in indices]


def run_cartpole(out, budget: CartPoleBudget, seed: int = 0, n_jobs: int = 1, backend: str = "loky",
                 scheduler=None, progress: bool = True) -> dict:
    """Run the §6.2 sweeps (screen, Fig 6.6 re-runs, ablation) and write their outputs."""
    t0 = time.perf_counter()
    kw = dict(n_jobs=n_jobs, backend=backend, scheduler=scheduler, progress=progress)
    screen = table61_plan(budget)
    ablation = [c for c in ablation_plan(budget)]
    screen_keys = {c.key for c in screen}
    # stage 1: Table 6.1 screen, plus the ablation runs that are not screen runs
    tasks = _tasks(screen, range(budget.n_screen), seed)
    tasks += [t for t in _tasks(ablation, range(budget.n_ablation), seed)
              if not (t.key in screen_keys and t.index < budget.n_screen)]
    res1 = run_sweep(tasks, desc="Cart-Pole Table 6.1 + ablation", **kw)
    results = {(r.key, r.index): r.value for r in res1}
    t1 = time.perf_counter()
    out.stage("cartpole", screen_wall_time_s=round(t1 - t0, 2), wall_time_s=round(t1 - t0, 2))
    summary = {"table61": _table61(out, "cartpole", budget, screen, results),
               "ablation": _ablation(out, "cartpole", budget, ablation, results)}
    # stage 2: the settings that succeeded at least once, on fresh data sets
    winners = select_fig66(screen, results, budget)
    tasks2 = _tasks(winners, range(budget.n_screen, budget.n_screen + budget.n_fig66), seed)
    res2 = run_sweep(tasks2, desc="Cart-Pole Fig 6.6", **kw)
    results.update({(r.key, r.index): r.value for r in res2})
    t2 = time.perf_counter()
    allres = res1 + res2
    failures = [{"key": r.key, "index": r.index, "error": r.error.strip().splitlines()[-1]} for r in allres if not r.ok]
    by_basis: dict[str, float] = {}
    fit_time = test_time = 0.0
    for r in allres:
        if r.ok:
            lab = r.value["label"].split("-")[-1] + " " + r.value["label"].split(" ")[0]
            by_basis[lab] = by_basis.get(lab, 0.0) + r.cpu_time
            fit_time += r.value["time"]["fit"]
            test_time += r.value["time"]["test"]
    from cvxlspi.experiments.lqr import time_split

    split = time_split(allres)
    out.stage("cartpole", budget=dataclasses.asdict(budget), base_seed=seed, n_tasks=len(allres), time_split_s=split,
              seeds=("data set i: collect(seed=derive_seed(base_seed, 'data:cartpole', i)); test episode k of "
                     "data set i: reset(seed=derive_seed(base_seed, 'test:cartpole', i) + k); RBF centers: "
                     "derive_seed(base_seed, 'rbf-centers:cartpole:<n>', i)"),
              screen_wall_time_s=round(t1 - t0, 2), fig66_wall_time_s=round(t2 - t1, 2),
              task_time_s=round(sum(r.wall_time for r in allres), 2),
              task_cpu_s=round(sum(r.cpu_time for r in allres), 2), fit_time_s=round(fit_time, 2),
              test_time_s=round(test_time, 2),
              task_cpu_by_basis_s={k: round(v, 2) for k, v in sorted(by_basis.items(), key=lambda kv: -kv[1])},
              failures=failures, n_jobs=n_jobs, backend=backend,
              choices={"gamma": budget.gamma, "terminal": budget.terminal, "n_test": budget.n_test,
                       "test_steps": budget.test_steps, "success": "any test episode >= 200 steps",
                       "rbf": "centers uniform in ±1.1·max|s| of the batch, width = side/sqrt(n_centers)",
                       "theta_threshold_deg": 12.0})
    out.stage("cartpole", wall_time_s=round(time.perf_counter() - t0, 2))  # updated after the outputs
    configs_all = {c.key: c for c in screen + ablation}
    out.write_json("cartpole_runs.json", [{"config": dataclasses.asdict(configs_all[r.key]), "index": r.index,
                                           "result": r.value, "error": r.error, "wall_time_s": r.wall_time}
                                          for r in allres], "Raw summaries of every §6.2 run", "cartpole")
    summary["fig66"] = _fig66(out, "cartpole", budget, winners, results)
    summary["fig66"]["n_winners"] = sum(
        any((results.get((c.key, i)) or {}).get("success200") for i in range(budget.n_screen)) for c in screen)
    ns = [r.value["n_samples"] for r in allres if r.ok]
    summary["samples_mean"] = float(np.mean(ns)) if ns else None
    summary["failures"] = failures
    summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
    summary["fit_time_s"], summary["test_time_s"] = round(fit_time, 2), round(test_time, 2)
    summary["task_cpu_s"] = out.stages["cartpole"]["task_cpu_s"]
    summary["task_cpu_by_basis_s"] = out.stages["cartpole"]["task_cpu_by_basis_s"]
    out.stage("cartpole", wall_time_s=summary["wall_time_s"], samples_mean=summary["samples_mean"])
    return summary
