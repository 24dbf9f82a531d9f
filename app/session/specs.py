"""Session specification: what a tuning session is asked to do (validated with pydantic).

A session is one patient and one locomotion mode, a plant (simulated or a device), a target
knee profile, initial parameters and per-phase options. ``parse_spec`` turns any pydantic
validation failure into an InvalidInputError that names the field and the fix.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.errors import InvalidInputError
from plant.types import PHASES, ImpedanceParams, PlantError, phase_index

MODES = ("level", "ramp_up", "ramp_down")
PAIRING_KEY_MIN_CHARS = 8
"""Shortest pairing key the device link accepts (app.device.protocol.pairing_key_bytes)."""


class SimBody(BaseModel):
    """The body the simulated walker uses in place of its preset's (app.session.simbody)."""

    model_config = ConfigDict(extra="forbid")
    body_mass_kg: float = Field(ge=45.0, le=130.0)
    height_m: float = Field(ge=1.45, le=2.05)
    side: Literal["left", "right"]
    cadence_steps_per_min: float = Field(ge=85.0, le=125.0)
    from_patient: list[str] = Field(
        default_factory=list, description="fields taken from the patient record"
    )


class SimPlantSpec(BaseModel):
    """The MuJoCo walker; pace None runs as fast as possible, 1.0 real time.

    use_patient_body: walk the preset with the patient's mass, height, side and cadence
    (filled into body at creation); false walks the preset exactly as defined.
    """

    model_config = ConfigDict(extra="forbid")
    kind: Literal["sim"] = "sim"
    preset: str = Field(default="default", max_length=64)
    pace: float | None = Field(
        default=1.0,
        gt=0,
        le=1000,
        description="speed factor (1.0 real time); null as fast as possible; when the spec "
        "leaves it out, the setting KNEETUNE_SIM_PACE applies",
    )
    use_patient_body: bool = True
    body: SimBody | None = None


