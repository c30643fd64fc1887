r"""``cvxlspi reproduce`` and ``cvxlspi run``: thesis chapter 6 in one call, or one configuration.

>>> from cvxlspi_reproduction import reproduce
>>> info = reproduce("lqr", quick=True, out="results", progress=False)    # doctest: +SKIP
>>> info["files"]                                                         # doctest: +SKIP

:func:`reproduce` runs the §6.1 (LQR) and/or §6.2 (Cart-Pole) sweeps
(:mod:`cvxlspi_reproduction.lqr`, :mod:`cvxlspi_reproduction.cartpole`), writes their figures and
tables, ``comparison.md`` (our numbers next to the thesis') and ``manifest.json`` (configuration,
seeds, package versions and wall time of every file). :func:`run_one` fits a single configuration
and returns a JSON-able summary.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from cvxlspi_reproduction.config import CartPoleConfig, LQRConfig, config_to_dict
from cvxlspi._validation import check_fit_size
from cvxlspi_reproduction.report import THESIS, OutputDir, markdown_table
from cvxlspi.io import jsonable
from cvxlspi_reproduction.sweep import TaskSeeds, check_parallel_options

__all__ = ["check_out_dir", "check_reproduce_options", "reproduce", "run_one", "write_comparison"]

WHICH = ("all", "lqr", "cartpole")
#: ``scale`` of :func:`reproduce`: one λ scale, or both (the thesis' "sum" next to our "mean")
SCALE_CHOICES = ("mean", "sum", "both")


def _scales(scale) -> tuple:
    """The λ scales of the Cart-Pole grids: ``"both"`` (the default, None) runs "mean" then "sum"."""
    return ("mean", "sum") if scale is None or scale == "both" else (scale,)


def _check_int(value, name, minimum):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int, got {type(value).__name__} {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def check_out_dir(out, name: str = "out") -> Path:
    """Return ``out`` as a Path after checking it can be a directory and can be written.

    Raises ``ValueError`` if ``out`` or one of its parents is an existing file, if no file can be
    created where the run will be staged (tried, not inferred from permission bits:
    :func:`cvxlspi.fitting.check_output_path`), and if it is the current directory or holds it
    (the run is written beside ``out`` and swapped in).
    """
    from cvxlspi.fitting import check_output_path

    if not isinstance(out, (str, os.PathLike)):
        raise TypeError(f"{name} must be a str or Path, got {type(out).__name__}")
    path = Path(out)
    for q in (path, *path.parents):
        if q.exists() and not q.is_dir():
            what = "is a file" if q == path else f"is under the file {str(q)!r}"
            raise ValueError(f"{name} must be a directory, got {str(path)!r}, which {what}")
    resolved, cwd = path.resolve(), Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents:
        raise ValueError(
            f"{name} must not be the current directory or one holding it, got {str(path)!r}; "
            "pass a subdirectory such as 'results'"
        )
    check_output_path(path, name, directory=True)
    return path


def check_reproduce_options(which="all", quick=False, out="results", n_jobs=1, backend="loky", scheduler=None,
                            seed=0, scale=None, scheduler_timeout: float | None = None) -> None:
    """Validate the arguments of :func:`reproduce` before anything runs (the CLI's usage errors).

    ``n_jobs`` is bounded by the number of CPUs this process may use (unless the work goes to
    a dask ``scheduler`` elsewhere): more local workers than cores only oversubscribe the machine,
    and very large values exhaust its semaphores. ``scale`` applies to the Cart-Pole part, so
    ``which="lqr"`` with ``scale="sum"`` or ``"both"`` is refused rather than ignored. With
    ``scheduler_timeout`` (seconds), a dask scheduler address is also contacted: one that does not
    answer in time is a ``ValueError`` now rather than an ``OSError`` once the run has started.
    """
    if not isinstance(which, str) or which not in WHICH:
        raise ValueError(f"which must be one of {WHICH}, got {which!r}")
    if scale is not None:
        if not isinstance(scale, str):
            raise TypeError(f"scale must be a str, one of {list(SCALE_CHOICES)}, got {type(scale).__name__} {scale!r}")
        if scale not in SCALE_CHOICES:
            raise ValueError(f"scale must be one of {list(SCALE_CHOICES)}, got {scale!r}")
        if which == "lqr" and scale != "mean":
            raise ValueError(f"scale applies to the Cart-Pole part (Table 6.1, Fig 6.6) and the LQR part runs at "
                             f"'mean': expected scale='mean' or no scale with which='lqr', got scale={scale!r}")
    if not isinstance(quick, (bool, np.bool_)):
        raise TypeError(f"quick must be a bool, got {type(quick).__name__}")
    check_parallel_options(n_jobs, backend, scheduler)
    n_cpu = _cpu_count()
    if scheduler is None and n_jobs > n_cpu:
        raise ValueError(f"n_jobs must be <= the number of CPUs ({n_cpu}) or -1 (all of them), got {n_jobs}")
    _check_int(seed, "seed", 0)
    check_out_dir(out)
    if backend == "dask":
        from cvxlspi_reproduction.sweep import check_scheduler, import_dask

        import_dask()
        if scheduler is not None and scheduler_timeout is not None:
            check_scheduler(scheduler, timeout=scheduler_timeout)


@contextlib.contextmanager
def _staged_dir(out: Path):
    """Write into a hidden sibling of ``out`` and swap it in whole once the run has finished.

    The sibling starts as a copy of ``out`` (runs of ``lqr`` and ``cartpole`` accumulate). An
    interrupted or failing run removes it and leaves ``out`` exactly as it was, so nothing that
    looks complete ever describes a half-written run.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        if out.exists():
            shutil.copytree(out, tmp, dirs_exist_ok=True)
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
        old.rmdir()
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def _scheduler(backend: str, scheduler, n_jobs: int):
    """One dask client for all sweeps of a run (a local cluster when no address is given)."""
    if backend != "dask":
        yield None
        return
    from cvxlspi_reproduction.sweep import import_dask

    distributed = import_dask()
    if isinstance(scheduler, distributed.Client):
        yield scheduler
        return
    with contextlib.ExitStack() as stack:
        if scheduler is None:
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=max(n_jobs, 1), threads_per_worker=1, processes=True, dashboard_address=None))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            from cvxlspi_reproduction.sweep import SCHEDULER_TIMEOUT, _connect

            client = stack.enter_context(_connect(distributed, scheduler, SCHEDULER_TIMEOUT))
        yield client


