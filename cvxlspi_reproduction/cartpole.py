r"""Thesis §6.2: LSPI and BRPI on Cart-Pole balancing — Table 6.1 and Fig 6.6.

Read top to bottom: the budgets (:class:`CartPoleBudget`), the completion criteria
(:func:`completed`), the data (:func:`cartpole_dataset`), one run (:func:`cartpole_task`: fit,
then greedy test episodes), the grids (:func:`table61_plan`, :func:`ablation_plan`,
:func:`beyond_plan`), and :func:`run_cartpole`, which runs the screen (Table 6.1 on 3 data sets)
under each λ scale, re-runs every setting that succeeded at least once on 10 fresh data sets
(Fig 6.6) together with the rows beyond the thesis (:data:`BEYOND`), measures the two open
choices (γ and terminal handling) on a subset, and writes the outputs.

Setting (docs/errata.md item 25): ``cvxlspi/CartPoleBalance-v0`` — gymnasium's CartPole-v1 dynamics, 12°
termination, state :math:`s = [\theta, \dot\theta]`, actions {0, 1} (push left/right, the
thesis' {−1, +1}), reward :math:`-\theta_{t+1}^2`; data: 200 episodes of the uniformly random
policy (time limit 200), about 4500 transitions.

Choices the thesis leaves open (stated in the outputs)
-------------------------------------------------------
- γ = 0.95 by default (measured against 0.99 in ``cartpole_ablation.md``);
- terminal handling: ``"bootstrap"`` by default (measured against ``"zero"``). It decides the
  thesis' BRPI WL1-Laplace802 (Fig 6.6): bootstrapped, it falls in about 10 steps on every data
  set; with ``"zero"`` it balances, which is the reading :data:`READINGS` names
  (``"fig66-wl1-terminal-zero"``, :func:`reading_config`; the runs are in docs/comparison.md);
- the λ scale: the thesis' λ acts on the unnormalised sums (``scale="sum"``), ours by default
  on per-sample means (``"mean"``); both are run (``scales``). ``"none"`` and ``"wsqrt-lasso"``
  do not depend on the scale and run once, under the first scale, for both tables;
- test: ``n_test = 10`` greedy episodes per learned policy with limit 500 steps, reset seeds
  ``derive_seed(base_seed, "test:cartpole", data set)`` + k, the same for every configuration.
  A data set is *completed* when its test episodes balance 200 steps by a criterion of
  :data:`CRITERIA`: **any** episode (the thesis' "at least complete the task once", the most
  lenient, which also picks the Fig 6.6 settings), the **first** episode (one fixed start, a
  single test as in the thesis) or the **median** episode. Successes at 500 (CartPole-v1's
  limit) are reported as well;
- RBF centers uniform (seeded) in the box ±1.1·max|s| of the batch, width = box side / √n_c.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import time
import warnings
from dataclasses import dataclass

import numpy as np

from cvxlspi_reproduction.config import SCALE_FREE, CartPoleConfig, regularizer_label
from cvxlspi_reproduction.sweep import Task, TaskSeeds, run_sweep

__all__ = [
    "CartPoleBudget",
    "THESIS_STEPS",
    "CRITERIA",
    "BEYOND",
    "READINGS",
    "completed",
    "cartpole_dataset",
    "make_basis",
    "rollouts",
    "cartpole_task",
    "table61_plan",
    "ablation_plan",
    "beyond_plan",
    "lspi_defaults",
    "reading_config",
    "run_cartpole",
]

#: the thesis' success criterion (balance 200 steps); 500 is CartPole-v1's limit
THESIS_STEPS = 200
DATA_KEY = "data:cartpole"
TEST_KEY = "test:cartpole"
REGS = (("none", None), ("wsqrt-lasso", None), ("sqrt-lasso", 0.001), ("sqrt-lasso", 0.01), ("sqrt-lasso", 0.1),
        ("ridge", 0.001), ("ridge", 0.01), ("ridge", 0.1))
BASES = (("rbf", 200), ("rbf", 400), ("rbf", 800), ("laplace", 202), ("laplace", 802))

#: when a data set counts as completed: which of its test episodes must balance the steps
CRITERIA = {
    "any": "any of the test episodes (the thesis' 'complete the task at least once')",
    "first": "the first test episode (one fixed start: a single test)",
    "median": "the median test episode",
}

#: rows beyond the thesis: name -> (fields of :class:`CartPoleConfig` over :func:`lspi_defaults`,
#: what the row is, the bases it runs on or None for the budget's ``beyond_bases``). Adding a
#: method is one entry; an LSPI option that no configuration field sets goes in
#: ``{"lspi_options": (("name", value),)}``.
BEYOND: dict[str, tuple[dict, str, tuple | None]] = {
    # lam="auto" runs one policy iteration per λ of its grid: ≈ 80 s per fit at 202 features, 202 only
    "defaults": ({}, "LSPI(basis, gamma) with nothing else given", (("laplace", 202),)),
    "ridge-1e-6": ({"regularizer": "ridge", "lam": 1e-6},
                   "the defaults with ridge λ = 1e-6 per sample (the former default)", None),
    # 802 features: about 490 s per fit (20 iterations of 5 folds × 20 λ), 40× a fixed λ, so 202 only
    "ridge-cv": ({"regularizer": "ridge", "lam": "cv"},
                 "the defaults with ridge lam='cv' (5-fold cross-validation by episode at every step)",
                 (("laplace", 202),)),
    "ridge-1e-6-best-residual": ({"regularizer": "ridge", "lam": 1e-6, "select": "best-residual"},
                                 "ridge λ = 1e-6 with select='best-residual' (lowest Bellman optimality residual)",
                                 None),
}


#: readings of the thesis under which a setting it reports and the reproduction misses works:
#: name -> (fields of :class:`CartPoleConfig` over the budget's protocol, what the reading is).
#: Not part of ``run_cartpole``'s plan; build one with :func:`reading_config`.
READINGS: dict[str, tuple[dict, str]] = {
    # why the reproduction misses Fig 6.6's WL1 row: the runs are in docs/comparison.md
    "fig66-wl1-terminal-zero": (
        {"evaluation": "brm", "basis": "laplace", "size": 802, "regularizer": "wsqrt-lasso", "lam": None,
         "terminal": "zero"},
        "the thesis' BRPI WL1-Laplace802 (Fig 6.6) with Q(terminal) = 0 (terminated rows of Φ' zero, as "
        "LSPI's default) instead of bootstrapping through terminations; gymnasium's 12° termination"),
}


def reading_config(name: str, budget: CartPoleBudget | None = None) -> CartPoleConfig:
    """The configuration of the reading ``name`` of :data:`READINGS` under ``budget``'s protocol.

    The budget (default :meth:`CartPoleBudget.full`) gives the data sets' size, γ, the iteration
    cap, the test episodes and the λ scale (its first); the reading overrides the fields it names.
    Run it on data set ``i`` with ``cartpole_task(cfg, i, TaskSeeds(seed, cfg.key, i))`` (the
    Fig 6.6 data sets are ``i = n_screen, ..., n_screen + n_fig66 - 1``).
    """
    from cvxlspi._validation import check_choice

    check_choice(name, "name", tuple(READINGS))
    budget = CartPoleBudget() if budget is None else budget
    fields = dict(READINGS[name][0])
    keys = ("evaluation", "basis", "size", "regularizer", "lam")
    return _cfg(budget, *(fields.pop(k) for k in keys), **fields)


def completed(steps, criterion: str = "any", threshold: int = THESIS_STEPS) -> bool:
    """Whether the test episodes of one data set complete the task by ``criterion``.

    Parameters
    ----------
    steps : array_like of int, shape (n_test,)
        Steps balanced by each test episode, in the order of their reset seeds.
    criterion : {"any", "first", "median"}
        See :data:`CRITERIA`.
    threshold : int, default 200
        Steps to balance (the thesis' 200; 500 is CartPole-v1's limit).

    Returns
    -------
    bool
    """
    from cvxlspi._validation import check_choice

    check_choice(criterion, "criterion", tuple(CRITERIA))
    steps = np.asarray(steps)
    if steps.ndim != 1 or steps.size == 0:
        raise ValueError(f"steps must be a non-empty 1-D array of episode lengths, got shape {steps.shape}")
    if criterion == "any":
        return bool(np.any(steps >= threshold))
    if criterion == "first":
        return bool(steps[0] >= threshold)
    return bool(np.median(steps) >= threshold)


@dataclass(frozen=True)
class CartPoleBudget:
    """Sizes of the §6.2 sweep (full = the thesis' grid; quick = a smoke run with the same outputs).

    ``max_iter = 10``: almost no Cart-Pole run meets the stopping rule (the greedy actions keep
    changing on a few percent of the batch), so the cost is proportional to the cap; every run's
    convergence and cycle flags are reported. ``scales``: the λ scales of Table 6.1 and Fig 6.6
    (the first one also runs the ablation and the scale-free rows). The rows beyond the thesis
    (``beyond``, names of :data:`BEYOND`) run on the Fig 6.6 data sets with ``beyond_bases``
    (those of the entry, if it names some, that are among them) and ``beyond_max_iter``
    iterations (None: LSPI's default).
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
    scales: tuple = ("mean", "sum")
    beyond: tuple = tuple(BEYOND)
    beyond_bases: tuple = (("laplace", 202), ("laplace", 802))
    beyond_max_iter: int | None = None

    def __post_init__(self):
        from cvxlspi._validation import check_choice
        from cvxlspi.vocabulary import SCALES

        if not isinstance(self.scales, tuple) or not self.scales:
            raise TypeError(f"scales must be a non-empty tuple of {list(SCALES)}, got {self.scales!r}")
        for sc in self.scales:
            check_choice(sc, "scales", SCALES)
        if len(set(self.scales)) != len(self.scales):
            raise ValueError(f"scales must not repeat a scale, got {self.scales!r}")
        for name in self.beyond:
            check_choice(name, "beyond", tuple(BEYOND))

    @classmethod
    def full(cls, scales: tuple = ("mean", "sum")) -> CartPoleBudget:
        return cls(scales=tuple(scales))

    @classmethod
    def quick(cls, scales: tuple = ("mean", "sum")) -> CartPoleBudget:
        return cls(n_screen=1, n_fig66=2, max_fig66_settings=4, regs=(("none", None), ("wsqrt-lasso", None), ("ridge", 0.01)),
                   bases=(("rbf", 200), ("laplace", 202)), max_iter=6, n_test=3, test_steps=500,
                   ablation_bases=(("laplace", 202),), ablation_regs=(("wsqrt-lasso", None),), n_ablation=1,
                   scales=tuple(scales), beyond=("ridge-1e-6", "ridge-1e-6-best-residual"),  # cv, auto: ~20×
                   beyond_bases=(("laplace", 202),), beyond_max_iter=6)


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
    model = LSPI(basis, terminal=cfg.terminal, **cfg.lspi_kwargs())
    t1 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(data)
        t_fit = time.perf_counter() - t1
        steps = rollouts(model.predict, cfg.n_test, cfg.test_steps, seeds.named(TEST_KEY))
    t_test = time.perf_counter() - t1 - t_fit
    from cvxlspi_reproduction.lqr import history_summary

    out = {"key": cfg.key, "label": cfg.label, "index": index, "n_samples": len(data), **history_summary(model)}
    out["warnings"] = sorted({f"{w.category.__name__}: {str(w.message)[:160]}" for w in caught})[:5]
    w = np.asarray(model.weights_, float)
    out["n_features"] = int(w.size)
    out["zeros"] = int(np.sum(np.abs(w) <= 1e-8 * max(float(np.max(np.abs(w))), 1e-300)))
    out["steps"] = steps.tolist()
    out["median_steps"] = float(np.median(steps))
    out["success200"] = completed(steps, "any")
    out["success500"] = completed(steps, "any", cfg.test_steps)
    out["completed200"] = {c: completed(steps, c) for c in CRITERIA}
    out["share200"] = float(np.mean(steps >= THESIS_STEPS))
    out["time"] = {"data": round(t_data, 4), "fit": round(t_fit, 4), "test": round(t_test, 4),
                   **out.pop("time_split")}
    return out, model


# ---------------------------------------------------------------------------- grids
def _cfg(budget: CartPoleBudget, evaluation, basis, size, reg, lam, **kw) -> CartPoleConfig:
    base = dict(n_episodes=budget.n_episodes, max_iter=budget.max_iter, n_test=budget.n_test,
                test_steps=budget.test_steps, gamma=budget.gamma, terminal=budget.terminal, scale=budget.scales[0])
    base.update(kw)
    return CartPoleConfig(evaluation=evaluation, basis=basis, size=size, regularizer=reg, lam=lam, **base)


def _at_scale(budget: CartPoleBudget, scale: str, reg: str) -> str:
    """The scale a run is made at: ``scale``, except that scale-free regularizers run once, at the first."""
    return budget.scales[0] if reg in SCALE_FREE else scale


def table61_plan(budget: CartPoleBudget, scale: str | None = None) -> list[CartPoleConfig]:
    """Table 6.1 at one λ scale (default: the first of ``budget.scales``): every (method, regularizer, basis).

    LSPI + WL1 (not run in the thesis) included. ``"none"`` and ``"wsqrt-lasso"`` configurations
    carry the budget's first scale whatever ``scale`` is (they do not depend on it), so the
    tables of both scales share those runs.
    """
    scale = budget.scales[0] if scale is None else scale
    return [_cfg(budget, ev, b, n, r, lam, scale=_at_scale(budget, scale, r)) for ev in budget.evaluations
            for r, lam in budget.regs for b, n in budget.bases]


def ablation_plan(budget: CartPoleBudget) -> list[CartPoleConfig]:
    """γ × terminal handling on a subset of settings (the thesis gives neither, docs/errata.md item 26)."""
    return [_cfg(budget, ev, b, n, r, lam, gamma=g, terminal=term)
            for ev in budget.evaluations for r, lam in budget.ablation_regs for b, n in budget.ablation_bases
            for g in budget.ablation_gammas for term in budget.ablation_terminals]


def lspi_defaults() -> dict:
    """The :class:`CartPoleConfig` fields of ``LSPI(basis, gamma)``, read from LSPI's signature.

    A default λ of None becomes the value LSPI uses for it: ``DEFAULT_RIDGE_LAM`` (per sample)
    for ridge, ``"cv"`` for the L1 kinds.
    """
    from cvxlspi import LSPI
    from cvxlspi.model_selection import DEFAULT_RIDGE_LAM
    from cvxlspi.vocabulary import NEEDS_LAM

    params = inspect.signature(LSPI).parameters
    d = {k: params[k].default for k in ("evaluation", "regularizer", "lam", "solver", "max_iter", "terminal",
                                        "scale", "select")}
    if d["lam"] is None and d["regularizer"] in NEEDS_LAM:
        d["lam"] = DEFAULT_RIDGE_LAM if d["regularizer"] == "ridge" else "cv"
    return d


def beyond_plan(budget: CartPoleBudget) -> list[tuple[str, CartPoleConfig]]:
    """The rows beyond the thesis: ``(name, config)`` for every name of ``budget.beyond`` and basis.

    Each starts from :func:`lspi_defaults` (so ``"defaults"`` is exactly ``LSPI(basis, gamma)``,
    including its terminal handling and iteration cap) with the protocol of the reproduction:
    its data sets, γ and test episodes.
    """
    base = lspi_defaults()
    if budget.beyond_max_iter is not None:
        base["max_iter"] = budget.beyond_max_iter
    plan = []
    for name in budget.beyond:
        over, _what, bases = BEYOND[name]
        fields = dict(base, **over)
        for b, n in (budget.beyond_bases if bases is None else [x for x in bases if x in budget.beyond_bases]):
            plan.append((name, CartPoleConfig(basis=b, size=n, gamma=budget.gamma, n_episodes=budget.n_episodes,
                                              n_test=budget.n_test, test_steps=budget.test_steps, **fields)))
    return plan


def _setting(cfg: CartPoleConfig) -> str:
    return f"{cfg.method} {regularizer_label(cfg.regularizer, cfg.lam)}-{cfg.basis_label}"


def _unique(configs) -> list[CartPoleConfig]:
    return list({c.key: c for c in configs}.values())


# ---------------------------------------------------------------------------- outputs
_MARK = {True: "✓", False: "✗", None: "—"}
_SCALE_NOTE = {"mean": "λ acts on the per-sample means (A = ΦᵀC/N; our default)",
               "sum": "λ acts on the unnormalised sums (A = ΦᵀC), as in the thesis"}


def _runs(cfg, results, indices) -> list[dict]:
    return [x for x in (results.get((cfg.key, i)) for i in indices) if x is not None]


def _counts(rs, test_steps) -> dict:
    """Data sets completed per criterion (200 steps), with a 500-step episode, converged."""
    out = {c: int(sum(completed(x["steps"], c) for x in rs)) for c in CRITERIA}
    out["500"] = int(sum(completed(x["steps"], "any", test_steps) for x in rs))
    return out


def _table61(out, stage, budget, plans, results) -> dict:
    from cvxlspi_reproduction.report import THESIS, markdown_table

    cols = [f"{'RBF' if b == 'rbf' else 'Laplace'}{n}" for b, n in budget.bases]
    thesis_cols = THESIS["table61_columns"]
    rows_csv, sections, by_scale = [], [], {}
    screen = range(budget.n_screen)
    for scale, configs in plans.items():
        rows_md, cells = [], {}
        agree, compared = dict.fromkeys(CRITERIA, 0), 0
        for ev in budget.evaluations:
            method = {"lstdq": "LSPI", "brm": "BRPI"}[ev]
            for r, lam in budget.regs:
                reg = regularizer_label(r, lam)
                row = {"method": method, "regularizer": reg}
                for (b, n), col in zip(budget.bases, cols):
                    cfg = next(c for c in configs if c.evaluation == ev and c.regularizer == r and c.lam == lam
                               and c.basis == b and c.size == n)
                    rs = _runs(cfg, results, screen)
                    k = _counts(rs, budget.test_steps)
                    ok = {c: k[c] > 0 for c in CRITERIA}
                    th = THESIS["table61"][method].get(reg, [None] * 5)
                    tval = th[thesis_cols.index(col)] if col in thesis_cols else None
                    if tval is not None:
                        compared += 1
                        for c in CRITERIA:
                            agree[c] += int(ok[c] == tval)
                    row[col] = (f"{''.join(_MARK[ok[c]] for c in CRITERIA)} "
                                f"{'/'.join(str(k[c]) for c in CRITERIA)} of {len(rs)} ({k['500']}) "
                                f"[thesis {_MARK[tval]}]")
                    cells[f"{method} {reg} {col}"] = ok
                    rows_csv.append({"scale": scale, "run_scale": cfg.scale, "method": method, "regularizer": reg,
                                     "basis": col, "datasets": len(rs),
                                     **{f"success200_{c}": k[c] for c in CRITERIA}, "success500": k["500"],
                                     "converged": sum(x["converged"] for x in rs),
                                     "cycles": sum(bool(x["cycle"]) for x in rs),
                                     "inexact_evals": sum(x.get("inexact", 0) for x in rs),
                                     "evals": sum(x["n_iter"] for x in rs),
                                     "median_steps": float(np.median([np.median(x["steps"]) for x in rs])) if rs else None,
                                     "iter_mean": float(np.mean([x["n_iter"] for x in rs])) if rs else None,
                                     "fit_s_mean": float(np.mean([x["time"]["fit"] for x in rs])) if rs else None,
                                     "thesis": _MARK[tval]})
                rows_md.append(row)
        by_scale[scale] = {"agree": agree, "compared": compared, "cells": cells,
                           "n_success": {c: int(sum(v[c] for v in cells.values())) for c in CRITERIA}}
        shared = [r for r, _ in budget.regs if r in SCALE_FREE]
        note = (f" The rows {', '.join(regularizer_label(r, None) for r in dict.fromkeys(shared))} do not depend "
                f"on the scale: they are the runs made at scale \"{budget.scales[0]}\"."
                if scale != budget.scales[0] and shared else "")
        sections.append(f"\n## scale = \"{scale}\": {_SCALE_NOTE[scale]}\n\n" + (f"{note.strip()}\n\n" if note else "")
                        + markdown_table(rows_md, ["method", "regularizer", *cols])
                        + f"\nAgreement with the thesis' marks ({' / '.join(CRITERIA)}): "
                        + " / ".join(f"{agree[c]}" for c in CRITERIA) + f" of {compared} cells.\n")
    agree_rows = [{"scale": sc, **{c: f"{v['agree'][c]}/{v['compared']}" for c in CRITERIA}}
                  for sc, v in by_scale.items()]
    out.write_csv("table6_1.csv", rows_csv, "Table 6.1: data sets of the screen completed (200 steps by each "
                  "criterion; 500 steps by any episode), per λ scale", stage)
    text = (f"# Table 6.1: Cart-Pole, {budget.n_screen} data sets of {budget.n_episodes} random episodes\n\n"
            f"Cell: three marks, one per completion criterion — **any** / **first** / **median** of the "
            f"{budget.n_test} test episodes balances {THESIS_STEPS} steps — each ✓ if at least one data set is "
            f"completed by it; `a/f/m of n` = data sets completed by each criterion; `(k)` = data sets with a "
            f"{budget.test_steps}-step episode; [thesis mark]. γ = {budget.gamma}, terminal = {budget.terminal}, "
            f"max_iter = {budget.max_iter}. Thesis header 801 read as 802 (docs/errata.md item 17); the thesis did "
            "not run LSPI + WL1 (—). One section per λ scale; the thesis' λ acts on the unnormalised sums "
            "(\"sum\").\n\n## Cells agreeing with the thesis, per scale and criterion\n\n"
            + markdown_table(agree_rows, ["scale", *CRITERIA]) + "".join(sections))
    out.write_markdown("table6_1.md", text, "Table 6.1 with the thesis' marks, per λ scale", stage)
    first = by_scale[budget.scales[0]]
    return {"scales": list(plans), "by_scale": by_scale, "agree": first["agree"]["any"],
            "compared": first["compared"]}


def _fig66_figure(budget, scale, data):
    from cvxlspi_reproduction.report import figure

    if not data:
        fig, ax = figure(figsize=(6, 2))
        ax.text(0.5, 0.5, "no setting succeeded in the screen", ha="center", va="center")
        ax.set_axis_off()
        return fig
    data = sorted(data, key=lambda d: np.median(d[1]))
    fig, ax = figure(figsize=(8, 0.45 * len(data) + 1.6))
    ax.boxplot([d[1] for d in data], vert=False, widths=0.6, showfliers=False)
    rng = np.random.default_rng(0)  # jitter only
    for k, (_n, med, best, first) in enumerate(data, start=1):
        y = k + rng.uniform(-0.15, 0.15, len(med))
        ax.scatter(med, y, s=14, color="tab:blue", zorder=3, label="median test episode" if k == 1 else None)
        ax.scatter(best, y, s=14, marker="x", color="tab:red", zorder=3, label="best test episode" if k == 1 else None)
        ax.scatter(first, y, s=12, marker="^", color="tab:green", zorder=3, alpha=0.7,
                   label="first test episode" if k == 1 else None)
    ax.set_yticks(range(1, len(data) + 1), [d[0] for d in data], fontsize=8)
    ax.axvline(THESIS_STEPS, color="gray", ls="--", lw=1)
    ax.set(xlabel=f"steps balanced (limit {budget.test_steps})",
           title=f"Fig 6.6 (λ scale \"{scale}\"): settings that succeeded in Table 6.1, {budget.n_fig66} fresh data sets")
    ax.legend(fontsize=8, loc="lower right")
    return fig


def _fig66_name(scale: str) -> str:
    return "fig6_6_steps_balanced.png" if scale == "mean" else f"fig6_6_steps_balanced_{scale}.png"


def _fig66_row(cfg, rs, budget) -> dict:
    med = np.array([x["median_steps"] for x in rs])
    k = _counts(rs, budget.test_steps)
    return {"datasets": len(rs), **{f"completed200_{c}": k[c] for c in CRITERIA}, "completed500": k["500"],
            "median500": int(sum(completed(x["steps"], "median", budget.test_steps) for x in rs)),
            "median_of_medians": float(np.median(med)),
            "sd_of_medians": float(np.std(med, ddof=1)) if len(med) > 1 else 0.0,
            "median_best_episode": float(np.median([max(x["steps"]) for x in rs])),
            "converged": f"{sum(x['converged'] for x in rs)}/{len(rs)}"}


def _fig66(out, stage, budget, winners, results) -> dict:
    from cvxlspi_reproduction.report import THESIS, markdown_table

    idx = list(range(budget.n_screen, budget.n_screen + budget.n_fig66))
    rows, by_scale = [], {}
    for scale, configs in winners.items():
        data, srows = [], []
        for cfg in configs:
            rs = _runs(cfg, results, idx)
            if not rs:
                continue
            name = _setting(cfg)
            th = THESIS["fig66"].get(name, {})
            passed = [c for c in CRITERIA if any(completed(x["steps"], c)
                                                 for x in _runs(cfg, results, range(budget.n_screen)))]
            srows.append({"scale": scale, "setting": name, **_fig66_row(cfg, rs, budget),
                          "screen_passed": ",".join(passed), "thesis_completed": th.get("completed"),
                          "thesis_median": th.get("median")})
            data.append((name, np.array([x["median_steps"] for x in rs]), np.array([max(x["steps"]) for x in rs]),
                         np.array([x["steps"][0] for x in rs])))
        out.save_figure(_fig66_name(scale), _fig66_figure(budget, scale, data),
                        f"Fig 6.6, λ scale '{scale}': steps balanced per data set (box = median test episodes, "
                        "dots = medians, crosses = best episode, triangles = first episode)", stage)
        srows.sort(key=lambda r: (-r["completed200_any"], -r["median_of_medians"]))
        by_scale[scale] = srows
        rows += srows
    out.write_csv("fig6_6.csv", rows, "Fig 6.6 data: completions over fresh data sets per successful setting and "
                  "λ scale", stage)
    text = (f"# Fig 6.6: settings that succeeded in the screen, on {budget.n_fig66} fresh data sets (indices "
            f"{idx[0]}–{idx[-1]})\n\ncompleted200_any / _first / _median = data sets on which any / the first / "
            f"the median test episode balanced {THESIS_STEPS} steps; completed500 = data sets with a "
            f"{budget.test_steps}-step episode, median500 = data sets whose median episode reached it; medians are "
            f"over the {budget.n_test} test episodes of a data set, then over data sets. The settings are those "
            "that passed the screen by the any-criterion (screen_passed lists the criteria they passed).\n")
    for scale, srows in by_scale.items():
        text += (f"\n## scale = \"{scale}\": {_SCALE_NOTE[scale]} (`{_fig66_name(scale)}`)\n\n"
                 + markdown_table([{k: v for k, v in r.items() if k != "scale"} for r in srows]))
    out.write_markdown("fig6_6.md", text, "Fig 6.6 table, per λ scale", stage)
    return {"settings": by_scale.get(budget.scales[0], []), "by_scale": by_scale}


def _beyond(out, stage, budget, plan, results) -> dict:
    from cvxlspi_reproduction.report import markdown_table

    idx = range(budget.n_screen, budget.n_screen + budget.n_fig66)
    rows = []
    for name, cfg in plan:
        rs = _runs(cfg, results, idx)
        if not rs:
            continue
        share = float(np.mean([s >= budget.test_steps for x in rs for s in x["steps"]]))
        rows.append({"row": name, "setting": cfg.label, "what": BEYOND[name][1],
                     "options": f"terminal={cfg.terminal}, max_iter={cfg.max_iter}, scale={cfg.scale}",
                     **_fig66_row(cfg, rs, budget), "episodes500_share": share,
                     "fit_s_mean": float(np.mean([x["time"]["fit"] for x in rs]))})
    out.write_csv("cartpole_beyond.csv", rows, "Beyond the thesis: LSPI's defaults, lam='cv' and "
                  "select='best-residual' on the Fig 6.6 data sets", stage)
    out.write_markdown("cartpole_beyond.md", "# Cart-Pole beyond the thesis: the toolkit's own methods\n\n"
                       f"On the Fig 6.6 data sets and test episodes (γ = {budget.gamma}); each row starts from "
                       "`LSPI(basis, gamma)` (its terminal handling, iteration cap and λ) and changes what `what` "
                       "says. Columns as in fig6_6.md; episodes500_share = share of all test episodes that reach "
                       f"{budget.test_steps} steps.\n\n" + markdown_table(rows), "Rows beyond the thesis", stage)
    return {"rows": rows}


def _ablation(out, stage, budget, configs, results) -> dict:
    from cvxlspi_reproduction.report import markdown_table

    rows = []
    for cfg in configs:
        rs = _runs(cfg, results, range(budget.n_ablation))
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
                       f"bootstrap like time limits. λ scale \"{budget.scales[0]}\". Success = a test episode "
                       "balanced 200 steps.\n\n## Totals\n\n"
                       + markdown_table(agg_rows) + "\n## Per setting\n\n" + markdown_table(rows),
                       "γ and terminal-handling ablation", stage)
    return {"totals": agg_rows}


def select_fig66(screen, results, budget: CartPoleBudget) -> list[CartPoleConfig]:
    """Settings re-run for Fig 6.6: those that succeeded on a screen data set, best first.

    Success is the any-criterion (the most lenient of :data:`CRITERIA`, so every setting that
    passes the screen by another criterion is among them). Ranked by the number of screen data
    sets with a 200-step test episode, then by the share of such episodes; at most
    ``budget.max_fig66_settings`` of them, plus every setting the thesis discusses in §6.2 (if
    it succeeded here) so that ``comparison.md`` can put the numbers side by side. The thesis
    re-ran every successful setting; the any-criterion lets about 30 of 80 settings through,
    so the cap keeps the budget.
    """
    from cvxlspi_reproduction.report import THESIS

    def score(c):
        rs = _runs(c, results, range(budget.n_screen))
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


def _samples(results) -> dict:
    """Transitions per data set, counted once per data set index.

    (A mean over runs would weight each data set by the number of settings run on it, which
    changes with the settings Fig 6.6 re-runs, although every data set is the same.)
    """
    per = {}
    for (_key, index), v in results.items():
        if v is not None:
            per.setdefault(index, v["n_samples"])
    n = np.array(list(per.values()), float)
    return {"n_datasets": len(per), "mean": float(n.mean()) if n.size else None,
            "min": int(n.min()) if n.size else None, "max": int(n.max()) if n.size else None}


def run_cartpole(out, budget: CartPoleBudget, seed: int = 0, n_jobs: int = 1, backend: str = "loky",
                 scheduler=None, progress: bool = True) -> dict:
    """Run the §6.2 sweeps (screen per λ scale, Fig 6.6 re-runs and the rows beyond the thesis,
    ablation) and write their outputs."""
    t0 = time.perf_counter()
    kw = dict(n_jobs=n_jobs, backend=backend, scheduler=scheduler, progress=progress)
    plans = {sc: table61_plan(budget, sc) for sc in budget.scales}
    screen = _unique(c for sc in budget.scales for c in plans[sc])
    ablation = ablation_plan(budget)
    screen_keys = {c.key for c in screen}
    # stage 1: Table 6.1 screen at every scale, plus the ablation runs that are not screen runs
    tasks = _tasks(screen, range(budget.n_screen), seed)
    tasks += [t for t in _tasks(ablation, range(budget.n_ablation), seed)
              if not (t.key in screen_keys and t.index < budget.n_screen)]
    res1 = run_sweep(tasks, desc="Cart-Pole Table 6.1 + ablation", **kw)
    results = {(r.key, r.index): r.value for r in res1}
    t1 = time.perf_counter()
    out.stage("cartpole", screen_wall_time_s=round(t1 - t0, 2), wall_time_s=round(t1 - t0, 2))
    summary = {"table61": _table61(out, "cartpole", budget, plans, results),
               "ablation": _ablation(out, "cartpole", budget, ablation, results)}
    # stage 2: the settings that succeeded at least once, and the rows beyond the thesis, on fresh data sets
    winners = {sc: select_fig66(plans[sc], results, budget) for sc in budget.scales}
    beyond = beyond_plan(budget)
    fig_idx = range(budget.n_screen, budget.n_screen + budget.n_fig66)
    tasks2 = _tasks(_unique([c for sc in budget.scales for c in winners[sc]] + [c for _, c in beyond]), fig_idx, seed)
    res2 = run_sweep(tasks2, desc="Cart-Pole Fig 6.6 + beyond the thesis", **kw)
    results.update({(r.key, r.index): r.value for r in res2})
    t2 = time.perf_counter()
    allres = res1 + res2
    failures = [{"key": r.key, "index": r.index, "error": r.error.strip().splitlines()[-1]} for r in allres if not r.ok]
    by_basis: dict[str, float] = {}
    fit_time = test_time = 0.0
    for r in allres:
        if r.ok:
            lab = r.value["label"].split(" [")[0].split("-")[-1] + " " + r.value["label"].split(" ")[0]
            by_basis[lab] = by_basis.get(lab, 0.0) + r.cpu_time
            fit_time += r.value["time"]["fit"]
            test_time += r.value["time"]["test"]
    from cvxlspi_reproduction.lqr import time_split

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
                       "test_steps": budget.test_steps, "scales": list(budget.scales),
                       "scale_free": "none and wsqrt-lasso run once, at scale " + repr(budget.scales[0]),
                       "success": {c: f"{d} balances >= {THESIS_STEPS} steps" for c, d in CRITERIA.items()},
                       "fig66_selection": "any-criterion on the screen",
                       "rbf": "centers uniform in ±1.1·max|s| of the batch, width = side/sqrt(n_centers)",
                       "theta_threshold_deg": 12.0})
    out.stage("cartpole", wall_time_s=round(time.perf_counter() - t0, 2))  # updated after the outputs
    configs_all = {c.key: c for c in screen + ablation + [c for _, c in beyond]}
    out.write_json("cartpole_runs.json", [{"config": dataclasses.asdict(configs_all[r.key]), "index": r.index,
                                           "result": r.value, "error": r.error, "wall_time_s": r.wall_time}
                                          for r in allres], "Raw summaries of every §6.2 run", "cartpole")
    summary["fig66"] = _fig66(out, "cartpole", budget, winners, results)
    summary["fig66"]["n_winners"] = {sc: sum(any((results.get((c.key, i)) or {}).get("success200")
                                                 for i in range(budget.n_screen)) for c in plans[sc])
                                     for sc in budget.scales}
    summary["beyond"] = _beyond(out, "cartpole", budget, beyond, results)
    summary["samples"] = _samples(results)
    summary["samples_mean"] = summary["samples"]["mean"]
    summary["failures"] = failures
    summary["wall_time_s"] = round(time.perf_counter() - t0, 2)
    summary["fit_time_s"], summary["test_time_s"] = round(fit_time, 2), round(test_time, 2)
    summary["task_cpu_s"] = out.stages["cartpole"]["task_cpu_s"]
    summary["task_cpu_by_basis_s"] = out.stages["cartpole"]["task_cpu_by_basis_s"]
    summary["stage_wall_time_s"] = {"screen": round(t1 - t0, 2), "fig66_beyond": round(t2 - t1, 2)}
    out.stage("cartpole", wall_time_s=summary["wall_time_s"], samples=summary["samples"])
    return summary
