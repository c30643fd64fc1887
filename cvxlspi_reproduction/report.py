r"""Writers of the reproduction's outputs: CSV and Markdown tables, PNG figures, the manifest.

Every file written through an :class:`OutputDir` is recorded in ``manifest.json`` with what it
shows, the configurations and seeds behind it, the package versions and the wall time of the
stage that produced it. PNG figures also carry that record in their text metadata
(``Description``), Markdown tables in a footer, so a file copied out of the directory still says
where it came from. Figures use plain matplotlib on the non-interactive Agg backend.

The thesis' published numbers (chapter 6) live in :data:`THESIS`; :func:`write_comparison`
puts ours next to them in ``comparison.md``.
"""

from __future__ import annotations

import csv
import datetime as _dt
import importlib.metadata
import json
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cvxlspi.io import jsonable
from collections.abc import Sequence

__all__ = [
    "THESIS",
    "OutputDir",
    "package_versions",
    "markdown_table",
    "jsonable",
    "figure",
]

#: Numbers and claims of thesis chapter 6 that ``comparison.md`` checks (docs/errata.md items 17, 23–25).
THESIS: dict[str, Any] = {
    "lqr_optimal_gain": 0.535,
    "lqr_exact_basis_iterations": 2,  # "the estimated L will converge to the optimal L in just two iterations"
    "lqr_wsqrt_901_zeros": 555,  # of 901 (M = 30, docs/errata.md item 17)
    "lqr_best_rbf": {"ridge": "L2-0.01-500", "sqrt-lasso": "L1-0.01-500"},
    # Table 6.1 (docs/errata.md item 17: the header's 801 read as 802). True = ✓, False = X, None = "—" (not run)
    "table61": {
        "LSPI": {
            "None": [False, False, False, True, True],
            "WL1": [None, None, None, None, None],
            "L1-0.001": [False] * 5,
            "L1-0.01": [False, False, False, True, False],
            "L1-0.1": [False] * 5,
            "L2-0.001": [False] * 5,
            "L2-0.01": [False] * 5,
            "L2-0.1": [True, True, True, False, False],
        },
        "BRPI": {
            "None": [False] * 5,
            "WL1": [False, False, False, True, True],
            "L1-0.001": [False] * 5,
            "L1-0.01": [False, False, False, True, True],
            "L1-0.1": [False, False, False, True, True],
            "L2-0.001": [False] * 5,
            "L2-0.01": [False, False, False, True, False],
            "L2-0.1": [False, False, False, True, False],
        },
    },
    "table61_columns": ["RBF200", "RBF400", "RBF800", "Laplace202", "Laplace802"],
    # Fig 6.6 text: completions out of 10 data sets (and one median)
    "fig66": {
        "BRPI L1-0.01-Laplace802": {"completed": 8},
        "BRPI L2-0.01-Laplace202": {"completed": 8},
        "BRPI WL1-Laplace802": {"completed": 6, "median": 180},
        "LSPI None-Laplace802": {"completed": 7},
    },
    "cartpole_samples": 4100,  # "about 4100 samples" from 200 random episodes
}

_PACKAGES = ("cvxlspi", "numpy", "scipy", "cvxpy", "clarabel", "osqp", "numba", "control", "gymnasium",
             "matplotlib", "joblib", "tqdm", "dask", "distributed")


def package_versions() -> dict[str, str]:
    """Installed versions of the packages the results depend on (plus Python and the platform)."""
    out = {"python": sys.version.split()[0], "platform": platform.platform()}
    for name in _PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "inf" if v > 0 else "nan"
        if v == 0:
            return "0"
        return f"{v:.4g}" if 1e-3 <= abs(v) < 1e5 else f"{v:.3e}"
    return str(v)


def markdown_table(rows: Sequence[dict], columns: Sequence[str] | None = None) -> str:
    """A GitHub Markdown table from a list of dicts (numbers to 4 significant digits)."""
    rows = list(rows)
    if columns is None:
        columns = list(dict.fromkeys(k for r in rows for k in r))
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)).replace("|", "\\|") for c in columns) + " |")
    return "\n".join(lines) + "\n"