def reproduce(which: str = "all", quick: bool = False, out="results", n_jobs: int = 1, backend: str = "loky",
              scheduler=None, seed: int = 0, progress: bool = True, scale: str | None = None) -> dict:
    """Regenerate the figures and tables of thesis chapter 6.

    Parameters
    ----------
    which : {"all", "lqr", "cartpole"}
    quick : bool, default False
        Reduced budgets (fewer data sets, settings and iterations; the same files) for a smoke run.
    out : str or Path, default "results"
        Output directory (created). Running ``lqr`` and ``cartpole`` separately into the same
        directory accumulates (the manifest and ``comparison.md`` cover both). The run is written
        into a hidden sibling ``.<out>.partial-*`` and swapped in when it has finished: an
        interrupted run leaves ``out`` as it was.
    n_jobs : int, default 1
        Parallel workers (``-1``: all cores); at most the number of CPUs unless a dask
        ``scheduler`` is given.
    backend : {"loky", "dask"}
    scheduler : str, optional
        dask scheduler address (``tcp://host:8786``); default a local cluster of ``n_jobs`` workers.
    seed : int, default 0
        Base seed; every data set, RBF placement and test episode derives from it
        (:func:`cvxlspi_reproduction.sweep.derive_seed`), independently of ``n_jobs``.
    progress : bool, default True
        tqdm progress bars.
    scale : {"both", "mean", "sum"}, optional
        λ scale of the Cart-Pole Table 6.1 and Fig 6.6 grids: ``"mean"`` (λ on per-sample means,
        the toolkit's default), ``"sum"`` (λ on the unnormalised sums, the thesis') or ``"both"``
        (None, the default): both tables and figures, with the verdict of which agrees better
        in ``comparison.md``. Under ``"both"`` the regularizers without λ (None, WL1) run once
        and the ablation and the rows beyond the thesis run at "mean", so "both" adds about 3/4
        of the screen and the Fig 6.6 re-runs of the "sum" settings. The LQR part runs at "mean".

    Returns
    -------
    dict
        ``out`` (the directory), ``files`` (names written), ``summary`` (headline numbers per
        part, as in ``comparison.md``), ``wall_time_s`` (total and per part).

    Raises
    ------
    TypeError, ValueError
        Bad arguments; ``ImportError`` naming ``cvxlspi[dask]`` if dask is requested but missing.
    """
    check_reproduce_options(which, quick, out, n_jobs, backend, scheduler, seed, scale)
    seed = int(seed)
    final = Path(out)
    with _staged_dir(final) as staging:
        scales = ("mean",) if which == "lqr" else _scales(scale)
        info = _reproduce_into(staging, which, quick, n_jobs, backend, scheduler, seed, progress, scales)
    info["out"] = str(final)
    return info


