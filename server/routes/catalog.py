"""What the new-session form offers: sim presets, modes, curves, bounds, start parameters,
and the normative curve with its target boxes for the live knee plot."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path

from plant.types import PARAM_NAMES, PHASES
from server.deps import CurrentUser
from server.problems import ApiError
from server.schemas import PROBLEMS
from sim.params import DEFAULT_BOUNDS, NEAR_TARGET_PARAMS, START_PARAMS
from sim.patients import PRESETS
from tuner.normative import CITATION, CURVE_NAMES, load_curve, target_time_features
from tuner.rules import TargetSet

router = APIRouter(prefix="/api", tags=["catalog"], responses=PROBLEMS)

MODES = ("level", "ramp_up", "ramp_down")


@router.get("/catalog")
def catalog(user: CurrentUser) -> dict[str, Any]:
    """Choices and limits for a new session (units in the field names)."""
    target = TargetSet()
    return {
        "phases": list(PHASES),
        "param_names": list(PARAM_NAMES),
        "units": {"k_nm_per_deg": "Nm/deg", "theta_e_deg": "deg", "c_nms_per_deg": "Nm s/deg"},
        "presets": {
            name: {
                "body_mass_kg": p.body_mass_kg,
                "height_m": p.height_m,
                "cadence_steps_per_min": p.cadence_steps_per_min,
                "side": p.side,
            }
            for name, p in sorted(PRESETS.items())
        },
        "modes": list(MODES),
        "curves": list(CURVE_NAMES),
        "bounds": DEFAULT_BOUNDS.to_mapping(),
        "start_params": START_PARAMS.to_mapping(),
        "near_target_params": NEAR_TARGET_PARAMS.to_mapping(),
        "features": ["time", "harmonic"],
        "algorithms": ["pice", "lspi"],
        "initial_policies": ["zero", "random", "pretrained"],
        "target": {"peak_deg": target.peak_deg, "duration_pct": 100.0 * target.duration_frac},
        "max_updates_default": 135,
    }


@router.get("/normative/{name}")
def normative(
    name: Annotated[str, Path(json_schema_extra={"enum": [*CURVE_NAMES]})], user: CurrentUser
) -> dict[str, Any]:
    """A normative knee curve (mean and SD per % of cycle) and the per-phase target boxes:
    peak angle +/- TargetSet.peak_deg and peak time +/- TargetSet.duration_frac."""
    if name not in CURVE_NAMES:
        raise ApiError(
            404,
            "not_found",
            f"unknown normative curve {name!r}",
            field="name",
            fix=f"use one of {', '.join(CURVE_NAMES)}",
        )
    curve = load_curve(name)
    feats = target_time_features(curve)
    t = TargetSet()
    targets = []
    for i, phase in enumerate(PHASES):
        deg = float(feats.peak_angle_deg[i])
        pct = 100.0 * float(feats.peak_time_frac[i])
        targets.append(
            {
                "phase": phase,
                "peak_angle_deg": deg,
                "peak_time_pct": pct,
                "deg_range": [deg - t.peak_deg, deg + t.peak_deg],
                "pct_range": [pct - 100.0 * t.duration_frac, pct + 100.0 * t.duration_frac],
            }
        )
    return {
        "name": curve.name,
        "pct": curve.pct.tolist(),
        "mean_deg": curve.mean_deg.tolist(),
        "sd_deg": curve.sd_deg.tolist(),
        "targets": targets,
        "citation": CITATION,
    }
