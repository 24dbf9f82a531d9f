"""The clinician's target of one session: per phase a peak and a timing, each with a tolerance.

The default is the normative target (docs/research/tuning.md): each phase's extremum of the
normative curve (tuner.normative.target_time_features), peak +/- 1.5 deg, timing +/- 3 % of the
cycle (tuner.rules.TargetSet). A clinician may move a phase's peak or timing away from the normative
value (the patient's preference: "swing feels slow") or widen or narrow a tolerance, within
CLINICAL_LIMITS. The target is a value: the tuner reads it, never stores or edits it.

Offsets are relative to the normative extremum, so a target stays meaningful when the
normative curve of the session changes (another speed); `absolute` gives the numbers the
tuner compares the measured features with.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from tuner.features import PHASES, TimeFeatures
from tuner.rules import TargetSet

FIELDS: tuple[str, ...] = (
    "peak_offset_deg",
    "timing_offset_frac",
    "peak_tol_deg",
    "timing_tol_frac",
)


@dataclass(frozen=True)
class Limit:
    """Inclusive range [low, high] of one field of a phase target, in the field's unit."""

    low: float
    high: float
    unit: str


CLINICAL_LIMITS: Mapping[str, Limit] = {
    # A peak moved further than 5 deg from the normative value stops being a normal gait; the
    # safety bound (12 deg) stays measured from the normative peak (app.session.decide).
    "peak_offset_deg": Limit(-5.0, 5.0, "deg"),
    # 6 % of the cycle is twice the normative tolerance: timing a prosthetist can still call
    # a normal gait (docs/research/tuning.md "The clinician's target").
    "timing_offset_frac": Limit(-0.06, 0.06, "fraction of the cycle"),
    # Narrower than the repeatability of 4 averaged cycles is not measurable; wider than
    # twice the normative tolerance is no longer a target.
    "peak_tol_deg": Limit(1.0, 3.0, "deg"),
    "timing_tol_frac": Limit(0.02, 0.06, "fraction of the cycle"),
}


class TargetError(ValueError):
    """A target outside the clinical limits; names the field and the fix."""

    def __init__(self, message: str, field: str, fix: str) -> None:
        super().__init__(message)
        self.message, self.field, self.fix = message, field, fix


@dataclass(frozen=True)
class PhaseTarget:
    """Target of one phase, relative to the normative extremum.

    Attributes:
        peak_offset_deg: target peak = normative peak + this, in deg.
        timing_offset_frac: target time = normative time + this, as a fraction of the cycle.
        peak_tol_deg: tolerated |peak error| in deg.
        timing_tol_frac: tolerated |timing error| as a fraction of the cycle.
    """

    peak_offset_deg: float = 0.0
    timing_offset_frac: float = 0.0
    peak_tol_deg: float = TargetSet.peak_deg
    timing_tol_frac: float = TargetSet.duration_frac

    def tolerance(self) -> TargetSet:
        return TargetSet(peak_deg=self.peak_tol_deg, duration_frac=self.timing_tol_frac)


def _default_phases() -> tuple[PhaseTarget, ...]:
    return tuple(PhaseTarget() for _ in PHASES)


@dataclass(frozen=True)
class Target:
    """The four phase targets in STF, STE, SWF, SWE order."""

    phases: tuple[PhaseTarget, ...] = field(default_factory=_default_phases)

    def __post_init__(self) -> None:
        if len(self.phases) != len(PHASES):
            raise TargetError(
                f"a target has {len(PHASES)} phases, got {len(self.phases)}",
                field="phases",
                fix=f"give one entry for each of {', '.join(PHASES)}",
            )
        for name, pt in zip(PHASES, self.phases, strict=True):
            for f in FIELDS:
                v = getattr(pt, f)
                lim = CLINICAL_LIMITS[f]
                if not (isinstance(v, int | float) and np.isfinite(v)):
                    raise TargetError(
                        f"{name}.{f} is not a finite number",
                        field=f"{name}.{f}",
                        fix=f"give a number from {lim.low:g} to {lim.high:g} {lim.unit}",
                    )
                if not lim.low <= v <= lim.high:
                    raise TargetError(
                        f"{name}.{f} = {v:g} {lim.unit} is outside the clinical limits",
                        field=f"{name}.{f}",
                        fix=f"choose a value from {lim.low:g} to {lim.high:g} {lim.unit}",
                    )

    @property
    def is_default(self) -> bool:
        return self == Target()

    def phase(self, name: str) -> PhaseTarget:
        return self.phases[PHASES.index(name)]

    def with_phase(self, name: str, **changes: float) -> Target:
        """A copy with the named fields of one phase changed (validated)."""
        if name not in PHASES:
            raise TargetError(
                f"unknown phase {name!r}", field="phase", fix=f"use one of {', '.join(PHASES)}"
            )
        unknown = sorted(set(changes) - set(FIELDS))
        if unknown:
            raise TargetError(
                f"unknown target field {unknown[0]!r}",
                field=unknown[0],
                fix=f"use one of {', '.join(FIELDS)}",
            )
        i = PHASES.index(name)
        new = replace(self.phases[i], **{k: float(v) for k, v in changes.items()})
        return Target((*self.phases[:i], new, *self.phases[i + 1 :]))

    def absolute(self, normative: TimeFeatures) -> TimeFeatures:
        """The target peak angles (deg) and times (cycle fraction) the tuner compares with.

        With the default target these are the normative values themselves (x + 0.0 == x),
        so a default session is bit for bit the session without a target.
        """
        return TimeFeatures(
            normative.peak_angle_deg + np.array([p.peak_offset_deg for p in self.phases]),
            normative.peak_time_frac + np.array([p.timing_offset_frac for p in self.phases]),
        )

    def tolerances(self) -> tuple[TargetSet, ...]:
        return tuple(p.tolerance() for p in self.phases)

    def to_mapping(self) -> dict[str, dict[str, float]]:
        return {
            name: {f: float(getattr(p, f)) for f in FIELDS}
            for name, p in zip(PHASES, self.phases, strict=True)
        }

    @classmethod
    def from_mapping(cls, m: Mapping[str, Any] | None) -> Target:
        """From {phase: {field: value}}; a missing phase or field keeps the default."""
        if m is None:
            return cls()
        unknown = sorted(set(m) - set(PHASES))
        if unknown:
            raise TargetError(
                f"unknown phase {unknown[0]!r}",
                field="phase",
                fix=f"use one of {', '.join(PHASES)}",
            )
        out = cls()
        for name, fields in m.items():
            out = out.with_phase(name, **dict(fields))
        return out