def _reproduce_into(out: Path, which, quick, n_jobs, backend, scheduler, seed, progress, scales=("mean", "sum")) -> dict:
    from cvxlspi_reproduction.cartpole import CartPoleBudget, run_cartpole
    from cvxlspi_reproduction.lqr import LQRBudget, run_lqr

    t0 = time.perf_counter()
    run_info = {"which": which, "quick": bool(quick), "seed": seed, "n_jobs": int(n_jobs), "backend": backend,
                "scheduler": None if scheduler is None else str(scheduler), "scales": list(scales)}
    od = OutputDir(out, run_info=run_info)
    summary_path = od.path / "summary.json"
    summaries = {}
    if summary_path.exists():
        with contextlib.suppress(OSError, ValueError):
            saved = json.loads(summary_path.read_text(encoding="utf-8"))
            summaries = saved.get("data", saved).get("parts", {})  # write_json wraps the parts in "data"
    walls = {}
    with _scheduler(backend, scheduler, n_jobs if n_jobs > 0 else 2) as client:
        kw = dict(seed=seed, n_jobs=n_jobs, backend=backend, scheduler=client, progress=progress)
        if which in ("all", "lqr"):
            budget = LQRBudget.quick() if quick else LQRBudget.full()
            summaries["lqr"] = {"quick": bool(quick), "seed": seed, **run_lqr(od, budget, **kw)}
            walls["lqr"] = summaries["lqr"]["wall_time_s"]
        if which in ("all", "cartpole"):
            budget = CartPoleBudget.quick(scales) if quick else CartPoleBudget.full(scales)
            summaries["cartpole"] = {"quick": bool(quick), "seed": seed, **run_cartpole(od, budget, **kw)}
            walls["cartpole"] = summaries["cartpole"]["wall_time_s"]
    walls["total"] = round(time.perf_counter() - t0, 2)
    od.stage("reproduce", wall_time_s=walls)
    write_comparison(od, summaries)
    od.write_json("summary.json", {"parts": summaries}, "Headline numbers of each part (input of comparison.md)",
                  "reproduce")
    od.write_manifest()
    return {"out": str(od.path), "files": sorted(od.files) + ["manifest.json"], "summary": jsonable(summaries),
            "wall_time_s": walls}


# ----------------------------------------------------------------------------------------- comparison
def _fmt(x, digits=4):
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}g}" if math.isfinite(x) else str(x)
    return str(x)


def _lqr_comparison(s: dict) -> str:
    ex = s.get("exact", {})
    lspi, brpi, ds = ex.get("LSPI", {}), ex.get("BRPI", {}), ex.get("BRPI-DS", {})
    per = lspi.get("per_iter_mean", [])
    sp = s.get("sparsity", {})
    rows = [
        {"quantity": "optimal gain L* (a = −L s)", "thesis": "0.535", "ours": f"{s['K_star']:.10f} (oracle, DARE)",
         "agreement / why not": "agrees (docs/errata.md item 23)"},
        {"quantity": "LSPI, exact basis: gain after iterations 1, 2, 3 (mean)", "thesis": "converges in two iterations (Fig 6.1)",
         "ours": ", ".join(f"{g:.4f}" for g in per[:3]) + f"; final {_fmt(lspi.get('final_mean'))} ± {_fmt(lspi.get('final_sd'), 2)} "
                 f"over {lspi.get('n')} data sets",
         "agreement / why not": "roughly: after 2 iterations L is still ~3% high, within 1e-3 after "
                                f"{_fmt(lspi.get('iters_to_1e-3'), 3)} on average (Newton-type PI from L0 = 0: 0.750, "
                                "0.551, 0.535; docs/errata.md item 24)"},
        {"quantity": "BRPI, exact basis: final gain", "thesis": "(not stated; Fig 6.1 shows the same convergence)",
         "ours": f"{_fmt(brpi.get('final_mean'))} ± {_fmt(brpi.get('final_sd'), 2)}",
         "agreement / why not": "BRPI is biased under noise: population limit 0.5471, +2.2% (docs/errata.md items 5, 24); the "
                                f"double-sampled BRM gives {_fmt(ds.get('final_mean'))}"},
        {"quantity": "state / action range of one data set", "thesis": "about [−6, 6] / [−3, 3] (Fig 6.2)",
         "ours": "[{:.2f}, {:.2f}] / [{:.2f}, {:.2f}]".format(*s["ranges"]["state"], *s["ranges"]["action"]),
         "agreement / why not": "agrees (random data)"},
        {"quantity": "best LSPI + RBF settings (by mean policy error)", "thesis": "L2-0.01-500; L1-0.01-500 (Fig 6.3)",
         "ours": "; ".join(f"{v.split(' ', 1)[1]}" for k, v in sorted(s.get("best_rbf", {}).items())),
         "agreement / why not": "selection criterion (we rank by the mean error over data sets, the thesis "
                                "apparently by the best), RBF width and the λ scale (per-sample mean) are not "
                                "given by the thesis"},
        {"quantity": "best BRPI + Laplace settings", "thesis": "None and WL1 good, L1 fluctuates (Fig 6.4)",
         "ours": "; ".join(f"{v.split(' ', 1)[1]}" for k, v in sorted(s.get("best_laplace", {}).items())),
         "agreement / why not": "see lqr_policy_error.md for every setting"},
        {"quantity": "BRPI, 401 Laplace, unregularized", "thesis": "cannot handle it (Fig 6.5)",
         "ours": f"mean policy error {_fmt(s.get('laplace401_error_mean'))}", "agreement / why not":
         "compare with the regularized rows of lqr_policy_error.md"},
        {"quantity": "zeros of w, WL1 BRPI, 901 Laplace (M = 30)", "thesis": "~555 of 901",
         "ours": f"{_fmt(sp.get('zeros_mean'))} of {sp.get('n_features')} (range {sp.get('zeros_min')}–{sp.get('zeros_max')}, "
                 f"{sp.get('n_datasets')} data sets)",
         "agreement / why not": "same order; the count depends on the data set, the zero threshold and on "
                                "whether PI converged (M = 30 is outside the thesis' M ∈ {5, 10, 20}, docs/errata.md item 17)"},
    ]
    return markdown_table(rows, ["quantity", "thesis", "ours", "agreement / why not"])


