"""Docs cite benchmark figures by reference, never by copied numbers that drift.

A `[bench:SECTION.KEY]` reference in docs/ or README.md must name a figure that
`make bench` wrote to benchmarks/results/latest.json, and that file must name no absolute path.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REF = re.compile(r"\[bench:([A-Za-z0-9_]+)\.([^\]\s]+)\]")


def _figures() -> dict[str, dict[str, object]]:
    doc = json.loads((ROOT / "benchmarks" / "results" / "latest.json").read_text())
    sections: dict[str, dict[str, object]] = doc["sections"]
    return sections


def test_every_bench_reference_names_a_recorded_figure() -> None:
    figures = _figures()
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    refs = [(d, m) for d in docs for m in REF.finditer(d.read_text())]
    assert refs, "the docs cite no benchmark figure"
    missing = [
        f"{d.relative_to(ROOT)}: {m.group(0)}"
        for d, m in refs
        if m.group(2) not in figures.get(m.group(1), {})
    ]
    assert not missing, f"references to figures that latest.json does not have: {missing}"


def test_recorded_figures_name_no_absolute_path() -> None:
    reports = ("cohort.json", "cohort.md", "cohort_harmonic.json", "cohort_harmonic.md")
    for name in ("latest.json", "latest.md", *reports):
        text = (ROOT / "benchmarks" / "results" / name).read_text()
        assert str(ROOT) not in text and "/work/" not in text and "/home/" not in text, name