def figure(*args, **kwargs):
    """``matplotlib.pyplot.subplots`` on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt.subplots(*args, **kwargs)


@dataclass
class OutputDir:
    """An output directory whose files are all recorded in ``manifest.json``.

    Parameters
    ----------
    path : str or Path
        Created if missing.
    run_info : dict
        What the whole run was (``which``, ``quick``, base ``seed``, ``n_jobs``, backend, ...);
        stored at the top of the manifest together with :func:`package_versions`.
    """

    path: Path
    run_info: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)
    stages: dict = field(default_factory=dict)

    def __post_init__(self):
        self.path = Path(self.path)
        self.path.mkdir(parents=True, exist_ok=True)
        self._t0 = time.perf_counter()
        self.started = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
        self.versions = package_versions()
        manifest = self.path / "manifest.json"
        if manifest.exists():  # keep the records of a previous partial run (e.g. `reproduce lqr` then `cartpole`)
            try:
                old = json.loads(manifest.read_text(encoding="utf-8"))
                self.files.update(old.get("files", {}))
                self.stages.update(old.get("stages", {}))
            except (OSError, ValueError):
                pass

    # -- bookkeeping
    def _record(self, name: str, description: str, stage: str, meta: dict | None) -> dict:
        rec = {
            "description": description,
            "stage": stage,
            "written": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "run": self.run_info,
            "stage_info": jsonable(self.stages.get(stage, {})),
        }
        if meta:
            rec.update(jsonable(meta))
        self.files[name] = rec
        return rec

    def stage(self, name: str, **info) -> None:
        """Record (or update) what a stage ran: configs, seeds, wall time, task timings."""
        self.stages.setdefault(name, {}).update(jsonable(info))

    # -- writers
    def write_csv(self, name: str, rows: Sequence[dict], description: str, stage: str, columns=None, meta=None) -> Path:
        rows = list(rows)
        if columns is None:
            columns = list(dict.fromkeys(k for r in rows for k in r))
        p = self.path / name
        with p.open("w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({c: jsonable(r.get(c)) for c in columns})
        self._record(name, description, stage, meta)
        return p

    def write_markdown(self, name: str, text: str, description: str, stage: str, meta=None) -> Path:
        rec = self._record(name, description, stage, meta)
        footer = (
            "\n\n---\n"
            f"*{description}.* Written {rec['written']} by cvxlspi {self.versions.get('cvxlspi')}; "
            f"run: `{json.dumps(self.run_info, sort_keys=True)}`; "
            f"stage `{stage}` wall time {self.stages.get(stage, {}).get('wall_time_s', 'n/a')} s. "
            "Configurations, seeds and package versions: `manifest.json`.\n"
        )
        p = self.path / name
        p.write_text(text.rstrip() + footer, encoding="utf-8")
        return p

    def write_json(self, name: str, obj, description: str, stage: str, meta=None) -> Path:
        p = self.path / name
        self._record(name, description, stage, meta)
        payload = {"run": self.run_info, "versions": self.versions, "stage": self.stages.get(stage, {}), "data": obj}
        p.write_text(json.dumps(jsonable(payload), indent=1), encoding="utf-8")
        return p

    def save_figure(self, name: str, fig, description: str, stage: str, meta=None) -> Path:
        import matplotlib.pyplot as plt

        rec = self._record(name, description, stage, meta)
        info = {"description": description, "run": self.run_info, "versions": self.versions,
                "stage": rec["stage_info"]}
        p = self.path / name
        fig.savefig(p, dpi=110, bbox_inches="tight",
                    metadata={"Title": name, "Description": json.dumps(jsonable(info))[:60000],
                              "Software": f"cvxlspi {self.versions.get('cvxlspi')}"})
        plt.close(fig)
        return p

    def write_manifest(self) -> Path:
        p = self.path / "manifest.json"
        for rec in self.files.values():  # final stage records (wall times are known only now)
            if rec.get("stage") in self.stages:
                rec["stage_info"] = jsonable(self.stages[rec["stage"]])
        manifest = {
            "run": self.run_info,
            "started": self.started,
            "finished": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "wall_time_s": round(time.perf_counter() - self._t0, 3),
            "versions": self.versions,
            "stages": self.stages,
            "files": self.files,
        }
        p.write_text(json.dumps(jsonable(manifest), indent=1), encoding="utf-8")
        return p