_CRIT = ("any", "first", "median")  # the completion criteria of cvxlspi_reproduction.cartpole.CRITERIA


def _fig66_deviation(by_scale_rows: list, crit: str) -> tuple[int, int]:
    """Σ |ours − thesis| completions over the thesis' Fig 6.6 settings (not re-run = 0), and how many were re-run."""
    fig = {r["setting"]: r for r in by_scale_rows}
    dev = rerun = 0
    for name, claim in THESIS["fig66"].items():
        r = fig.get(name)
        rerun += r is not None
        dev += abs((r[f"completed200_{crit}"] if r is not None else 0) - claim["completed"])
    return dev, rerun


def _scale_verdict(s: dict) -> str:
    """Which λ scale agrees better with the thesis, per completion criterion (a table and a sentence)."""
    t = s.get("table61", {}).get("by_scale", {})
    f = s.get("fig66", {}).get("by_scale", {})
    scales = [sc for sc in t if sc in f]
    if len(scales) < 2:
        return ""
    rows, wins = [], {sc: 0 for sc in scales}
    n_fig = len(THESIS["fig66"])
    for crit in _CRIT:
        row = {"criterion": crit}
        cells = {sc: t[sc]["agree"][crit] for sc in scales}
        devs = {sc: _fig66_deviation(f[sc], crit) for sc in scales}
        for sc in scales:
            row[f"Table 6.1 cells, {sc}"] = f"{cells[sc]}/{t[sc]['compared']}"
            row[f"Fig 6.6 Σ|Δ|, {sc}"] = f"{devs[sc][0]} ({devs[sc][1]}/{n_fig} re-run)"
        best_t = max(scales, key=lambda sc: cells[sc])
        best_f = min(scales, key=lambda sc: devs[sc][0])
        tie_t = len({cells[sc] for sc in scales}) == 1
        tie_f = len({devs[sc][0] for sc in scales}) == 1
        row["closer"] = f"Table 6.1: {'tie' if tie_t else best_t}; Fig 6.6: {'tie' if tie_f else best_f}"
        wins[best_t] += not tie_t
        wins[best_f] += not tie_f
        rows.append(row)
    lead = sorted(scales, key=lambda sc: -wins[sc])
    verdict = ("neither scale agrees better" if wins[lead[0]] == wins[lead[1]] else
               f"scale \"{lead[0]}\" agrees better ({wins[lead[0]]} of {2 * len(_CRIT)} comparisons against "
               f"{wins[lead[1]]})")
    return ("\n### Which λ scale agrees better with the thesis\n\n"
            "Table 6.1: cells whose mark equals the thesis' mark. Fig 6.6: Σ over the thesis' "
            f"{n_fig} settings of |our completions − the thesis'| out of 10 data sets (a setting not re-run, "
            "i.e. failing our screen, counts 0 completions; smaller is closer). Per completion criterion:\n\n"
            + markdown_table(rows) + f"\nVerdict: {verdict}.\n")


