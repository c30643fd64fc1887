r"""Thesis §6.1: LSPI and BRPI on the 1-D discounted LQR, every figure and table.

Read top to bottom: the budgets (:class:`LQRBudget`), the data (:func:`lqr_dataset`), one run
(:func:`lqr_task`), the grid of runs per figure (:func:`lqr_plan`), then the figures and tables
(:func:`lqr_report`). :func:`run_lqr` does all of it.

Setting (docs/errata.md item 23): :math:`s' = 0.9 s + a + w`, :math:`\operatorname{Var} w = 0.01`,
:math:`r = -(s^2 + a^2)`, :math:`\gamma = 0.99`, one trajectory of 2000 steps from
:math:`s_0 \sim \mathcal N(0, 1)` with :math:`a_t \sim \mathcal N(0, 1)`; the optimum is
:math:`a = -K^* s`, :math:`K^* = 0.5351587706` (the thesis' L).

Outputs
-------
- ``fig6_1_gain_per_iteration.png``: K per iteration, exact quadratic basis, LSPI and BRPI
  (each data set a thin line, the mean bold), with K* and BRPI's biased limit 0.5471 (docs/errata.md item 24);
- ``fig6_2_ranges.png``: histograms of the states and actions of data set 0;
- ``fig6_3_lspi_rbf_{best,mean,worst}.png``, ``fig6_4_brpi_laplace_{best,mean,worst}.png``:
  the best hyper-parameters per regularizer (smallest *mean* policy error over the data sets),
  their best / mean / worst learned policy vs the optimal one on s ∈ [−4, 4];
- ``fig6_5_brpi_laplace401.png``: BRPI, 401 Laplace functions, unregularized, every data set;
- ``lqr_policy_error.csv``/``.md``: per configuration the policy error, convergence, iterations,
  and for linear-in-s policies the fitted gain and the exact cost gap (``LQR.cost_gap``);
- ``lqr_sparsity.md``: zeros of w, weighted sqrt-LASSO BRPI with 901 Laplace functions;
- ``lqr_runs.json``: every run's raw summary.
"""

from __future__ import annotations

import dataclasses
import functools
import time
import warnings
from dataclasses import dataclass

import numpy as np

from cvxlspi_reproduction.config import LQRConfig, regularizer_label
from cvxlspi_reproduction.sweep import Task, TaskSeeds, run_sweep

__all__ = [
    "LQRBudget",
    "S_GRID",
    "LINEAR_TOL",
    "ZERO_RTOL",
    "lqr_dataset",
    "make_basis",
    "fit_model",
    "lqr_task",
    "lqr_plan",
    "run_lqr",
]

#: states on which learned policies are compared with the optimum (thesis Fig. 6.3–6.5)
S_GRID = np.linspace(-4.0, 4.0, 161)
#: a policy is "linear in s" if its greedy actions on S_GRID are within this of a·s (the action
#: grid's step is 0.03, so a linear policy read off the grid is off by at most 0.015)
LINEAR_TOL = 0.05
#: weights with |w_i| <= ZERO_RTOL · max|w| count as zeros (CD also gives exact zeros)
ZERO_RTOL = 1e-8
#: BRPI's biased population limit on this problem (docs/errata.md item 24)
BRPI_LIMIT = 0.54710320
DATA_KEY = "data:lqr"


@dataclass(frozen=True)
class LQRBudget:
    """Sizes of the §6.1 sweep (full = the thesis' grid; quick = a smoke run with the same outputs).

    ``max_iter`` caps policy iteration with the general bases (RBF, Laplace): on the 201-point
    action grid most of those runs chatter and never meet the stopping rule, so their cost is
    proportional to the cap (non-convergence and cycles are reported per run). The exact basis
    converges in about 5 iterations and gets ``max_iter_exact``.
    """

    n_datasets: int = 10
    rbf_sizes: tuple = (100, 200, 500)
    lams: tuple = (0.001, 0.01, 0.1)
    laplace_M: tuple = (5, 10, 20)
    n_datasets_exact: int = 10
    sparsity_M: int = 30
    n_datasets_sparsity: int = 5
    max_iter: int = 10
    max_iter_exact: int = 20
    n_samples: int = 2000

    @classmethod
    def full(cls) -> LQRBudget:
        return cls()

    @classmethod
    def quick(cls) -> LQRBudget:
        return cls(n_datasets=2, rbf_sizes=(100,), lams=(0.01,), laplace_M=(5, 10), n_datasets_exact=3,
                   n_datasets_sparsity=1, max_iter=5, max_iter_exact=10)


