"""Agent configuration: declared bounds, safe set, FSM thresholds, safety limits, hardware.

Every quantity carries its unit in its name. Defaults suit a first bring-up of an OSL knee
(safe set from the OSL's own FSM example, converted to protocol units); a lab overrides any
field with a JSON file (`--config`, same keys, nested objects merged). docs/osl-agent.md
lists the fields.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from osl_agent.params import Bounds, Params

T = TypeVar("T")

DEFAULT_BOUNDS = {
    "STF": {"k_nm_per_deg": [0.5, 5.0], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
    "STE": {"k_nm_per_deg": [0.5, 5.0], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
    "SWF": {"k_nm_per_deg": [0.1, 1.2], "theta_e_deg": [35.0, 70.0], "c_nms_per_deg": [0.0, 0.05]},
    "SWE": {"k_nm_per_deg": [0.1, 1.2], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
}
"""Declared bounds (protocol units). Upper stance stiffness 5 Nm/deg = 286 Nm/rad."""

DEFAULT_SAFE = {
    # OSL FSM example (knee): K 99.372 Nm/rad, B 3.180 Nm s/rad, theta 5 deg in early stance;
    # 99.372 / 1.272 / 8 deg late stance; 39.749 / 0.063 / 60 deg early swing;
    # 15.899 / 3.816 / 5 deg late swing; here in Nm/deg and Nm s/deg, rounded.
    "STF": {"k_nm_per_deg": 1.73, "theta_e_deg": 5.0, "c_nms_per_deg": 0.055},
    "STE": {"k_nm_per_deg": 1.73, "theta_e_deg": 8.0, "c_nms_per_deg": 0.022},
    "SWF": {"k_nm_per_deg": 0.69, "theta_e_deg": 60.0, "c_nms_per_deg": 0.0011},
    "SWE": {"k_nm_per_deg": 0.28, "theta_e_deg": 5.0, "c_nms_per_deg": 0.067},
}


@dataclass(frozen=True)
class FsmConfig:
    """Phase transition thresholds (the rules of kneetune's sim FSM and OSL's examples).

    SWE -> STF (heel strike): load > heel_strike_bw x BW after swe_min_s in SWE.
    STF -> STE: knee velocity < -stf_to_ste_vel_deg_s after stf_min_s (flexion peaked).
    STE -> SWF (toe-off): load < ste_to_swf_bw x BW and ste_min_since_hs_s since heel strike.
    SWF -> SWE: angle > swf_min_angle_deg and velocity < -swf_to_swe_vel_deg_s after swf_min_s.
    Each phase has a timeout (*_max_s) after which the next phase is forced (flagged).
    """

    heel_strike_bw: float = 0.15
    swe_min_s: float = 0.05
    stf_min_s: float = 0.05
    stf_to_ste_vel_deg_s: float = 0.0
    ste_to_swf_bw: float = 0.4
    ste_min_since_hs_s: float = 0.25
    swf_min_angle_deg: float = 20.0
    swf_to_swe_vel_deg_s: float = 0.0
    swf_min_s: float = 0.05
    stf_max_s: float = 0.35
    ste_max_s: float = 1.0
    swf_max_s: float = 0.6
    swe_max_s: float = 0.8


@dataclass(frozen=True)
class SafetyConfig:
    """Limits the agent enforces on its own, whatever the client sends."""

    knee_min_deg: float = -5.0
    knee_max_deg: float = 115.0
    max_torque_nm: float = 100.0
    """Commanded spring torque limit: theta_e is clamped so |K (theta_e - theta)| stays
    below it; a cycle that needed the clamp is flagged `fault`."""
    max_current_ma: float = 25_000.0
    current_limit_ms: float = 20.0
    """A motor current above max_current_ma for this long (ms) is a fatal CURRENT_LIMIT."""
    winding_warn_c: float = 70.0
    winding_max_c: float = 100.0
    """Winding temperature: above warn a non-fatal OVERTEMP, above max a fatal one."""


@dataclass(frozen=True)
class HardwareConfig:
    """The OSL's knee actuator and load cell (ignored offline except gear ratio, tag)."""

    actuator: str = "dephy"
    port: str = "/dev/ttyACM0"
    gear_ratio: float = 9 * 83 / 18
    """OSL v2 knee: 9:1 belt stage x 83:18 ActPack, 41.5:1."""
    loadcell: str = "dephy"
    loadcell_bus: int = 1
    loadcell_amp_gain: float = 125.0
    loadcell_exc_v: float = 5.0
    loadcell_calibration: list[list[float]] = field(default_factory=list)
    """6x6 calibration matrix from the load cell's certificate (required on hardware)."""
    knee_sign: float = 1.0
    """+1 when the actuator's output angle grows with flexion (the OSL after homing)."""
    knee_offset_deg: float = 0.0


@dataclass(frozen=True)
class AgentConfig:
    device_id: str = "OSL-knee"
    rate_hz: float = 200.0
    """Control loop and sample rate (Hz); the protocol's sample_rate_hz. At least 200."""
    body_weight_n: float = 735.75
    """The patient's body weight (N), for the load thresholds and cycle messages."""
    bounds: dict[str, Any] = field(default_factory=lambda: DEFAULT_BOUNDS)
    safe_params: dict[str, Any] = field(default_factory=lambda: DEFAULT_SAFE)
    min_cycle_s: float = 0.6
    max_cycle_s: float = 3.0
    """Cycles shorter than min are flagged incomplete; longer than max are cut and flagged."""
    fsm: FsmConfig = field(default_factory=FsmConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)

    def __post_init__(self) -> None:
        if self.rate_hz < 200.0:
            raise ValueError(f"rate_hz={self.rate_hz}: the control loop must run at >= 200 Hz")
        bad = self.declared_bounds().violations(self.safe())
        if bad:
            raise ValueError("safe_params outside the declared bounds: " + "; ".join(bad))

    def declared_bounds(self) -> Bounds:
        return Bounds.from_wire(self.bounds)

    def safe(self) -> Params:
        return Params.from_wire(self.safe_params)


def _merge(obj: T, override: dict[str, Any]) -> T:
    known = {f.name: f for f in fields(obj)}  # type: ignore[arg-type]
    unknown = set(override) - set(known)
    if unknown:
        raise ValueError(f"unknown config keys {sorted(unknown)}; known: {sorted(known)}")
    changes: dict[str, Any] = {}
    for k, v in override.items():
        cur = getattr(obj, k)
        changes[k] = _merge(cur, v) if is_dataclass(cur) and isinstance(v, dict) else v
    return replace(obj, **changes)  # type: ignore[type-var]


def load_config(path: str | Path | None = None, **overrides: Any) -> AgentConfig:
    """Defaults, then the JSON file at `path`, then keyword overrides (top-level keys)."""
    cfg = AgentConfig()
    if path is not None:
        cfg = _merge(cfg, json.loads(Path(path).read_text(encoding="utf-8")))
    return _merge(cfg, overrides) if overrides else cfg


def config_json(cfg: AgentConfig) -> str:
    return json.dumps(asdict(cfg), indent=2)
