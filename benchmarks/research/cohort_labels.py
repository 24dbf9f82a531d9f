"""Reachability labels in cohort reports: reachable and unreachable patients apart.

A labels file is JSON lines, one row per patient and target with at least "patient" (a sim
patient name) and "reachable" (true when a global search found a set in the target set:
`python -m benchmarks.reach_labels`, docs/research/tuning.md "Reachability labels"), and "target":
"time" (the sessions' peak and timing target set; the default when absent) or "harmonic"
(the whole-cycle band, RMS z <= 1). `python -m app cohort --labels FILE` then reports each
arm's summary over the reachable patients, over the unreachable ones, and names the patients
the file does not label (counted in neither), by the labels of the run's own state kind:
the harmonic state's success rule is the band, so its split uses the harmonic rows.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.errors import InvalidInputError

GROUPS = ("reachable", "unreachable")


class LabelsError(InvalidInputError, ValueError):
    """A labels file that cannot be read; the message names the line and the fix."""


def load_labels(path: Path, target: str | None = None) -> dict[str, bool]:
    """{patient: reachable} of a labels file (a later row of the same patient wins); with
    target, only the rows of that target ("time" for a row without one)."""
    out: dict[str, bool] = {}
    try:
        text = path.read_text()
    except OSError as e:
        raise LabelsError(f"labels {path}: {e.strerror}; give an existing labels file") from e
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError as e:
            raise LabelsError(f"{path}:{n}: not JSON ({e}); one JSON object per line") from e
        if not isinstance(row, dict) or not isinstance(row.get("reachable"), bool):
            raise LabelsError(f"{path}:{n}: a label row needs patient and reachable (true/false)")
        if not isinstance(row.get("patient"), str):
            raise LabelsError(f"{path}:{n}: a label row needs patient and reachable (true/false)")
        if target is None or row.get("target", "time") == target:
            out[row["patient"]] = row["reachable"]
    return out


def split_summaries(
    trials: dict[str, list[dict[str, Any]]],
    labels: dict[str, bool],
    summarise: Callable[[list[dict[str, Any]]], dict[str, Any]],
) -> dict[str, Any]:
    """Per arm, summarise() over the labelled-reachable and the labelled-unreachable trials;
    the patients of each group and the unlabelled ones."""
    names = list(dict.fromkeys(t["patient"] for ts in trials.values() for t in ts))
    groups = {
        "reachable": [p for p in names if labels.get(p) is True],
        "unreachable": [p for p in names if labels.get(p) is False],
    }
    return {
        "patients": groups,
        "unlabelled": [p for p in names if p not in labels],
        "summary": {
            arm: {g: summarise([t for t in ts if t["patient"] in groups[g]]) for g in GROUPS}
            for arm, ts in trials.items()
        },
    }