# ---------------------------------------------------------------------------- data
@functools.lru_cache(maxsize=16)
def lqr_dataset(n_samples: int, seed: int, double_sample: bool = False):
    """The thesis' data set: one trajectory of ``n_samples`` random-action steps (cached per process).

    Uses :class:`cvxlspi.envs.LQREnv` (the §6.1 system) and :func:`cvxlspi.collect` with its
    default behaviour policy :math:`a \\sim \\mathcal N(0, 1)`.
    """
    from cvxlspi.envs import LQREnv
    from cvxlspi.transitions import collect

    return collect(LQREnv(), n_steps=n_samples, seed=seed, double_sample=double_sample)


@functools.lru_cache(maxsize=1)
def oracle():
    """The exact LQR oracle of the §6.1 system and its optimal gain."""
    from cvxlspi.lqr import LQR

    m = LQR.thesis_1d()
    return m, float(m.optimal_gain()[0, 0])


# ---------------------------------------------------------------------------- one run
def make_basis(cfg: LQRConfig, seed: int | None):
    """The basis of a configuration; ``seed`` draws the RBF centers."""
    from cvxlspi import bases

    if cfg.basis == "quadratic":
        return bases.Quadratic(1, 1)
    if cfg.basis == "laplace":
        return bases.Laplace(cfg.size, state_dim=1, action_dim=1)  # bounds 1.1·max|z| from fit
    lo, hi = np.asarray(cfg.rbf_low, float), np.asarray(cfg.rbf_high, float)
    width = cfg.rbf_width_factor * (hi - lo) / np.sqrt(cfg.size)
    return bases.GaussianRBF.uniform(cfg.size, lo, hi, width=width, seed=seed, constant=False,
                                     state_dim=1, action_dim=1)


def action_grid(cfg: LQRConfig) -> np.ndarray:
    """The greedy step's action grid, shape (n_actions, 1) (thesis: 201 points in [−3, 3])."""
    return np.linspace(cfg.action_low, cfg.action_high, cfg.n_actions).reshape(-1, 1)


