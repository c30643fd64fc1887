"""Render the benchmark JSON files (``docs/bench_*.json``) as Markdown pages.

Called from ``docs/conf.py`` at every build, so that each figure lives in one place, the JSON
written by ``cvxlspi bench ...``; the generated pages (``docs/results/``) are not committed.
Run it by hand to look at the Markdown: ``python docs/_scripts/bench_pages.py``.

Each page opens with the run's targets next to its figures and whether each is reached
(:func:`target_rows`): the ``targets`` / ``figures`` pair of a JSON (``bench solvers``) and
every ``target_<what>`` field of a nested record beside the figure it bounds (``bench pi``).
A target is an upper bound unless its name ends in ``_min`` (a lower bound on the least of
the figures); a True/False figure is a check, reached when True.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

DOCS = Path(__file__).resolve().parents[1]

PAGES = {
    "bench_solvers": ("Solvers: the last run", "cvxlspi bench solvers --out bench_solvers.json"),
    "bench_pi": ("Policy iteration: the last run", "cvxlspi bench pi --out bench_pi.json"),
    "bench_control": ("Cart-Pole control: the last run", "cvxlspi bench control --out bench_control.json"),
    "bench_tasks": ("Standard tasks: the last run", "cvxlspi bench tasks --out bench_tasks.json"),
    "bench_control_tie_choice": ("Cart-Pole control: tie-rule variants on the choice seeds",
                                 "cvxlspi bench control --n-datasets 20 --data-seed 92001 --settings defaults,"
                                 "tie-defaults,tie-argmax,tie-larger-lam,tie-larger-lam-best-iter,tie-joint-argmax,"
                                 "tie-joint --out bench_control_tie_choice.json"),
    "bench_control_tie_heldout": ("Cart-Pole control: the chosen tie-rule variant on held-out seeds",
                                  "cvxlspi bench control --n-datasets 30 --data-seed 98001 --settings defaults,tie-joint "
                                  "--out bench_control_tie_heldout.json"),
    "bench_control_joint_choice": ("Cart-Pole control: select='joint' on the choice seeds",
                                   "cvxlspi bench control --n-datasets 20 --data-seed 92001 --settings defaults-joint "
                                   "--role 'choice: ...' --out bench_control_joint_choice.json"),
    "bench_control_joint_heldout": ("Cart-Pole control: select='joint' on a second held-out set",
                                    "cvxlspi bench control --n-datasets 30 --data-seed 99001 --settings "
                                    "defaults,defaults-joint --role 'held-out: ...' --out bench_control_joint_heldout.json"),
}
TRANSPOSE_AT = 12  # tables with more columns than this are printed one row per field
MAX_INLINE = 12  # lists of numbers up to this length are printed inline


def _scalar(value) -> bool:
    return value is None or isinstance(value, (str, int, float, bool))


def _number_list(value) -> bool:
    return isinstance(value, list) and all(_scalar(v) and not isinstance(v, str) for v in value)


def _consecutive(value: list) -> bool:
    return all(type(v) is int for v in value) and all(b == a + 1 for a, b in zip(value, value[1:]))


def fmt(value) -> str:
    """One table cell: numbers to 4 significant digits, lists inline, Markdown escaped."""
    if isinstance(value, bool) or value is None:
        text = str(value)
    elif isinstance(value, int):
        text = str(value)
    elif isinstance(value, float):
        if math.isnan(value) or math.isinf(value):
            text = str(value)
        elif value == int(value) and abs(value) < 1e15:
            text = str(int(value))
        else:
            text = f"{value:.4g}"
    elif _number_list(value):
        if len(value) <= MAX_INLINE:
            text = " ".join(fmt(v) for v in value)
        elif _consecutive(value):  # seeds: the range, not a count
            text = f"{value[0]}–{value[-1]}"
        else:
            text = f"({len(value)} values)"
    elif isinstance(value, list):
        text = f"({len(value)} items)"
    elif isinstance(value, dict):
        text = ", ".join(f"{k}: {fmt(v)}" for k, v in value.items())
    else:
        text = str(value)
    return text.replace("|", "\\|").replace("*", "\\*").replace("\n", " ")


def _flatten(record: dict, prefix: str = "") -> dict:
    flat = {}
    for key, value in record.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return lines + [""]


def _label(record: dict, index: int) -> str:
    for value in record.values():
        if isinstance(value, str):
            return value
    return f"#{index + 1}"


def render_records(records: list[dict], level: int) -> list[str]:
    """A list of records as one table; fields holding lists of records as sub-tables."""
    flat = [_flatten(r) for r in records]
    columns = []
    for r in flat:
        for key, value in r.items():
            if key not in columns and not (isinstance(value, list) and value and isinstance(value[0], dict)):
                columns.append(key)
    if len(columns) > TRANSPOSE_AT and len(records) <= 8:
        labels = [_label(r, i) for i, r in enumerate(records)]
        out = _table(["field", *labels], [[f"`{c}`", *(fmt(r.get(c, "")) for r in flat)] for c in columns])
    else:
        out = _table([f"`{c}`" for c in columns], [[fmt(r.get(c, "")) for c in columns] for r in flat])
    for i, r in enumerate(records):
        for key, value in r.items():
            if isinstance(value, list) and value and isinstance(value[0], dict):
                out += [f"{'#' * min(level + 1, 6)} {_label(r, i)}: `{key}`", ""]
                out += render_records(value, level + 1)
    return out


def render(obj: dict, level: int = 2) -> list[str]:
    """A JSON object: its scalar fields as a field/value table, then one section per nested part."""
    out = []
    scalars = [(k, v) for k, v in obj.items() if _scalar(v) or _number_list(v)]
    if scalars:
        out += _table(["field", "value"], [[f"`{k}`", fmt(v)] for k, v in scalars])
    for key, value in obj.items():
        if isinstance(value, dict):
            out += [f"{'#' * level} `{key}`", ""] + render(value, min(level + 1, 6))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            out += [f"{'#' * level} `{key}`", ""] + render_records(value, level)
    return out


def render_tasks(data: dict) -> list[str]:
    """bench_tasks.json: one section per task, its protocol and its results."""
    out = render({k: v for k, v in data.items() if k != "tasks"})
    rows = [{"task": t["task"], **r} for t in data["tasks"] for r in t["results"]]
    out += ["## Summary", ""] + render_records(rows, 2)
    for task in data["tasks"]:
        out += [f"## {task['task']}", ""]
        out += render({k: v for k, v in task.items() if k not in ("task", "protocol", "results")}, 3)
        out += ["### protocol", ""] + render(task["protocol"], 4)
        out += ["### results", ""] + render_records(task["results"], 3)
    return out


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _target_row(name: str, target, figure) -> list[str]:
    """``[figure name, target, this run, reached]``: the bound's direction from the name (see the module)."""
    lower = name.split(".")[-1].endswith("_min")
    if _number(target):
        bound = f"{'≥' if lower else '≤'} {fmt(target)}"
    else:
        bound = "" if target is None else fmt(target)
    if figure is None:
        reached = "not measured"
    elif isinstance(figure, bool):
        bound, reached = bound or "True", "yes" if figure else "no"
    elif _number(figure) and _number(target) and not math.isnan(figure):
        reached = "yes" if (figure >= target if lower else figure <= target) else "no"
    else:
        reached = ""
    return [f"`{name}`", bound, fmt(figure), reached]