#: static text of comparison.md (issue #24 item 3): why the thesis' BRPI WL1-Laplace802 fails the screen. Its figures
#: come from runs made by hand with the protocol it states, not from the run that writes the file.
FIG66_WL1 = "\n".join([
    "### The thesis' weighted square-root LASSO (Fig 6.6)",
    "",
    ("The thesis reports its own method, BRPI with the SPICE-weighted square-root LASSO on "
     "`ActionBlocks(Laplace(M=20), 2)` (BRPI WL1-Laplace802), as 6/10 data sets completed with a median of 180 "
     "steps; our screen fails it (its Fig 6.6 row above). **The cause is the terminal handling.** This "
     "reproduction bootstraps through terminations (`terminal=\"bootstrap\"`, the Cart-Pole default of "
     "`CartPoleBudget`); with it the greedy policy pushes one way and the pole falls after 10–25 steps (median "
     "test episode) on every data set. With the standard Q(terminal) = 0 (`terminal=\"zero\"`: terminated rows of "
     "Φ′ are zero, LSPI's own default and the standard choice of docs/errata.md item 26) the same fits on the "
     "same data sets pass the screen (3/3) and complete 9/10 (by any test episode; 8 by the first, 9 by the "
     "median), median 219 steps (10/10 and 227 on data sets 13–22): the regime the thesis reports, with more "
     "completions than its 6. No other single factor the thesis leaves open or might have got wrong repairs the "
     "bootstrapped fit, by either success criterion (the 15° of its text, γ = 0.99, wider Laplace bounds, SPICE "
     "weights per action block, its ≈ 4100 samples, the λ scale, a higher iteration cap), except γ = 0.9 (which "
     "the thesis does not give either). The reading under which the method works is the reproduction's named "
     "configuration `fig66-wl1-terminal-zero` (`cvxlspi_reproduction.cartpole.READINGS`, built by "
     "`reading_config`); it is not run by `cvxlspi reproduce`, whose Cart-Pole runs keep "
     "`terminal=\"bootstrap\"`, so the rows above are unchanged; whether its default should become `zero` is left "
     "open (it would change every Table 6.1 cell; see the open-choice rows above)."),
    "",
    ("Runs (by hand, `cartpole_task`'s protocol: base seed 0, data set i = "
     "`collect(CartPoleBalance(max_episode_steps=200), n_episodes=200, seed=derive_seed(0, \"data:cartpole\", "
     "i))`, screen i = 0–2, Fig 6.6 data sets i = 3–12 unless a row says 13–22; `evaluation=\"brm\"`, "
     "`regularizer=\"wsqrt-lasso\"`, solver `cd`, `max_iter=10`, `select=\"last\"`; 10 greedy test episodes with "
     "limit 500, reset seeds `derive_seed(0, \"test:cartpole\", i) + k`; completed = the any / first / median "
     "test episode balances 200 steps; median steps = median over data sets of the median test episode; one "
     "factor changed at a time, on the same data sets and test starts; `cartpole_task` on the reproduction's "
     "configuration gives the same episodes):"),
    "",
    ("| factor | change from the reproduction | screen: data sets 0–2 completed (any) | completed: any / first "
     "/ median (of 10) | median steps | median episode at 500 |"),
    "|---|---|---|---|---|---|",
    ("| none: the reproduction | `terminal=\"bootstrap\"`, 12°, γ = 0.95, per-column SPICE weights, box "
     "1.1·max\\|s\\|, 200 episodes | 0/3 | 0 / 0 / 0 | 10.75 | 0/10 |"),
    "|  | the same, data sets 13–22 | — | 0 / 0 / 0 | 14 | 0/10 |",
    "| termination angle | 15° (data and test episodes) | 0/3 | 0 / 0 / 0 | 12 | 0/10 |",
    "| γ | 0.99 | 0/3 | 0 / 0 / 0 | 10.25 | 0/10 |",
    "| γ | 0.9 | 3/3 | 10 / 10 / 10 | 500 | 7/10 |",
    "|  | 0.9, data sets 13–22 | — | 10 / 8 / 10 | 500 | 9/10 |",
    "| Laplace bounds | box 1.5·max\\|s\\| | 0/3 | 0 / 0 / 0 | 10 | 0/10 |",
    ("| SPICE weights | per action block: λᵢ = ‖aᵢ‖/√n_b, n_b = rows of A that block b touches | 0/3 | 0 / 0 / "
     "0 | 11.75 | 0/10 |"),
    "| SPICE weights (not in the thesis) | × 0.5 | 0/3 | 0 / 0 / 0 | 10.5 | 0/10 |",
    "|  | × 0.2 | 0/3 | 0 / 0 / 0 | 10.75 | 0/10 |",
    "| sample count | 185 episodes (≈ 4180 transitions, the thesis' ≈ 4100) | 0/3 | 0 / 0 / 0 | 10.75 | 0/10 |",
    "| λ scale | `scale=\"sum\"` (same test episodes as \"mean\": WL1 is scale-free) | 0/3 | 0 / 0 / 0 | 10.75 | 0/10 |",
    "| iteration cap | `max_iter=20` | 0/3 | 0 / 0 / 0 | 10.75 | 0/10 |",
    "| basis size | Laplace202 (M = 10) | 0/3 | 1 / 1 / 1 | 10 | 1/10 |",
    "| **terminal handling** | **`terminal=\"zero\"`** | 3/3 | 9 / 8 / 9 | 218.8 | 0/10 |",
    "|  | `zero`, data sets 13–22 | — | 10 / 10 / 9 | 226.8 | 0/10 |",
    "| `zero` and one more | 15° | 3/3 | 10 / 6 / 6 | 207.8 | 0/10 |",
    "|  | γ = 0.99 | 3/3 | 10 / 8 / 9 | 500 | 7/10 |",
    "|  | γ = 0.99, data sets 13–22 | — | 10 / 6 / 10 | 500 | 10/10 |",
    "|  | γ = 0.9 | 3/3 | 10 / 10 / 10 | 272 | 0/10 |",
    "|  | per-block SPICE weights | 3/3 | 10 / 9 / 10 | 230 | 0/10 |",
    "|  | box 1.5·max\\|s\\| | 3/3 | 10 / 10 / 10 | 211 | 0/10 |",
    "|  | 185 episodes | 3/3 | 10 / 8 / 9 | 229 | 0/10 |",
    "|  | `scale=\"sum\"` (same test episodes as `zero`) | 3/3 | 9 / 8 / 9 | 218.8 | 0/10 |",
    "|  | `max_iter=20` | 3/3 | 10 / 10 / 10 | 263.8 | 0/10 |",
    "|  | Laplace202 (M = 10) | 3/3 | 10 / 10 / 10 | 234.8 | 0/10 |",
    "|  | SPICE weights × 0.5 | 2/3 | 8 / 1 / 3 | 193.8 | 0/10 |",
    "",
    ("`cvxlspi bench control` (`run_setting`: data seeds 90001–90010, test seeds 12345 + k, γ = 0.95, "
     "`max_iter=20`, LSPI's `terminal=\"zero\"`, `select=\"last\"`): `thesis-brpi-wl1` (M = 10) completes 8 / 7 / 5 "
     "of 10 by the thesis' 200 steps (median 195) but only 1/10 reaches 500 by its median episode, which is "
     "what the benchmark counts; with M = 20 (the thesis' 802 features) 10 / 10 / 10 at 200 (median 244.5), "
     "3/10 at 500; bootstrapped, 0 / 0 / 0 at both sizes (medians 10 and 12 steps)."),
    "",
    ("Why the episodes stop near 200 steps: the state is [θ, θ̇], so nothing stops the cart's drift. With "
     "`terminal=\"zero\"`, on data sets 3, 4 and 8 (5 test episodes each) every episode ended with the pole up "
     "(|θ| ≤ 2.4°) and the cart off the track (|x| = 2.40–2.43) after 189–264 steps. So at γ = 0.95 the "
     "500-step criterion fails the method (no `zero` row above at γ = 0.95 has a data set whose median episode "
     "reaches 500; the benchmark's 1/10 and 3/10) while the thesis' 200-step criterion passes it; γ = 0.99 with "
     "`zero` reaches 500 on 7/10 and 10/10 data sets (median episode), a choice the thesis does not state. Why "
     "bootstrapping breaks it: a terminated transition then takes its target from the post-failure state, from "
     "which no transition starts, so only extrapolation sets its value; on data set 3 the fitted WL1 Q gives "
     "those states a greedy value of 0.062, above the 0.002 of the upright states (|θ| < 3°), and the greedy "
     "policy pushes left on 87% of the batch's states. Unregularized BRPI bootstraps from the same states and "
     "still balances (BRPI None-Laplace802: 10 / 10 / 10, median 296.5, in our run on data sets 3–12; "
     "fig6_6.md), and smaller SPICE weights (× 0.5, × 0.2) do not repair WL1, so why the sparse fit is the one "
     "that breaks is not settled here."),
    "",
    ("The thesis' own figures cannot both be per-run statistics of its 10 runs: six runs at 200 steps or more "
     "force a median of at least 200, not 180, so it counts completions by another statistic than the one it "
     "plots (as our any-criterion counts any test episode). Its 180 sits at the low end of the drift-limited "
     "regime (per-data-set medians 192–241 on data sets 3–12 with `zero`). The 15° of its text is no "
     "explanation: alone it leaves the bootstrapped fit at 0/10, with `zero` it gives 10 / 6 / 6 and a median "
     "of 208, and the ≈ 4100 samples point to 12° (docs/errata.md item 25)."),
])
#: the Fig 6.6 setting :data:`FIG66_WL1` is about
_WL1_SETTING = "BRPI WL1-Laplace802"


