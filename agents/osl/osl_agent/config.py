"""Agent configuration: declared bounds, safe set, FSM thresholds, safety limits, hardware.

Every quantity carries its unit in its name. Defaults suit a first bring-up of an OSL knee
(safe set from the OSL's own FSM example, converted to protocol units); a lab overrides any
field with a JSON file (`--config`, same keys, nested objects merged). docs/dev/osl-agent.md
lists the fields.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, TypeVar

from osl_agent.params import Bounds, Params
from osl_agent.wire import PARAM_NAMES

T = TypeVar("T")

DEFAULT_BOUNDS = {
    "STF": {"k_nm_per_deg": [0.5, 5.0], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
    "STE": {"k_nm_per_deg": [0.5, 5.0], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
    "SWF": {"k_nm_per_deg": [0.1, 1.2], "theta_e_deg": [35.0, 70.0], "c_nms_per_deg": [0.0, 0.05]},
    "SWE": {"k_nm_per_deg": [0.1, 1.2], "theta_e_deg": [0.0, 20.0], "c_nms_per_deg": [0.0, 0.12]},
}
"""Declared bounds (protocol units). Upper stance stiffness 5 Nm/deg = 286 Nm/rad."""

DEFAULT_PASSIVE = {"k_nm_per_deg": 0.0, "theta_e_deg": 0.0, "c_nms_per_deg": 0.02}
"""Sit mode and not-ready: no spring, light damping (0.02 Nm s/deg: 2 Nm at 100 deg/s)."""

DEFAULT_HOLD = {"k_nm_per_deg": 1.73, "theta_e_deg": 5.0, "c_nms_per_deg": 0.055}
"""Latched emergency stop and fatal faults, in every phase: the safe set's early-stance row
(a standing patient is supported; no swing flexion)."""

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
    """Phase transition thresholds: the rules of kneetune's sim FSM (sim/fsm.py), its
    defaults but for the load thresholds, which need hysteresis on a device (kneetune's
    tests/agents/test_fsm_rules.py holds the two equal).

    SWE -> STF (heel strike): load > heel_strike_bw x BW after swe_min_s in SWE.
    STF -> STE: knee velocity < -stf_to_ste_vel_deg_s after stf_min_s (flexion peaked).
    STE -> SWF (toe-off): load < ste_to_swf_bw x BW and ste_min_since_hs_s since heel strike;
    ste_to_swf_bw is below heel_strike_bw (hysteresis).
    SWF -> SWE: angle > swf_min_angle_deg and velocity < -swf_to_swe_vel_deg_s after swf_min_s.
    Stance is never left on a timeout: STF past stf_max_s goes on to STE, STE past
    ste_max_s is flagged and held. SWF past swf_max_s goes on to SWE; SWE past swe_max_s is
    flagged. The reasons for each number: docs/dev/osl-agent.md, "Phase rules".
    """

    heel_strike_bw: float = 0.2
    swe_min_s: float = 0.05
    stf_min_s: float = 0.05
    stf_to_ste_vel_deg_s: float = 0.0
    ste_to_swf_bw: float = 0.1
    ste_min_since_hs_s: float = 0.25
    swf_min_angle_deg: float = 20.0
    swf_to_swe_vel_deg_s: float = 0.0
    swf_min_s: float = 0.05
    stf_max_s: float = 0.35
    ste_max_s: float = 1.0
    swf_max_s: float = 0.6
    swe_max_s: float = 0.8

    def __post_init__(self) -> None:
        if not self.ste_to_swf_bw < self.heel_strike_bw:
            raise ValueError(
                f"fsm.ste_to_swf_bw={self.ste_to_swf_bw:g} must be below fsm.heel_strike_bw="
                f"{self.heel_strike_bw:g} (toe-off below heel strike: hysteresis)"
            )


@dataclass(frozen=True)
class SitConfig:
    """The passive sit mode (gait_fsm.SitDetector): an unloaded (below the toe-off load),
    flexed, still knee. Walking never meets it: in the recorded gaits the knee is above
    45 deg and slower than 30 deg/s for at most 20 ms at a time (at the swing peak)."""

    sit_min_angle_deg: float = 45.0
    sit_max_vel_deg_s: float = 30.0
    sit_enter_s: float = 0.3
    """How long (s of sample time) the three conditions must hold before sit mode."""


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
    """Only "dephy": opensourceleg 3.5.0 has no impedance mode for Moteus (it logs "not
    implemented") nor for T-Motor servo mode (NotImplementedError)."""
    firmware_version: str = "7.2.0"
    """The ActPack's firmware (the SDK's DephyActuator firmware_version; flexsea loads the
    matching C library)."""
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
    joint_encoder: str = "none"
    """"as5048b": the OSL's output (joint) encoder on I2C sets the joint zero at every start;
    "none": the zero comes from the SDK's homing (`calibrate`), valid until power-off."""
    joint_encoder_bus: str = "/dev/i2c-1"
    joint_encoder_a1: bool = False
    joint_encoder_a2: bool = False
    """The AS5048B's address pins (the SDK's A1_adr_pin, A2_adr_pin)."""
    joint_encoder_sign: float = 1.0
    """+1 when the joint encoder's angle grows with flexion."""

    def __post_init__(self) -> None:
        if self.actuator in ("moteus", "tmotor"):
            raise ValueError(
                f"hardware.actuator={self.actuator!r}: opensourceleg 3.5.0 has no impedance "
                "mode for it (Moteus: not implemented; T-Motor servo mode: NotImplementedError),"
                ' and the agent commands impedance only; use "dephy"'
            )
        if self.actuator != "dephy":
            raise ValueError(f'hardware.actuator={self.actuator!r}: use "dephy"')
        if self.joint_encoder not in ("none", "as5048b"):
            raise ValueError(
                f'hardware.joint_encoder={self.joint_encoder!r}: use "none" or "as5048b"'
            )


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
    sit: SitConfig = field(default_factory=SitConfig)
    passive_params: dict[str, float] = field(default_factory=lambda: DEFAULT_PASSIVE)
    """One row (K Nm/deg, theta_e deg, C Nm s/deg) for every phase in sit mode and while not
    ready (no valid calibration). The agent's own, not a tuned set: not held to `bounds`."""
    hold_params: dict[str, float] = field(default_factory=lambda: DEFAULT_HOLD)
    """One row for every phase while an emergency stop is latched or a fatal fault held."""
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    hardware: HardwareConfig = field(default_factory=HardwareConfig)

    def __post_init__(self) -> None:
        if self.rate_hz < 200.0:
            raise ValueError(f"rate_hz={self.rate_hz}: the control loop must run at >= 200 Hz")
        bad = self.declared_bounds().violations(self.safe())
        if bad:
            raise ValueError("safe_params outside the declared bounds: " + "; ".join(bad))
        self.passive()  # both rows checked at load time, not at the first sit or stop
        self.hold()

    def passive(self) -> Params:
        return _one_row(self.passive_params, "passive_params")

    def hold(self) -> Params:
        return _one_row(self.hold_params, "hold_params")

    def declared_bounds(self) -> Bounds:
        return Bounds.from_wire(self.bounds)

    def safe(self) -> Params:
        return Params.from_wire(self.safe_params)


def _one_row(row: dict[str, float], name: str) -> Params:
    """One (K, theta_e, C) row in every phase; K and C must be finite and >= 0."""
    try:
        vals = tuple(float(row[k]) for k in PARAM_NAMES)
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{name} needs numbers {list(PARAM_NAMES)}: {e}") from None
    if not all(math.isfinite(v) for v in vals) or vals[0] < 0 or vals[2] < 0:
        raise ValueError(f"{name}={row}: finite numbers, K and C >= 0")
    return Params(rows=(vals, vals, vals, vals))  # type: ignore[arg-type]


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