class DevicePlantSpec(BaseModel):
    """A prosthesis controller behind the device link (docs/device-protocol.md)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["device"] = "device"
    address: str = Field(default="ws://127.0.0.1:8765", max_length=256, pattern=r"^wss?://")
    pairing_key: str = Field(
        min_length=PAIRING_KEY_MIN_CHARS,
        max_length=256,
        description=f"the key shown by the device (at least {PAIRING_KEY_MIN_CHARS} "
        "characters); write-only: stored to reach the device, never returned by the API or "
        "written into exports",
    )
    timeout_s: float = Field(default=5.0, gt=0, le=60, description="connection timeout (s)")


PlantSpec = Annotated[SimPlantSpec | DevicePlantSpec, Field(discriminator="kind")]


class PhaseOptions(BaseModel):
    """How one FSM phase is tuned."""

    model_config = ConfigDict(extra="forbid")
    tune: bool = True
    features: Literal["time", "harmonic"] = "time"
    algorithm: Literal["pice", "lspi"] = "pice"
    initial_policy: Literal["zero", "random", "pretrained"] = "zero"
    policy_id: str | None = Field(default=None, max_length=64)
    action_scale: tuple[float, float, float] | None = Field(
        default=None,
        description="Parameter change per unit normalised action (dK Nm/deg, dtheta_e deg, "
        "dC Nm s/deg); None: the paper's scaling (tuner.costs.default_scaling).",
    )

    @field_validator("action_scale")
    @classmethod
    def _positive(cls, v: tuple[float, float, float] | None) -> Any:
        if v is not None and not all(0 < a < 100 for a in v):
            raise ValueError("every action_scale factor must be positive (and below 100)")
        return v


class SessionSpec(BaseModel):
    """Everything needed to run (and re-run) one tuning session."""

    model_config = ConfigDict(extra="forbid")
    patient_id: str = Field(min_length=1, max_length=64)
    plant: PlantSpec = Field(default_factory=SimPlantSpec)
    mode: Literal["level", "ramp_up", "ramp_down"] = "level"
    target_curve: str = Field(default="adult_natural", max_length=64)
    initial_params: dict[str, dict[str, float]] | None = None
    phases: dict[str, PhaseOptions] = Field(default_factory=dict, validate_default=True)
    max_updates: int = Field(default=135, ge=1, le=10_000)
    approve_mode: bool = False
    seed: int = Field(default=0, ge=0, lt=2**63)
    cycles_per_update: int = Field(default=4, ge=1, le=20)
    safety_bound_deg: float = Field(default=12.0, gt=0, le=90)

    @field_validator("phases")
    @classmethod
    def _known_phases(cls, v: dict[str, PhaseOptions]) -> dict[str, PhaseOptions]:
        for name in v:
            if name not in PHASES:
                raise ValueError(f"unknown phase {name!r}: use one of {', '.join(PHASES)}")
        for name, opt in v.items():
            if opt.initial_policy == "pretrained" and not opt.policy_id:
                raise ValueError(f"{name}: initial_policy 'pretrained' needs a policy_id")
        return {p: v.get(p, PhaseOptions()) for p in PHASES}

    @field_validator("initial_params")
    @classmethod
    def _params_shape(cls, v: dict[str, dict[str, float]] | None) -> Any:
        if v is not None:
            try:
                ImpedanceParams.from_mapping(v)
            except (PlantError, ValueError) as e:
                raise ValueError(str(e)) from None
        return v

    def phase(self, name: str) -> PhaseOptions:
        """Options of one phase (defaults when not given)."""
        phase_index(name)
        return self.phases.get(name, PhaseOptions())

    def tuned_phases(self) -> list[str]:
        return [p for p in PHASES if self.phase(p).tune]

    def initial(self) -> ImpedanceParams | None:
        return (
            None
            if self.initial_params is None
            else ImpedanceParams.from_mapping(self.initial_params)
        )


REDACTED = "********"
"""What the API and exports show in place of a device pairing key."""


def redact_spec(spec: Any) -> Any:
    """A stored spec (dict) with the device pairing key replaced by REDACTED."""
    if not isinstance(spec, dict):
        return spec
    plant = spec.get("plant")
    if isinstance(plant, dict) and "pairing_key" in plant:
        return {**spec, "plant": {**plant, "pairing_key": REDACTED}}
    return spec


class _SettingsLike(Protocol):
    max_updates: int
    cycles_per_update: int
    safety_bound_deg: float
    sim_pace: float | None


def apply_settings(data: dict[str, Any] | SessionSpec, settings: _SettingsLike) -> dict[str, Any]:
    """The spec with the settings' defaults for what it leaves out: max_updates,
    cycles_per_update, safety_bound_deg and a sim plant's pace. The safety bound can only be
    tightened: a spec bound above the setting is refused (InvalidInputError)."""
    if isinstance(data, SessionSpec):
        given = data.model_dump(exclude_unset=True)
        given["plant"] = data.plant.model_dump(exclude_unset=True) | {"kind": data.plant.kind}
        data = given
    if not isinstance(data, dict):
        return data
    out = dict(data)
    out.setdefault("max_updates", settings.max_updates)
    out.setdefault("cycles_per_update", settings.cycles_per_update)
    out.setdefault("safety_bound_deg", settings.safety_bound_deg)
    bound = out["safety_bound_deg"]
    if isinstance(bound, int | float) and bound > settings.safety_bound_deg:
        raise InvalidInputError(
            f"safety_bound_deg {bound:g} deg is looser than this installation's "
            f"{settings.safety_bound_deg:g} deg (KNEETUNE_SAFETY_BOUND_DEG)",
            field="safety_bound_deg",
            fix=f"use at most {settings.safety_bound_deg:g} deg (the bound can only be tightened)",
        )
    plant = out.get("plant")
    if plant is None:
        out["plant"] = {"kind": "sim", "pace": settings.sim_pace}
    elif isinstance(plant, dict) and plant.get("kind", "sim") == "sim" and "pace" not in plant:
        out["plant"] = {**plant, "pace": settings.sim_pace}
    return out


def parse_spec(data: dict[str, Any] | SessionSpec) -> SessionSpec:
    """Validate a session spec; raises InvalidInputError naming the first bad field."""
    if isinstance(data, SessionSpec):
        data = data.model_dump()
    if not isinstance(data, dict):
        raise InvalidInputError("session spec must be an object", fix="send a JSON object")
    try:
        spec = SessionSpec.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
        msg = str(err["msg"]).removeprefix("Value error, ")
        raise InvalidInputError(
            f"invalid session spec: {loc or 'spec'}: {msg}",
            field=loc or None,
            fix="correct this field (see the SessionSpec documentation in app/session/specs.py)",
        ) from None
    if not spec.tuned_phases():
        raise InvalidInputError(
            "no phase is tuned", field="phases", fix="set tune: true for at least one phase"
        )
    return spec