def _cartpole_comparison(s: dict) -> str:
    t = s.get("table61", {})
    by_scale = t.get("by_scale") or {"mean": {"agree": dict.fromkeys(_CRIT, t.get("agree")),
                                              "compared": t.get("compared")}}
    smp = s.get("samples") or {}
    ours_samples = (f"{_fmt(smp.get('mean'))} per data set (mean over {smp.get('n_datasets')} data sets, range "
                    f"{smp.get('min')}–{smp.get('max')})" if smp else _fmt(s.get("samples_mean")))
    rows = [
        {"quantity": "samples from 200 random episodes", "thesis": "about 4100", "ours": ours_samples,
         "agreement / why not": "12° termination gives ≈4430 (15° ≈4920): the thesis' 15° is probably a typo "
         "(docs/errata.md item 25)"},
    ]
    for sc, v in by_scale.items():
        who = "the thesis' scale, λ on the unnormalised sums" if sc == "sum" else "λ on per-sample means, ours"
        rows.append({"quantity": f"Table 6.1 marks, scale \"{sc}\" ({who})", "thesis": "see table6_1.md",
                     "ours": ", ".join(f"{c} {v['agree'][c]}/{v['compared']}" for c in _CRIT) + " cells agree",
                     "agreement / why not": "criterion: any / first / median test episode ≥ 200 steps; γ, terminal "
                     "handling and the test protocol are not given (docs/errata.md item 26); PI often chatters "
                     "(cycles/non-convergence are reported per run)"})
    figs = s.get("fig66", {}).get("by_scale") or {"mean": s.get("fig66", {}).get("settings", [])}
    for name, claim in THESIS["fig66"].items():
        parts = []
        for sc, srows in figs.items():
            r = next((x for x in srows if x["setting"] == name), None)
            parts.append(f"{sc}: " + ("not re-run (failed the screen)" if r is None else
                                      "/".join(str(r.get(f"completed200_{c}")) for c in _CRIT)
                                      + f" of {r['datasets']}, median {r['median_of_medians']:.0f}"))
        rows.append({"quantity": f"Fig 6.6: {name}", "thesis": f"{claim['completed']}/10 completed"
                     + (f", median {claim['median']}" if "median" in claim else ""), "ours": "; ".join(parts),
                     "agreement / why not": "completed by any / first / median test episode ≥ 200 steps; random "
                     "data sets and test starts" + ("; fails by terminal='bootstrap': see \"The thesis' weighted "
                                                    "square-root LASSO\" below" if name == _WL1_SETTING else "")})
    for r in s.get("beyond", {}).get("rows", []):
        rows.append({"quantity": f"beyond the thesis: {r['row']}, {r['setting']}", "thesis": "—",
                     "ours": ("/".join(str(r[f"completed200_{c}"]) for c in _CRIT) + f" of {r['datasets']} "
                              f"completed; median episode 500 on {r['median500']}/{r['datasets']}; "
                              f"{100 * r['episodes500_share']:.0f}% of episodes reach 500; median "
                              f"{r['median_of_medians']:.0f}"),
                     "agreement / why not": f"{r['what']} ({r['options']}); Fig 6.6 data sets, cartpole_beyond.md"})
    for a in s.get("ablation", {}).get("totals", []):
        rows.append({"quantity": f"open choice: γ = {a['gamma']}, terminal = {a['terminal']}", "thesis": "not given",
                     "ours": f"{a['success200']}/{a['runs']} runs succeed (200), {a['success500']} reach 500; "
                             f"median {a['median_steps']:.0f} steps", "agreement / why not": "cartpole_ablation.md"})
    return (markdown_table(rows, ["quantity", "thesis", "ours", "agreement / why not"]) + _scale_verdict(s)
            + "\n" + FIG66_WL1 + "\n")


