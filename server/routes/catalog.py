"""What the new-session form offers: sim presets, modes, curves, bounds, start parameters,
and the normative curve with its target boxes for the live knee plot."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path

from app.clinic.adjust import ADJUSTMENTS
from app.clinic.wording import OPTION_TEXT, PHASE_NAMES, STATUS_TEXT
from app.report.data import target_boxes
from app.session.specs import PAIRING_KEY_MIN_CHARS
from plant.types import PARAM_NAMES, PARAM_UNITS, PHASES
from server.deps import CurrentUser
from server.problems import ApiError
from server.schemas import PROBLEMS
from sim.params import DEFAULT_BOUNDS, NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import OFFERED
from tuner.harmonic import BAND_EDGE_COST, WINDOW_HARMONICS, band_target
from tuner.normative import CITATION, CURVE_NAMES, load_curve
from tuner.rules import TargetSet
from tuner.state_registry import STATE_KINDS

router = APIRouter(prefix="/api", tags=["catalog"], responses=PROBLEMS)

MODES = ("level", "ramp_up", "ramp_down")


@router.get("/catalog")
def catalog(user: CurrentUser) -> dict[str, Any]:
    """Choices and limits for a new session (units in the field names)."""
    target = TargetSet()
    return {
        "phases": list(PHASES),
        "param_names": list(PARAM_NAMES),
        "units": dict(PARAM_UNITS),
        "presets": {
            name: {
                "body_mass_kg": p.body_mass_kg,
                "height_m": p.height_m,
                "cadence_steps_per_min": p.cadence_steps_per_min,
                "side": p.side,
            }
            for name, p in sorted(OFFERED.items())
        },
        "modes": list(MODES),
        "curves": list(CURVE_NAMES),
        "bounds": DEFAULT_BOUNDS.to_mapping(),
        "start_params": START_PARAMS.to_mapping(),
        "near_target_params": NEAR_TARGET_PARAMS.to_mapping(),
        "features": list(STATE_KINDS),
        "state_kinds": {name: kind.describe() for name, kind in STATE_KINDS.items()},
        "initial_policies": ["zero", "pretrained"],
        "target": {"peak_deg": target.peak_deg, "duration_pct": 100.0 * target.duration_frac},
        "max_updates_default": 135,
        "phase_names": PHASE_NAMES,
        "option_text": OPTION_TEXT,
        "status_text": STATUS_TEXT,
        "adjustments": [a.to_dict() for a in ADJUSTMENTS.values()],
        "pairing_key_min_chars": PAIRING_KEY_MIN_CHARS,
    }


@router.get("/normative/{name}")
def normative(
    name: Annotated[str, Path(json_schema_extra={"enum": [*CURVE_NAMES]})], user: CurrentUser
) -> dict[str, Any]:
    """A normative knee curve (mean and SD per % of cycle), the per-phase target boxes of the
    time-domain state (peak angle +/- TargetSet.peak_deg, peak time +/- duration_frac) and the
    target of the harmonic state (tuner.harmonic.band_target: the curve whose state is zero
    and the +/- 1 SD band whose RMS edge is the harmonic success rule)."""
    if name not in CURVE_NAMES:
        raise ApiError(
            404,
            "not_found",
            f"unknown normative curve {name!r}",
            field="name",
            fix=f"use one of {', '.join(CURVE_NAMES)}",
        )
    curve = load_curve(name)
    targets = target_boxes(name)
    return {
        "name": curve.name,
        "pct": curve.pct.tolist(),
        "mean_deg": curve.mean_deg.tolist(),
        "sd_deg": curve.sd_deg.tolist(),
        "targets": targets,
        "harmonic": {
            **band_target(curve),
            "harmonics_per_window": WINDOW_HARMONICS,
            "band_edge_cost": BAND_EDGE_COST,
            "rule": "RMS of (knee - mean) / SD over each FSM phase window <= 1 "
            "(the N-harmonic reconstruction), in 8 of the last 10 updates",
        },
        "citation": CITATION,
    }
