"""Symmetry with the sound side as the session's target (docs/dev/app.md "The clinician's
target"): the sound knee's per-phase extrema, measured on the session's recent cycles
(tuner.symmetry), become the target's offsets from normative, clipped to the clinical
limits, stored as an ordinary audited target revision (source "symmetry") whose reason
gives the measured values and every clipped field."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.errors import ConflictError
from app.storage import targets as stored_targets
from app.storage.store import Store
from plant.types import GaitCycle
from tuner.features import PHASES
from tuner.normative import load_curve, target_time_features
from tuner.symmetry import (
    SymmetryError,
    SymmetryTarget,
    sound_cycles,
    stance_fractions,
    symmetry_target,
)

NO_SOUND_SIDE_FIX = (
    "walk a sim patient whose sound side is transfemoral (preset 'transfemoral_sound'), or "
    "set the target by hand"
)


@dataclass(frozen=True)
class Measurement:
    """A symmetry target and the stances it was measured with (median fractions of each
    foot's cycle, NaN when no complete cycle of that foot was walked)."""

    result: SymmetryTarget
    sound_stance_frac: float
    prosthetic_stance_frac: float


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else float("nan")


def measure(store: Store, sid: str, cycles: Sequence[GaitCycle]) -> Measurement:
    """The symmetry target of the session from its recent cycles; ConflictError naming why
    when they carry no sound-side data or too few complete sound cycles."""
    with_sound = [
        c for c in cycles if c.sound_knee_angle_deg is not None and c.sound_load_n is not None
    ]
    if not with_sound:
        raise ConflictError(
            f"session {sid!r} has no sound-side data: its plant does not report the sound "
            "knee (a device, or a sim patient whose sound side is the reference walker)",
            field="sound_side",
            fix=NO_SOUND_SIDE_FIX,
        )
    sound = sound_cycles(
        [c.t_s for c in with_sound],
        [c.sound_knee_angle_deg for c in with_sound],  # type: ignore[misc]
        [c.sound_load_n for c in with_sound],  # type: ignore[misc]
        with_sound[-1].body_weight_n,
    )
    spec = store.get_session(sid)["spec"]
    normative = target_time_features(load_curve(spec.get("target_curve") or "adult_natural"))
    base, _ = stored_targets.current(store, sid)
    try:
        result = symmetry_target(sound, normative, base)
    except SymmetryError as e:
        raise ConflictError(
            str(e), field="sound_side", fix="let the session walk a few more cycles"
        ) from None
    prosthetic = stance_fractions(
        [c.t_s for c in with_sound], [c.load_n for c in with_sound], with_sound[-1].body_weight_n
    )
    return Measurement(result, _median([c.stance_frac for c in sound]), _median(prosthetic))


def _pct(frac: float) -> str:
    return "not measured" if np.isnan(frac) else f"{100 * frac:.1f} %"


def describe(m: Measurement) -> str:
    """The measured values and the clipped fields, in words, for the audit trail."""
    result = m.result
    s = result.sound
    parts = [
        f"{name} {s.peak_angle_deg[i]:.1f} deg at {100 * s.peak_time_frac[i]:.1f} %"
        for i, name in enumerate(PHASES)
    ]
    text = f"sound knee over {result.n_cycles} cycles: " + ", ".join(parts)
    text += (
        f"; stance {_pct(m.sound_stance_frac)} sound, {_pct(m.prosthetic_stance_frac)} prosthetic"
    )
    if result.clipped:
        wanted = []
        for f in result.clipped:
            phase, field = f.split(".")
            wanted.append(f"{f} (measured {result.wanted[phase][field]:+.3g})")
        text += "; clipped to the clinical limits: " + ", ".join(wanted)
    return text


def to_mapping(m: Measurement) -> dict[str, Any]:
    """The measurement as JSON: sound features per phase, wanted offsets, clipped fields,
    the two stances (null when not measured)."""
    result = m.result
    return {
        "n_cycles": result.n_cycles,
        "sound_stance_frac": None if np.isnan(m.sound_stance_frac) else m.sound_stance_frac,
        "prosthetic_stance_frac": (
            None if np.isnan(m.prosthetic_stance_frac) else m.prosthetic_stance_frac
        ),
        "sound": {
            name: {
                "peak_deg": float(result.sound.peak_angle_deg[i]),
                "time_frac": float(result.sound.peak_time_frac[i]),
            }
            for i, name in enumerate(PHASES)
        },
        "wanted": result.wanted,
        "clipped": list(result.clipped),
    }


def apply(
    store: Store, sid: str, cycles: Sequence[GaitCycle], author: str, note: str
) -> tuple[dict[str, Any], Measurement]:
    """Make symmetry with the sound side the session's target (a new audited revision,
    source "symmetry"); returns the revision row and the measurement."""
    m = measure(store, sid, cycles)
    head = f"symmetry with the sound side: {describe(m)}"
    why = f"{head}; {note.strip()}" if note.strip() else head
    why = why[: stored_targets.MAX_REASON_CHARS]
    row = stored_targets.set_target(store, sid, m.result.target, author, why, source="symmetry")
    return row, m