def _figure_for(record: dict, target_key: str) -> str | None:
    """The field that ``target_<what>`` bounds: the shortest numeric sibling named with every word of <what>."""
    words = set(target_key[len("target_"):].split("_"))
    candidates = [k for k, v in record.items() if not k.startswith("target_") and (_number(v) or v is None)
                  and words <= set(k.split("_"))]
    return min(candidates, key=len) if candidates else None


def _nested_targets(obj, path: str) -> list[list[str]]:
    rows = []
    if isinstance(obj, dict):
        for key, value in obj.items():
            if key.startswith("target_") and _number(value) and (figure := _figure_for(obj, key)) is not None:
                rows.append(_target_row(f"{path}{figure}", value, obj[figure]))
        for key, value in obj.items():
            if isinstance(value, (dict, list)) and not (path == "" and key in ("targets", "figures")):
                rows += _nested_targets(value, f"{path}{key}.")
    elif isinstance(obj, list) and all(isinstance(v, dict) for v in obj):
        for i, record in enumerate(obj):
            rows += _nested_targets(record, f"{path}{_label(record, i)}.")
    return rows


def target_rows(data: dict) -> list[list[str]]:
    """Every target of a benchmark's JSON with this run's figure and whether it is reached."""
    rows = []
    targets, figures = data.get("targets"), data.get("figures")
    if isinstance(targets, dict) and isinstance(figures, dict):
        rows += [_target_row(k, targets.get(k), v) for k, v in figures.items()]
        rows += [_target_row(k, v, None) for k, v in targets.items() if k not in figures]
    return rows + _nested_targets(data, "")


def render_targets(data: dict) -> list[str]:
    """The table of :func:`target_rows` (nothing when the JSON states no target)."""
    rows = target_rows(data)
    if not rows:
        return []
    note = ("A target is an upper bound unless its name ends in `_min` (a lower bound); "
            "a True/False figure is a check, reached when True.")
    return ["## Targets and this run's figures", "", note, ""] + _table(["figure", "target", "this run", "reached"],
                                                                       rows)


def page(name: str, data: dict) -> str:
    title, command = PAGES.get(name, (name, f"cvxlspi bench ... --out {name}.json"))
    lines = [
        f"# {title}",
        "",
        f"Generated at build time from `docs/{name}.json`, written by `{command}`; "
        "to update this page, rerun the benchmark and replace the JSON. "
        "What it measures, its protocol and its targets are explained on the [Benchmarks](../benchmarks.md) page.",
        "",
    ]
    lines += render_targets(data)
    lines += render_tasks(data) if name == "bench_tasks" else render(data)
    return "\n".join(lines).rstrip() + "\n"


def main(out_dir: Path | None = None) -> list[Path]:
    """Write one page per ``docs/bench_*.json`` into ``docs/results/``; returns the paths."""
    out_dir = Path(out_dir or DOCS / "results")
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path in sorted(DOCS.glob("bench_*.json")):
        text = page(path.stem, json.loads(path.read_text(encoding="utf-8")))
        target = out_dir / f"{path.stem}.md"
        if not target.exists() or target.read_text(encoding="utf-8") != text:  # unchanged pages keep their mtime
            target.write_text(text, encoding="utf-8")
        written.append(target)
    return written


if __name__ == "__main__":
    for p in main():
        print(p)
