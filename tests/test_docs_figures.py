"""Figures live in one place: measured numbers are in ``docs/bench_*.json`` and their generated pages.

``docs/benchmarks.md`` states each benchmark's protocol, targets and explanations and links the
page that ``docs/_scripts/bench_pages.py`` renders from the JSON of the last run; a measured
figure typed into its prose goes stale at the next run. The rule checked here, outside fenced
code blocks: no number followed by a unit of time or memory or a ratio sign (``8.4 s``, ``3 ms``,
``691 MiB``, ``35×``, ``95 %``), no success count ``k/n``, no spread of decimals (``1.18–1.22``)
and no approximate value (``≈ 2``, ``~50``). Protocol numbers stay allowed: ``N = 10⁶``,
``200 episodes``, ``seeds 90001–90010``, ``500 steps``, sizes such as ``4400 × 802``.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
BENCHMARKS = DOCS / "benchmarks.md"

_NUMBER = r"(?<![\w.])\d+(?:[.,]\d+)?(?:[eE][-+]?\d+)?"
FIGURE_PATTERNS = {
    "time or memory": re.compile(_NUMBER + r"\s*(?:s|ms|µs|us|min|h|KiB|MiB|GiB|kB|MB|GB)(?![\w/])"),
    # 35× or 35x, not a size: 4400 × 802, 2 × (20² + 1), 201 × p
    "ratio": re.compile(_NUMBER + r"\s*(?:×|x\b)(?!\s*(?:[\d(]|[^\W\d]\b))"),
    "percentage": re.compile(_NUMBER + r"\s*%"),
    "success count": re.compile(r"(?<![\w./])\d+\s*/\s*\d+(?![\w./])"),
    "spread of decimals": re.compile(r"\d\.\d+\s*[–-]\s*\d+\.\d+"),
    "approximate value": re.compile(r"[≈~]\s*[-−]?\d"),
}


def prose(text: str) -> list[tuple[int, str]]:
    """The lines of a Markdown page outside fenced code blocks, numbered from 1."""
    out, fence = [], None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.lstrip()
        marker = re.match(r"(`{3,}|~{3,})", stripped)
        if fence is None and marker:
            fence = marker.group(1)
        elif fence is not None and stripped.startswith(fence):
            fence = None
        elif fence is None:
            out.append((number, line))
    return out


def measured_figures(text: str) -> list[str]:
    """``line N: kind: 'match'`` for every measured figure in the prose of ``text``."""
    found = []
    for number, line in prose(text):
        for kind, pattern in FIGURE_PATTERNS.items():
            found += [f"line {number}: {kind}: {m.group(0)!r}" for m in pattern.finditer(line)]
    return found


@pytest.mark.parametrize("text", [
    "the first solve took 8.35–8.67 s", "0.30 s", "3 ms", "691 MiB of memory", "2 GiB", "35–91× faster",
    "1088x faster", "12 × faster", "95 % of the episodes", "10/10 data sets", "balances 6/10", "median 1.18–1.22",
    "≈ 2–4 s", "~50 times slower",
])
def test_the_rule_finds_measured_figures(text):
    assert measured_figures(text), text


@pytest.mark.parametrize("text", [
    "N = 10⁶ transitions", "200 episodes", "seeds 90001–90010", "500 steps", "a 4400 × 802 system",
    "2 × (20² + 1) features", "the n × 201 × p array", "λ = 1e-6 per sample", "γ = 0.95", "M = 20", "Python 3.11",
    "[the last run](results/bench_pi.md)", "```\n8.35 s\n```", "20 test episodes", "the 10th percentile",
])
def test_the_rule_allows_protocol_numbers(text):
    assert not measured_figures(text), measured_figures(text)


def test_benchmarks_page_has_no_measured_figure():
    found = measured_figures(BENCHMARKS.read_text(encoding="utf-8"))
    assert not found, ("docs/benchmarks.md types measured figures; link the generated results page instead:\n"
                       + "\n".join(found))


def _bench_pages():
    spec = importlib.util.spec_from_file_location("bench_pages", DOCS / "_scripts" / "bench_pages.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_every_benchmark_json_has_a_generated_page_linked_from_benchmarks(tmp_path):
    stems = sorted(p.stem for p in DOCS.glob("bench_*.json"))
    assert {"bench_solvers", "bench_pi", "bench_control", "bench_tasks"} <= set(stems)
    written = {p.stem: p for p in _bench_pages().main(tmp_path)}
    assert sorted(written) == stems
    text = BENCHMARKS.read_text(encoding="utf-8")
    links = set(re.findall(r"\]\((?:\./)?results/(bench_\w+)\.md\)", text))
    toctree = re.search(r"```\{toctree\}(.*?)```", text, flags=re.S)
    assert toctree, "benchmarks.md has no toctree of the results pages"
    entries = toctree.group(1).splitlines()
    globbed = ":glob:" in entries and "results/*" in entries
    for stem in stems:
        assert written[stem].read_text(encoding="utf-8").startswith("# "), stem
        assert stem in links, f"benchmarks.md links no generated page for docs/{stem}.json (results/{stem}.md)"
        assert globbed or f"results/{stem}" in entries, f"results/{stem} is not in the toctree of benchmarks.md"


def test_targets_are_rendered_with_whether_they_are_reached():
    pages = _bench_pages()
    data = {"targets": {"a_s": 10.0, "b_over_c_min": 10.0, "c": 1.0},
            "figures": {"a_s": 12.0, "b_over_c_min": 30.0, "c": None, "all_ok": True},
            "part": {"ratio_x_over_y": 0.5, "target_ratio": 1.3, "peak_rss_mib_before": 1.0, "peak_rss_mib": 3000.0,
                     "target_peak_mib": 2048}}
    text = pages.page("bench_example", data)
    section = text.split("## Targets and this run's figures", 1)[1].split("\n## ", 1)[0]
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in section.splitlines() if line.startswith("| `")}
    assert len(rows) == 6
    assert rows["`a_s`"] == ["≤ 10", "12", "no"]
    assert rows["`b_over_c_min`"] == ["≥ 10", "30", "yes"]
    assert rows["`c`"][-1] == "not measured"
    assert rows["`all_ok`"][-1] == "yes"
    assert rows["`part.ratio_x_over_y`"] == ["≤ 1.3", "0.5", "yes"]
    assert rows["`part.peak_rss_mib`"] == ["≤ 2048", "3000", "no"]