def fit_model(cfg, data, basis, seed: int | None = None):
    """Fit :class:`cvxlspi.LSPI` with the configuration's settings; returns (model, warnings)."""
    from cvxlspi import LSPI

    kwargs = dict(cfg.lspi_kwargs(), seed=seed)
    if cfg.env == "cartpole":
        kwargs["terminal"] = cfg.terminal
    if cfg.env == "lqr" and cfg.basis != "quadratic":
        kwargs["actions"] = action_grid(cfg)
    model = LSPI(basis, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(data)
    msgs = sorted({f"{w.category.__name__}: {str(w.message)[:200]}" for w in caught})
    return model, msgs


def _get(entry, name, default=None):
    if isinstance(entry, dict):
        return entry.get(name, default)
    return getattr(entry, name, default)


def history_summary(model) -> dict:
    """Iterations, convergence, cycles, solver statuses and the time split from ``model.history_``."""
    hist = list(getattr(model, "history_", []) or [])
    times: dict[str, float] = {}
    statuses = []
    changed = []
    for h in hist:
        items = h.items() if isinstance(h, dict) else (
            (f.name, getattr(h, f.name)) for f in dataclasses.fields(h)) if dataclasses.is_dataclass(h) else vars(h).items()
        for k, v in items:
            if k.startswith("time") and isinstance(v, (int, float)):
                times[k] = times.get(k, 0.0) + float(v)
        st = _get(h, "status", None) or _get(h, "solver_status", None)
        if st is not None:
            statuses.append(str(st))
        ch = _get(h, "changed", None)
        if ch is None:
            ch = _get(h, "actions_changed", None)
        if ch is not None:
            changed.append(float(ch))
    cycle = getattr(model, "cycle_detected_", None)
    if cycle is None:
        cycle = any(bool(_get(h, "cycle", False)) for h in hist)
    return {
        "n_iter": int(getattr(model, "n_iter_", len(hist))),
        "converged": bool(getattr(model, "converged_", False)),
        "cycle": bool(cycle) if not isinstance(cycle, (int, np.integer)) or isinstance(cycle, bool) else int(cycle),
        "statuses": sorted(set(statuses)),
        "inexact": int(sum(st not in ("optimal",) for st in statuses)),  # evaluation steps not certified
        "changed": changed,
        "time_split": {k: round(v, 4) for k, v in times.items()},
    }


def history_weights(model) -> list[np.ndarray]:
    return [np.asarray(_get(h, "weights", _get(h, "w", None))) for h in getattr(model, "history_", [])
            if _get(h, "weights", _get(h, "w", None)) is not None]


def linear_fit(s: np.ndarray, a: np.ndarray) -> tuple[float, float]:
    """Least-squares gain K of a = −K s through the origin, and max |a + K s|."""
    K = -float(s @ a) / float(s @ s)
    return K, float(np.max(np.abs(a + K * s)))


def lqr_task(cfg: LQRConfig, index: int, seeds: TaskSeeds) -> dict:
    """One learning run on data set ``index``: fit, then compare the greedy policy with the optimum.

    Returns a JSON-able dict: iterations, convergence, cycle flag, solver statuses, the greedy
    actions on :data:`S_GRID`, the policy error :math:`\\sqrt{\\mathrm{mean}_s (a(s) + K^* s)^2}`,
    the fitted gain and the exact cost gap when the policy is linear in s, the gain per
    iteration (quadratic basis), zeros of w, and the time split.
    """
    return lqr_fit(cfg, index, seeds)[0]


def lqr_fit(cfg: LQRConfig, index: int, seeds: TaskSeeds):
    """:func:`lqr_task` that also returns the fitted :class:`~cvxlspi.LSPI` model: ``(summary, model)``."""
    model_lqr, K_star = oracle()
    t0 = time.perf_counter()
    data = lqr_dataset(cfg.n_samples, seeds.named(DATA_KEY), cfg.evaluation == "brm-double")
    t_data = time.perf_counter() - t0
    basis = make_basis(cfg, seeds.named(f"rbf-centers:{cfg.size}") if cfg.basis == "rbf" else None)
    t1 = time.perf_counter()
    model, msgs = fit_model(cfg, data, basis, seed=seeds.integer())
    t_fit = time.perf_counter() - t1
    out = {"key": cfg.key, "label": cfg.label, "index": index, **history_summary(model), "warnings": msgs}
    w = np.asarray(model.weights_, float)
    wmax = float(np.max(np.abs(w))) if w.size else 0.0
    out["n_features"] = int(w.size)
    out["zeros_exact"] = int(np.sum(w == 0))
    out["zeros"] = int(np.sum(np.abs(w) <= ZERO_RTOL * wmax))
    if cfg.basis == "quadratic":
        gains = []
        for wi in history_weights(model):
            try:
                gains.append(float(basis.greedy_gain(wi)[0, 0]))
            except ValueError:
                gains.append(float("nan"))  # a² coefficient not negative: greedy step undefined
        out["gain_per_iter"] = gains
        out["weights"] = w.tolist()
    a = np.asarray(model.predict(S_GRID.reshape(-1, 1)), float).reshape(-1)
    out["actions"] = a.tolist()
    out["policy_error"] = float(np.sqrt(np.mean((a + K_star * S_GRID) ** 2)))
    inner = np.abs(S_GRID) <= 2.0  # where ~95% of the data lie (thesis §6.1.2)
    out["policy_error_inner"] = float(np.sqrt(np.mean((a[inner] + K_star * S_GRID[inner]) ** 2)))
    gain = getattr(model, "gain_", None)
    if gain is not None and cfg.basis == "quadratic":
        K, resid = float(np.asarray(gain).reshape(-1)[0]), 0.0
    else:
        K, resid = linear_fit(S_GRID, a)
    out["gain"] = K
    out["linear_resid"] = resid
    out["linear"] = bool(resid <= LINEAR_TOL)
    if out["linear"]:
        out["finite_value"] = bool(model_lqr.finite_value([[K]]))
        out["cost_gap"] = float(model_lqr.cost_gap([[K]])) if out["finite_value"] else float("inf")
    else:
        out["finite_value"], out["cost_gap"] = None, None
    out["time"] = {"data": round(t_data, 4), "fit": round(t_fit, 4), **out.pop("time_split")}
    return out, model


# ---------------------------------------------------------------------------- the grid
def lqr_plan(budget: LQRBudget) -> dict[str, list[tuple[LQRConfig, int]]]:
    """Runs per output: experiment name -> list of (config, data set index)."""
    common = dict(n_samples=budget.n_samples, max_iter=budget.max_iter)
    D = range(budget.n_datasets)
    plan: dict[str, list] = {}
    plan["fig6_1"] = [(LQRConfig(evaluation=ev, basis="quadratic", n_samples=budget.n_samples,
                                 max_iter=budget.max_iter_exact), i)
                      for ev in ("lstdq", "brm", "brm-double") for i in range(budget.n_datasets_exact)]
    regs = [("none", None)] + [(r, lam) for r in ("ridge", "sqrt-lasso") for lam in budget.lams]
    plan["fig6_3"] = [(LQRConfig(evaluation="lstdq", basis="rbf", size=n, regularizer=r, lam=lam, **common), i)
                      for n in budget.rbf_sizes for r, lam in regs for i in D]
    regs4 = [("none", None), ("wsqrt-lasso", None)] + [("sqrt-lasso", lam) for lam in budget.lams]
    plan["fig6_4"] = [(LQRConfig(evaluation="brm", basis="laplace", size=M, regularizer=r, lam=lam, **common), i)
                      for M in budget.laplace_M for r, lam in regs4 for i in D]
    plan["fig6_5"] = [(LQRConfig(evaluation="brm", basis="laplace", size=20, **common), i) for i in D]
    plan["sparsity"] = [(LQRConfig(evaluation="brm", basis="laplace", size=budget.sparsity_M,
                                   regularizer="wsqrt-lasso", **common), i)
                        for i in range(budget.n_datasets_sparsity)]
    return plan


def _family(cfg: LQRConfig) -> str:
    return regularizer_label(cfg.regularizer, None)


# ---------------------------------------------------------------------------- figures and tables
def _by_config(results: dict) -> dict[str, list[dict]]:
    groups: dict[str, list[dict]] = {}
    for (key, _i), r in sorted(results.items(), key=lambda kv: (kv[0][0], kv[0][1])):
        groups.setdefault(key, []).append(r)
    return groups


def _ok(rs: list) -> list:
    return [r for r in rs if r is not None]


def _best_per_family(configs: dict, groups: dict) -> dict[str, str]:
    """Per regularizer family, the config key with the smallest mean policy error."""
    best: dict[str, tuple[float, str]] = {}
    for key, cfg in configs.items():
        rs = _ok(groups.get(key, []))
        if not rs:
            continue
        err = float(np.mean([r["policy_error"] for r in rs]))
        fam = _family(cfg)
        if fam not in best or err < best[fam][0]:
            best[fam] = (err, key)
    return {fam: key for fam, (_e, key) in best.items()}


#: the optimal policy is orange as in the thesis; regularizer families get the other colours
_FAMILY_COLORS = {"None": "tab:blue", "L2": "tab:green", "L1": "tab:red", "WL1": "tab:purple", "Lasso": "tab:brown"}


def _policy_figures(out, stage, prefix, title, configs, groups, K_star, meta):
    """Best / mean / worst learned policy of the best configuration per family (Fig 6.3/6.4)."""
    from cvxlspi_reproduction.report import figure

    best = _best_per_family(configs, groups)
    files = []
    for which in ("best", "mean", "worst"):
        fig, ax = figure(figsize=(6.4, 4.2))
        for fam, key in sorted(best.items()):
            rs = _ok(groups[key])
            A = np.array([r["actions"] for r in rs])
            errs = np.array([r["policy_error"] for r in rs])
            curve = {"best": A[np.argmin(errs)], "worst": A[np.argmax(errs)], "mean": A.mean(axis=0)}[which]
            ax.plot(S_GRID, curve, color=_FAMILY_COLORS.get(fam, "tab:gray"),
                    label=f"{configs[key].label.split(' ', 1)[1]}")
        ax.plot(S_GRID, -K_star * S_GRID, color="tab:orange", lw=2.5, ls="--", label="Optimal")
        ax.set(xlabel="state s", ylabel="greedy action a(s)", title=f"{title}: {which} of {len(rs)} data sets",
               xlim=(-4, 4))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        name = f"{prefix}_{which}.png"
        out.save_figure(name, fig, f"{title}, {which} learned policy of the best setting per regularizer", stage,
                        meta={**meta, "best_configs": {f: configs[k].label for f, k in best.items()}})
        files.append(name)
    return files, best


def lqr_report(out, stage: str, plan: dict, results: dict, budget: LQRBudget, seed: int = 0) -> dict:
    """Write every §6.1 figure and table from the run results; returns the headline numbers."""
    from cvxlspi_reproduction.report import figure, markdown_table

    model_lqr, K_star = oracle()
    configs = {cfg.key: cfg for runs in plan.values() for cfg, _ in runs}
    groups = _by_config(results)
    summary: dict = {"K_star": K_star}

    # Fig 6.1 -- gain per iteration, exact basis (left: from L0 = 0; right: zoom on the limit)
    fig, (ax, zoom) = figure(1, 2, figsize=(11, 4.2))
    exact = {}
    colors = {"lstdq": "tab:blue", "brm": "tab:green", "brm-double": "tab:purple"}
    for cfg in sorted({c for c, _ in plan["fig6_1"]}, key=lambda c: c.evaluation):
        rs = _ok(groups.get(cfg.key, []))
        if not rs:
            continue
        curves = [[0.0] + r["gain_per_iter"] for r in rs]  # iteration 0: the initial policy a = 0 (L0 = 0)
        n = max(len(c) for c in curves)
        padded = np.array([c + [c[-1]] * (n - len(c)) for c in curves])
        for a_ in (ax, zoom):
            for c in curves:
                a_.plot(range(len(c)), c, color=colors[cfg.evaluation], alpha=0.25, lw=0.8)
            a_.plot(range(n), padded.mean(axis=0), color=colors[cfg.evaluation], lw=2, marker="o", ms=3,
                    label=f"{cfg.method} (mean of {len(rs)})")
        finals = np.array([r["gain"] for r in rs])
        exact[cfg.method] = {
            "final_mean": float(finals.mean()), "final_sd": float(finals.std(ddof=1)) if len(finals) > 1 else 0.0,
            "per_iter_mean": padded.mean(axis=0)[1:].tolist(),
            "iterations_mean": float(np.mean([r["n_iter"] for r in rs])),
            "converged": int(sum(r["converged"] for r in rs)), "n": len(rs),
            "iters_to_1e-3": float(np.mean([next((k for k, g in enumerate(c) if abs(g - c[-1]) <= 1e-3), len(c))
                                            for c in curves])),
            "cost_gap_mean": float(np.mean([r["cost_gap"] for r in rs])),
        }
    for a_ in (ax, zoom):
        a_.axhline(K_star, color="tab:orange", ls="--", lw=2, label=f"optimal K* = {K_star:.4f}")
        a_.axhline(BRPI_LIMIT, color="gray", ls=":", lw=1.5, label=f"BRPI population limit {BRPI_LIMIT:.4f}")
        a_.set(xlabel="policy-iteration step")
        a_.grid(alpha=0.3)
    ax.set(ylabel="gain K (a = −K s)", title="Fig 6.1: exact quadratic basis, from K0 = 0")
    zoom.set(ylim=(0.52, 0.58), xlim=(1.5, None), title="zoom")
    ax.legend(fontsize=8)
    out.save_figure("fig6_1_gain_per_iteration.png", fig, "Fig 6.1: gain per iteration, exact basis (1, s², a², sa)",
                    stage, meta={"configs": [c.label for c, _ in plan["fig6_1"][:1]], "exact": exact})
    summary["exact"] = exact

    # Fig 6.2 -- ranges of states and actions of data set 0
    seeds0 = TaskSeeds(seed, "", 0)
    data = lqr_dataset(budget.n_samples, seeds0.named(DATA_KEY), False)
    S, A = np.asarray(data.states).ravel(), np.asarray(data.actions).ravel()
    fig, axes = figure(1, 2, figsize=(9, 3.4))
    axes[0].hist(S, bins=60, color="tab:blue")
    axes[0].set(title=f"(a) states: [{S.min():.2f}, {S.max():.2f}]", xlabel="s")
    axes[1].hist(A, bins=60, color="tab:green")
    axes[1].set(title=f"(b) actions: [{A.min():.2f}, {A.max():.2f}]", xlabel="a")
    out.save_figure("fig6_2_ranges.png", fig, f"Fig 6.2: states and actions of data set 0 ({len(S)} samples)", stage,
                    meta={"data_seed": seeds0.named(DATA_KEY)})
    summary["ranges"] = {"state": [float(S.min()), float(S.max())], "action": [float(A.min()), float(A.max())],
                         "share_|s|>2": float(np.mean(np.abs(S) > 2))}

    # Fig 6.3 / 6.4 -- best/mean/worst of the best setting per regularizer
    cfg63 = {c.key: c for c, _ in plan["fig6_3"]}
    cfg64 = {c.key: c for c, _ in plan["fig6_4"]}
    _, best63 = _policy_figures(out, stage, "fig6_3_lspi_rbf", "Fig 6.3: LSPI + Gaussian RBFs", cfg63, groups,
                                K_star, {"rbf_width": "factor·(box side)/sqrt(n_centers) per dimension"})
    _, best64 = _policy_figures(out, stage, "fig6_4_brpi_laplace", "Fig 6.4: BRPI + Laplace", cfg64, groups,
                                K_star, {})
    summary["best_rbf"] = {f: cfg63[k].label for f, k in best63.items()}
    summary["best_laplace"] = {f: cfg64[k].label for f, k in best64.items()}

    # Fig 6.5 -- BRPI, 401 Laplace, unregularized, every data set
    fig, ax = figure(figsize=(6.4, 4.2))
    key65 = plan["fig6_5"][0][0].key
    rs = _ok(groups.get(key65, []))
    for r in rs:
        ax.plot(S_GRID, r["actions"], color="tab:blue", alpha=0.5, lw=1)
    ax.plot(S_GRID, -K_star * S_GRID, color="tab:orange", lw=2.5, ls="--", label="Optimal")
    ax.set(xlabel="state s", ylabel="greedy action a(s)", xlim=(-4, 4),
           title=f"Fig 6.5: BRPI, 401 Laplace, no regularization ({len(rs)} data sets)")
    ax.grid(alpha=0.3)
    ax.legend()
    out.save_figure("fig6_5_brpi_laplace401.png", fig, "Fig 6.5: BRPI with 401 Laplace functions, unregularized",
                    stage, meta={"config": plan["fig6_5"][0][0].label})
    summary["laplace401_error_mean"] = float(np.mean([r["policy_error"] for r in rs])) if rs else None

    # Sparsity -- weighted sqrt-LASSO, 901 Laplace
    rs = _ok(groups.get(plan["sparsity"][0][0].key, []))
    zeros = [r["zeros"] for r in rs]
    sp = {
        "n_features": rs[0]["n_features"] if rs else None,
        "zeros_mean": float(np.mean(zeros)) if rs else None,
        "zeros_min": int(min(zeros)) if rs else None, "zeros_max": int(max(zeros)) if rs else None,
        "zeros_exact_mean": float(np.mean([r["zeros_exact"] for r in rs])) if rs else None,
        "policy_error_mean": float(np.mean([r["policy_error"] for r in rs])) if rs else None,
        "n_datasets": len(rs), "threshold": f"|w_i| <= {ZERO_RTOL:g}·max|w|",
        "converged": int(sum(r["converged"] for r in rs)),
    }
    text = ("# Sparsity: weighted sqrt-LASSO BRPI, 901 Laplace functions (M = 30)\n\n"
            f"Thesis: about 555 zeros of 901 (346 used). Zero = {sp['threshold']} (coordinate descent also "
            "returns exact zeros).\n\n"
            + markdown_table([{"data set": r["index"], "zeros": r["zeros"], "exact zeros": r["zeros_exact"],
                               "used": r["n_features"] - r["zeros"], "policy error": r["policy_error"],
                               "iterations": r["n_iter"], "converged": r["converged"]} for r in rs]))
    out.write_markdown("lqr_sparsity.md", text, "Zeros of w, weighted sqrt-LASSO BRPI with 901 Laplace functions",
                       stage)
    summary["sparsity"] = sp

    # Table -- policy error per configuration, cost gap of linear policies
    rows = []
    for key, cfg in configs.items():
        rs = _ok(groups.get(key, []))
        if not rs:
            continue
        errs = np.array([r["policy_error"] for r in rs])
        lin = [r for r in rs if r["linear"]]
        gaps = [r["cost_gap"] for r in lin]
        rows.append({
            "method": cfg.method, "basis": cfg.basis_label, "regularizer": regularizer_label(cfg.regularizer, cfg.lam),
            "solver": cfg.resolved_solver, "datasets": len(rs),
            "error_mean": float(errs.mean()), "error_min": float(errs.min()), "error_max": float(errs.max()),
            "error_inner_mean": float(np.mean([r.get("policy_error_inner", np.nan) for r in rs])),
            "iter_mean": float(np.mean([r["n_iter"] for r in rs])),
            "converged": f"{sum(r['converged'] for r in rs)}/{len(rs)}",
            "cycles": int(sum(bool(r["cycle"]) for r in rs)),
            "inexact_evals": f"{sum(r.get('inexact', 0) for r in rs)}/{sum(r['n_iter'] for r in rs)}",
            "linear": f"{len(lin)}/{len(rs)}",
            "gain_mean(linear)": float(np.mean([r["gain"] for r in lin])) if lin else None,
            "cost_gap_mean(linear)": float(np.mean(gaps)) if gaps else None,
            "cost_gap_max(linear)": float(np.max(gaps)) if gaps else None,
            "zeros_mean": float(np.mean([r["zeros"] for r in rs])),
            "n_features": rs[0]["n_features"],
            "fit_s_mean": float(np.mean([r["time"]["fit"] for r in rs])),
        })
    out.write_csv("lqr_policy_error.csv", rows, "Policy error (RMS of a(s) + K* s on s in [-4, 4]) per "
                  "configuration; gain and exact cost gap of linear-in-s policies", stage)
    out.write_markdown("lqr_policy_error.md", "# LQR (§6.1): policy error per configuration\n\n"
                       f"Policy error = RMS over s ∈ [−4, 4] of a(s) − (−K* s), K* = {K_star:.10f}; "
                       "error_inner: the same over |s| ≤ 2, where about 95% of the states of a data set lie. "
                       f"A policy is *linear* if its greedy actions are within {LINEAR_TOL} of −K s for the "
                       "least-squares K; for those the exact cost gap E_{s0~N(0,1)}[V*(s0) − V_K(s0)] from "
                       "`LQR.cost_gap` (inf if the value of K is infinite). Cycles = policy cycles detected; "
                       "inexact_evals = evaluation steps whose solve was not certified optimal (a CD sweep budget, "
                       "or a rank-deficient closed-form least squares) / all steps.\n\n"
                       + markdown_table(rows), "Policy error and cost gap per configuration", stage)
    summary["table_rows"] = len(rows)
    return summary


# ---------------------------------------------------------------------------- driver
def time_split(results) -> dict:
    """Seconds summed over the runs: data collection, fit (features / solve / greedy), test episodes."""
    split: dict[str, float] = {}
    for r in results:
        if r.ok:
            for k, v in r.value.get("time", {}).items():
                split[k] = split.get(k, 0.0) + float(v)
    return {k: round(v, 2) for k, v in split.items()}


def run_lqr(out, budget: LQRBudget, seed: int = 0, n_jobs: int = 1, backend: str = "loky", scheduler=None,
            progress: bool = True) -> dict:
    """Run the §6.1 sweep and write its outputs into ``out`` (an :class:`~.report.OutputDir`)."""
    t0 = time.perf_counter()
    plan = lqr_plan(budget)
    unique: dict[tuple[str, int], LQRConfig] = {}
    for runs in plan.values():
        for cfg, i in runs:
            unique.setdefault((cfg.key, i), cfg)
    # expensive runs first: better load balance on few workers
    order = sorted(unique.items(), key=lambda kv: -kv[1].n_features)
    tasks = [Task(lqr_task, cfg, key, i, seed, label=f"{cfg.label} #{i}") for (key, i), cfg in order]
    res = run_sweep(tasks, n_jobs=n_jobs, backend=backend, scheduler=scheduler, progress=progress, desc="LQR §6.1")
    results = {(r.key, r.index): r.value for r in res}
    failures = [{"key": r.key, "index": r.index, "error": r.error.strip().splitlines()[-1]} for r in res if not r.ok]
    t_sweep = time.perf_counter() - t0
    task_time = sum(r.wall_time for r in res)
    task_cpu = sum(r.cpu_time for r in res)
    by_basis: dict[str, float] = {}
    for r, t in zip(res, tasks):  # CPU seconds per basis: what dominates, robust to a busy machine
        lab = t.config.basis_label + " " + t.config.method
        by_basis[lab] = by_basis.get(lab, 0.0) + r.cpu_time
    split = time_split(res)
    out.stage("lqr", budget=dataclasses.asdict(budget), base_seed=seed, n_tasks=len(tasks), time_split_s=split,
              seeds=("data set i: collect(seed=derive_seed(base_seed, 'data:lqr', i)); RBF centers: "
                     "derive_seed(base_seed, 'rbf-centers:<n>', i); see cvxlspi_reproduction.sweep"),
              configs=sorted({cfg.key for cfg in unique.values()}),
              sweep_wall_time_s=round(t_sweep, 2), task_time_s=round(task_time, 2), task_cpu_s=round(task_cpu, 2),
              task_cpu_by_basis_s={k: round(v, 2) for k, v in sorted(by_basis.items(), key=lambda kv: -kv[1])},
              failures=failures, n_jobs=n_jobs, backend=backend)
    out.stage("lqr", wall_time_s=round(time.perf_counter() - t0, 2))  # updated after the outputs
    out.write_json("lqr_runs.json", [{"config": dataclasses.asdict(unique[(r.key, r.index)]), "index": r.index,
                                      "result": r.value, "error": r.error, "wall_time_s": r.wall_time}
                                     for r in res], "Raw summaries of every §6.1 run", "lqr")
    summary = lqr_report(out, "lqr", plan, results, budget, seed)
    out.stage("lqr", wall_time_s=round(time.perf_counter() - t0, 2))
    summary["failures"] = failures
    summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
    summary["sweep_wall_time_s"] = round(t_sweep, 2)
    summary["task_cpu_s"] = round(task_cpu, 2)
    summary["task_cpu_by_basis_s"] = out.stages["lqr"]["task_cpu_by_basis_s"]
    return summary
