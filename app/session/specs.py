"""Session specification: what a tuning session is asked to do (validated with pydantic).

A session is one patient and one locomotion mode, a plant (simulated or a device), a target
knee profile, initial parameters and per-phase options. ``parse_spec`` turns any pydantic
validation failure into an InvalidInputError that names the field and the fix.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from app.errors import InvalidInputError
from plant.types import PHASES, ImpedanceParams, PlantError, phase_index

MODES = ("level", "ramp_up", "ramp_down")


class SimPlantSpec(BaseModel):
    """The MuJoCo walker; pace None runs as fast as possible, 1.0 real time."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["sim"] = "sim"
    preset: str = "default"
    pace: float | None = Field(default=1.0, gt=0)


class DevicePlantSpec(BaseModel):
    """A prosthesis controller behind the device link (docs/device-protocol.md)."""

    model_config = ConfigDict(extra="forbid")
    kind: Literal["device"] = "device"
    address: str = "ws://127.0.0.1:8765"
    pairing_key: str = Field(min_length=1)
    timeout_s: float = Field(default=5.0, gt=0)


PlantSpec = Annotated[SimPlantSpec | DevicePlantSpec, Field(discriminator="kind")]


class PhaseOptions(BaseModel):
    """How one FSM phase is tuned."""

    model_config = ConfigDict(extra="forbid")
    tune: bool = True
    features: Literal["time", "harmonic"] = "time"
    algorithm: Literal["pice", "lspi"] = "pice"
    initial_policy: Literal["zero", "random", "pretrained"] = "zero"
    policy_id: str | None = None
    online: bool = Field(
        default=True,
        description="False: offline-only, the initial policy is deployed and never updated "
        "online (PICE Fig. 4b).",
    )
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
    patient_id: str = Field(min_length=1)
    plant: PlantSpec = Field(default_factory=SimPlantSpec)
    mode: Literal["level", "ramp_up", "ramp_down"] = "level"
    target_curve: str = "adult_natural"
    initial_params: dict[str, dict[str, float]] | None = None
    phases: dict[str, PhaseOptions] = Field(default_factory=dict, validate_default=True)
    max_updates: int = Field(default=135, ge=1, le=10_000)
    approve_mode: bool = False
    seed: int = Field(default=0, ge=0, lt=2**63)
    cycles_per_update: int = Field(default=4, ge=1, le=20)
    safety_bound_deg: float = Field(default=12.0, gt=0, le=90)
    action_scaling: Literal["range", "paper"] = Field(
        default="range",
        description="range: K and C steps widened to 1/30 of the plant's range "
        "(tuner.costs.range_scaling); paper: the paper's fixed steps (docs/tuning.md).",
    )
    safety_reset: Literal["phase", "all"] = Field(
        default="phase",
        description="phase: a peak beyond the safety bound resets that phase's parameters "
        "(all phases if it violates again right after its reset); all: every phase.",
    )
    duration_scale_frac: float = Field(
        default=0.24,
        gt=0.0,
        le=1.0,
        description="timing error (fraction of the cycle) that maps to a normalised state of 1; "
        "0.24 as in the paper. 0.113 makes a 3 % timing error cost as much as a 1.5 deg peak "
        "error; the early-stop cost follows the target-set corner.",
    )
    timing: Literal["stance_swing", "cycle"] = Field(
        default="stance_swing",
        description="stance_swing: peak times normalised to the reference stance/swing split "
        "(app.session.observe); cycle: plain fractions of the cycle, as in the paper.",
    )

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