def write_comparison(od: OutputDir, summaries: dict) -> Path:
    """Write ``comparison.md``: the thesis' published numbers next to ours, with the reasons they differ."""
    parts = ["# Thesis chapter 6 vs this reproduction\n",
             "Our runs use the corrected math (docs/errata.md). Where a number differs, the last column says why "
             "(or which unstated choice it depends on).\n"]
    for name, title, fn in (("lqr", "§6.1 discounted LQR (1-D)", _lqr_comparison),
                            ("cartpole", "§6.2 Cart-Pole", _cartpole_comparison)):
        if name in summaries:
            s = summaries[name]
            budget = "quick (reduced budgets)" if s.get("quick") else "full budgets"
            parts.append(f"\n## {title} — {budget}, seed {s.get('seed')}, {s.get('wall_time_s')} s\n\n")
            parts.append(fn(s))
            if s.get("failures"):
                parts.append(f"\n{len(s['failures'])} runs raised errors (listed in manifest.json).\n")
    return od.write_markdown("comparison.md", "".join(parts), "Thesis numbers next to ours", "reproduce")


# ----------------------------------------------------------------------------------------- one run
def _parse_basis(spec: str, env: str) -> tuple[str, int]:
    if not isinstance(spec, str):
        raise TypeError(f"basis must be a str such as 'quadratic', 'rbf:100' or 'laplace:10', got {type(spec).__name__}")
    name, _, num = spec.partition(":")
    name = name.strip().lower()
    if name == "quadratic" and not num:
        return name, 0
    if name not in ("rbf", "laplace") or not num.strip().isdigit():
        raise ValueError(f"basis must be 'quadratic', 'rbf:<centers>' or 'laplace:<M>', got {spec!r}")
    return name, int(num)


