"""Adjustments in clinical terms (after the Clinical Tuning Interface, Reznick,
Best and Gregg, IEEE JTEHM 2025): the changes clinicians speak in, each a documented change
of one phase's impedance parameters.

The knee torque of a phase is tau = -K (theta - theta_e) - C dtheta/dt (flexion positive), so
in stance a larger theta_e lets the knee flex further under load and a larger K resists it; in
swing, theta_e is where the swing spring pulls the knee, K how hard, and C how much the motion
is damped. The step sizes come from the sensitivity table in docs/dev/sim.md (one step moves the
phase's own peak by roughly 1 to 3 deg on the default walker):

| adjustment | phase | change per step |
|---|---|---|
| more / less stance flexion | STF | theta_e +/- 1.5 deg |
| stiffer / softer stance | STF, STE | K x 1.2 / x 0.8 |
| more / less heel rise (swing flexion) | SWF | theta_e +/- 3 deg |
| faster / slower swing extension | SWE | K x 1.2 and C x 0.85 / K x 0.85 and C x 1.2 |
| softer terminal impact | SWE | C x 1.25 and theta_e + 1 deg |

preview() applies n steps to the current parameters and clamps the result to the plant's
bounds (naming each clamped value), so the clinician sees the exact 12 values before they go
through the ordinary override (PUT /api/sessions/{id}/override).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from app.errors import InvalidInputError
from plant.types import (
    PARAM_NAMES,
    PARAM_SYMBOLS,
    PARAM_UNITS,
    PHASES,
    ImpedanceParams,
    ParamBounds,
)

Op = Literal["add", "scale"]
MAX_STEPS = 5


@dataclass(frozen=True)
class Change:
    """One parameter change: add `amount` (in the parameter's unit) or scale by it."""

    phase: str
    param: str
    op: Op
    amount: float

    def text(self) -> str:
        label = PARAM_SYMBOLS[self.param]
        if self.op == "add":
            return f"{self.phase} {label} {self.amount:+g} {PARAM_UNITS[self.param]}"
        return f"{self.phase} {label} × {self.amount:g}"


@dataclass(frozen=True)
class Adjustment:
    name: str
    label: str
    explanation: str
    changes: tuple[Change, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "label": self.label,
            "explanation": self.explanation,
            "changes": [c.text() for c in self.changes],
            "phases": sorted({c.phase for c in self.changes}, key=PHASES.index),
        }


def _a(name: str, label: str, why: str, *changes: tuple[str, str, Op, float]) -> Adjustment:
    return Adjustment(name, label, why, tuple(Change(*c) for c in changes))


ADJUSTMENTS: dict[str, Adjustment] = {
    a.name: a
    for a in (
        _a(
            "more_stance_flexion",
            "More stance flexion",
            "the knee bends further after heel strike (equilibrium angle of stance flexion up)",
            ("STF", "theta_e_deg", "add", 1.5),
        ),
        _a(
            "less_stance_flexion",
            "Less stance flexion",
            "the knee bends less after heel strike (equilibrium angle of stance flexion down)",
            ("STF", "theta_e_deg", "add", -1.5),
        ),
        _a(
            "stiffer_stance",
            "Stiffer stance",
            "the knee resists bending under load more (stance stiffness up 20 %)",
            ("STF", "k_nm_per_deg", "scale", 1.2),
            ("STE", "k_nm_per_deg", "scale", 1.2),
        ),
        _a(
            "softer_stance",
            "Softer stance",
            "the knee yields more under load (stance stiffness down 20 %)",
            ("STF", "k_nm_per_deg", "scale", 0.8),
            ("STE", "k_nm_per_deg", "scale", 0.8),
        ),
        _a(
            "more_heel_rise",
            "More heel rise",
            "the knee flexes further in swing: more toe clearance (swing-flexion angle up)",
            ("SWF", "theta_e_deg", "add", 3.0),
        ),
        _a(
            "less_heel_rise",
            "Less heel rise",
            "the knee flexes less in swing (swing-flexion angle down)",
            ("SWF", "theta_e_deg", "add", -3.0),
        ),
        _a(
            "faster_swing_extension",
            "Faster swing extension",
            "the shank swings forward sooner (swing-extension spring stiffer, damping lower)",
            ("SWE", "k_nm_per_deg", "scale", 1.2),
            ("SWE", "c_nms_per_deg", "scale", 0.85),
        ),
        _a(
            "slower_swing_extension",
            "Slower swing extension",
            "the shank swings forward later (swing-extension spring softer, damping higher)",
            ("SWE", "k_nm_per_deg", "scale", 0.85),
            ("SWE", "c_nms_per_deg", "scale", 1.2),
        ),
        _a(
            "softer_terminal_impact",
            "Softer terminal impact",
            "less of a jolt as the knee reaches full extension at the end of swing (more "
            "damping, and the swing-extension target 1 deg short of straight)",
            ("SWE", "c_nms_per_deg", "scale", 1.25),
            ("SWE", "theta_e_deg", "add", 1.0),
        ),
    )
}
"""Every adjustment by name (the table in the module docstring)."""


def get(name: str) -> Adjustment:
    try:
        return ADJUSTMENTS[name]
    except KeyError:
        raise InvalidInputError(
            f"unknown adjustment {name!r}",
            field="name",
            fix=f"use one of {', '.join(ADJUSTMENTS)}",
        ) from None


def preview(
    name: str, current: ImpedanceParams, bounds: ParamBounds, steps: int = 1
) -> dict[str, Any]:
    """The parameters that `steps` steps of adjustment `name` give from `current`, clamped to
    `bounds`; with the per-value changes and the values held at a bound."""
    adj = get(name)
    if not (1 <= steps <= MAX_STEPS):
        raise InvalidInputError(f"steps={steps}", field="steps", fix=f"use 1 to {MAX_STEPS} steps")
    a = current.to_array().copy()
    for c in adj.changes:
        i, j = PHASES.index(c.phase), PARAM_NAMES.index(c.param)
        a[i, j] = a[i, j] + steps * c.amount if c.op == "add" else a[i, j] * c.amount**steps
    lo, hi = bounds.arrays()
    clamped = np.clip(a, lo, hi)
    result = ImpedanceParams.from_array(clamped)
    held, diffs = [], []
    cur = current.to_array()
    for i, p in enumerate(PHASES):
        for j, n in enumerate(PARAM_NAMES):
            if clamped[i, j] != a[i, j]:
                edge = "upper" if a[i, j] > hi[i, j] else "lower"
                held.append(f"{p} {n} held at its {edge} bound {clamped[i, j]:g}")
            if clamped[i, j] != cur[i, j]:
                diffs.append(
                    {
                        "phase": p,
                        "param": n,
                        "current": float(cur[i, j]),
                        "result": float(clamped[i, j]),
                        "change": float(clamped[i, j] - cur[i, j]),
                    }
                )
    return {
        "adjustment": adj.to_dict(),
        "steps": steps,
        "current": current.to_mapping(),
        "params": result.to_mapping(),
        "differences": diffs,
        "clamped": held,
        "no_change": not diffs,
    }