def _config_from_options(opts: dict):
    opts = dict(opts)
    env = opts.pop("env", "lqr")
    seed = opts.pop("seed", 0)
    basis = opts.pop("basis", "quadratic")
    fields = {k: v for k, v in opts.items() if v is not None}
    fields.pop("quiet", None)
    if fields.get("solver") is None:
        fields["solver"] = "auto"
    cls = {"lqr": LQRConfig, "cartpole": CartPoleConfig}.get(env)
    if cls is not None:
        known = {f.name for f in dataclasses.fields(cls)} | {"terminal"}
        unknown = sorted(set(fields) - known)
        if unknown:
            raise ValueError(f"unknown option(s) {unknown} for env={env!r}; expected some of {sorted(known)}")
    if env == "lqr":
        name, n = _parse_basis(basis, env)
        fields.pop("terminal", None)  # the LQR never terminates
        return LQRConfig(basis=name, size=n, **fields), seed
    if env == "cartpole":
        name, n = _parse_basis(basis, env)
        if name == "quadratic":
            raise ValueError("basis 'quadratic' is for the LQR; use 'rbf:<centers>' or 'laplace:<M>' for cartpole")
        size = 2 * n if name == "rbf" else 2 * (n * n + 1)  # features: 2 action blocks
        return CartPoleConfig(basis=name, size=size, **fields), seed
    raise ValueError(f"env must be 'lqr' or 'cartpole' (the thesis' experiments), got {env!r}")


def check_save_path(save, name: str = "save") -> Path:
    """Check, before any work, that ``save`` can be written (:func:`cvxlspi.fitting.check_output_path`)."""
    from cvxlspi.fitting import check_output_path

    return check_output_path(save, name)


#: samples per random Cart-Pole episode, an upper estimate (4583 in 200 episodes are measured)
_CARTPOLE_STEPS_PER_EPISODE = 25


def _check_config_size(config) -> None:
    if config.env == "lqr":
        n = config.n_samples
    else:
        n = config.n_episodes * _CARTPOLE_STEPS_PER_EPISODE
    check_fit_size(n, config.n_features, f"basis {config.basis_label!r}")


def run_one(config, save=None, seed: int | None = None, index: int = 0) -> dict:
    """Fit one configuration on one data set and summarise it (``cvxlspi run``).

    Parameters
    ----------
    config : LQRConfig or CartPoleConfig or dict
        A configuration, or the ``cvxlspi run`` options: ``env`` ("lqr" | "cartpole"),
        ``evaluation``, ``basis`` ("quadratic", "rbf:<centers>", "laplace:<M>"; for Cart-Pole the
        number is per action block), ``regularizer``, ``lam``, ``solver`` (None: closed form for
        none/ridge, "cd" otherwise), ``gamma`` (None: 0.99 LQR / 0.95 Cart-Pole), ``terminal``,
        ``max_iter``, ``seed``.
    save : str or Path, optional
        Write ``{"summary": ..., "model": LSPI.to_dict()}`` (weights, basis, history) as JSON.
    seed : int, optional
        Base seed (overrides ``config["seed"]``; default 0). Data set ``index`` of that seed is
        the one ``reproduce`` uses.
    index : int, default 0
        Data set index.

    Returns
    -------
    dict
        JSON-able: ``config``, ``label``, ``n_iter``, ``converged``, ``cycle``, solver statuses,
        for the LQR ``gain``, ``cost_gap``, ``policy_error``; for Cart-Pole ``steps`` of the test
        episodes, ``success200``/``success500``; and ``time`` (data / fit / test and the fit's split
        into features / solve / greedy).
    """
    from cvxlspi_reproduction.cartpole import cartpole_fit
    from cvxlspi_reproduction.lqr import lqr_fit

    if isinstance(config, dict):
        config, opt_seed = _config_from_options(config)
    elif isinstance(config, (LQRConfig, CartPoleConfig)):
        opt_seed = 0
    else:
        raise TypeError(f"config must be an LQRConfig, a CartPoleConfig or a dict of options, got {type(config).__name__}")
    seed = _check_int(opt_seed if seed is None else seed, "seed", 0)
    index = _check_int(index, "index", 0)
    if save is not None:  # fail now, not after the whole fit
        check_save_path(save)
    _check_config_size(config)
    fit = lqr_fit if config.env == "lqr" else cartpole_fit
    t0 = time.perf_counter()
    summary, model = fit(config, index, TaskSeeds(seed, config.key, index))
    summary = dict(summary)
    if config.env == "lqr":
        summary.pop("actions", None)
    summary = {"config": config_to_dict(config), "seed": seed, **summary,
               "wall_time_s": round(time.perf_counter() - t0, 3)}
    summary = jsonable(summary)
    if save is not None:
        payload = {"summary": summary}
        try:
            payload["model"] = jsonable(model.to_dict())
        except (AttributeError, TypeError) as exc:  # pragma: no cover - depends on the estimator
            payload["model_error"] = str(exc)
        from cvxlspi.fitting import atomic_path

        with atomic_path(save) as tmp:
            tmp.write_text(json.dumps(payload, indent=1), encoding="utf-8")
        summary["saved"] = str(save)
    return summary
