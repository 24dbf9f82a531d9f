"""Session specification: what a tuning session is asked to do (validated with pydantic).

A session is one patient and one locomotion mode, a plant (simulated or a device), a target
knee profile, initial parameters and per-phase options. ``parse_spec`` turns any pydantic
validation failure into an InvalidInputError that names the field and the fix.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Annotated, Any, Literal, Protocol, cast

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic.json_schema import JsonDict

from app.device.address import DEVICE_ADDRESS, address_problem
from app.errors import ConflictError, InvalidInputError
from app.integers import Integer
from plant.types import PARAM_NAMES, PHASES, ImpedanceParams, PlantError, phase_index
from sim.patients import OFFERED
from tuner.normative import CURVE_NAMES
from tuner.state_registry import DEFAULT_STATE_KIND, STATE_KINDS, state_kind
from tuner.statekind import StateKind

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


PhaseName = Literal["STF", "STE", "SWF", "SWE"]
GENERATED_PATIENT = r"^gen[0-9]{1,9}_[0-9]{1,6}$"
"""Name of a generated cohort patient (benchmarks.research.population: population seed, index)."""
MIN_PACE, MAX_PACE = 0.05, 1000.0
"""Pace factors of a simulated plant (multiples of real time) a session may ask for."""


def one_of(value: str, names: tuple[str, ...], what: str) -> str:
    """value if it is one of names; a ValueError listing them otherwise (a field validator)."""
    if value not in names:
        raise ValueError(f"unknown {what} {value!r}: use one of {', '.join(names)}")
    return value


ScaleFactor = Annotated[float, Field(gt=0, lt=100, allow_inf_nan=False)]


class SimPlantSpec(BaseModel):
    """The MuJoCo walker; pace None runs as fast as possible, 1.0 real time.

    use_patient_body: walk the preset with the patient's mass, height, side and cadence
    (filled into body at creation); false walks the preset exactly as defined.
    """

    # kind has a default in Python, but the tagged union needs it on the wire
    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra={"required": ["kind"]})
    kind: Literal["sim"] = "sim"
    preset: str = Field(
        default="default",
        description="a listed preset",
        json_schema_extra={"enum": [*sorted(OFFERED)]},
    )
    pace: float | None = Field(
        default=1.0,
        ge=MIN_PACE,
        le=MAX_PACE,
        allow_inf_nan=False,
        description="speed factor (1.0 real time); null as fast as possible; when the spec "
        "leaves it out, the setting KNEETUNE_SIM_PACE applies",
    )
    use_patient_body: bool = True
    body: SimBody | None = None

    @field_validator("preset")
    @classmethod
    def _known_preset(cls, v: str) -> str:
        if re.fullmatch(GENERATED_PATIENT, v):
            # the research harness's own path (parse_spec with generated_patients, from a
            # TuningVariant): resolved and walked when the plant is built
            return v
        return one_of(v, tuple(OFFERED), "sim patient preset")


class DevicePlantSpec(BaseModel):
    """A prosthesis controller behind the device link (docs/device-protocol.md)."""

    model_config = ConfigDict(
        extra="forbid", strict=True, json_schema_extra={"required": ["kind", "pairing_key"]}
    )
    kind: Literal["device"] = "device"
    address: str = Field(
        default="ws://127.0.0.1:8765",
        max_length=300,
        description="ws:// or wss://, a host name (DNS labels of at most 63 characters, 253 "
        "in all) or an IPv4 address, optional port 1-65535 and path (app.device.address); "
        "file://, http:// and anything else are refused",
        json_schema_extra={"pattern": DEVICE_ADDRESS},
    )
    pairing_key: str = Field(
        min_length=PAIRING_KEY_MIN_CHARS,
        max_length=256,
        description=f"the key shown by the device (at least {PAIRING_KEY_MIN_CHARS} "
        "characters); write-only: stored to reach the device, never returned by the API or "
        "written into exports",
    )
    timeout_s: float = Field(
        default=5.0, gt=0, le=30, allow_inf_nan=False, description="connect timeout in s"
    )


PlantSpec = Annotated[SimPlantSpec | DevicePlantSpec, Field(discriminator="kind")]


class PhaseOptions(BaseModel):
    """How one FSM phase is tuned."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={  # what SessionSpec._known_phases enforces
            "if": {
                "properties": {"initial_policy": {"const": "pretrained"}},
                "required": ["initial_policy"],
            },
            "then": {
                "properties": {"policy_id": {"type": "string", "minLength": 1}},
                "required": ["policy_id"],
            },
        },
    )
    tune: bool = True
    features: str = Field(default=DEFAULT_STATE_KIND, json_schema_extra={"enum": [*STATE_KINDS]})
    initial_policy: Literal["zero", "pretrained"] = "zero"
    policy_id: str | None = Field(default=None, max_length=64)
    online: bool = Field(
        default=True,
        description="False: offline-only, the initial policy is deployed and never updated "
        "online (PICE Fig. 4b).",
    )
    action_scale: list[ScaleFactor] | None = Field(
        min_length=3,
        max_length=3,
        default=None,
        description="Parameter change per unit normalised action (dK Nm/deg, dtheta_e deg, "
        "dC Nm s/deg); None: the paper's scaling (tuner.costs.default_scaling).",
    )

    @field_validator("features")
    @classmethod
    def _known_kind(cls, v: str) -> str:
        return one_of(v, tuple(STATE_KINDS), "state kind")

    @field_validator("action_scale")
    @classmethod
    def _positive(cls, v: list[float] | None) -> Any:
        if v is not None and not all(0 < a < 100 for a in v):
            raise ValueError("every action_scale factor must be positive (and below 100)")
        return v


class TwinOptions(BaseModel):
    """Start from a virtual twin (app.session.twin): before the session starts, a sim copy of
    the patient built from the record's mass, height, side and cadence is tuned in the
    background, and the session starts from its best set when that passes the safety gate."""

    model_config = ConfigDict(extra="forbid", strict=True)
    evaluations: Integer = Field(
        default=360,
        ge=13,
        le=3000,
        description="parameter sets the CMA-ES search may try; each is walked 5 gait "
        "cycles by every twin of the ensemble",
    )
    ensemble: Integer = Field(
        default=3,
        ge=1,
        le=5,
        description="twins scored per set: the population-centre twin and ensemble - 1 "
        "variants whose unrecorded fields are drawn from the population (app.session.twin)",
    )
    pretrain: bool = Field(
        default=True,
        description="also run one session per twin and start the phases that do not name a "
        "pre-trained policy from the offline PICE policy of those samples",
    )


def _params_schema(bounds: dict[str, dict[str, list[float]]] | None) -> JsonDict:
    """JSON schema of 12 impedance parameters (all phases, all three values), inside bounds
    ({phase: {name: [lo, hi]}}) when given."""
    phases: JsonDict = {}
    for phase in PHASES:
        props: JsonDict = {}
        for name in PARAM_NAMES:
            prop: JsonDict = {"type": "number"}
            if bounds is not None:
                prop["minimum"], prop["maximum"] = bounds[phase][name]
            props[name] = prop
        phases[phase] = {"type": "object", "properties": props, "required": [*PARAM_NAMES],
                         "additionalProperties": False}  # fmt: skip
    return {"type": "object", "properties": phases, "required": [*PHASES],
            "additionalProperties": False}  # fmt: skip


def _spec_schema(schema: JsonDict) -> None:
    """What create enforces: initial parameters of a simulated plant (the default plant)
    inside the sim's bounds (GET /api/catalog); a device checks its own bounds at start."""
    from sim.params import DEFAULT_BOUNDS

    props = cast(JsonDict, schema["properties"])
    props["initial_params"] = {"anyOf": [_params_schema(None), {"type": "null"}],
                               "default": None}  # fmt: skip
    bounded: JsonDict = {"anyOf": [_params_schema(DEFAULT_BOUNDS.to_mapping()), {"type": "null"}]}
    device: JsonDict = {"properties": {"kind": {"const": "device"}}, "required": ["kind"]}
    schema["if"] = {"properties": {"plant": device}, "required": ["plant"]}
    schema["else"] = {"properties": {"initial_params": bounded}}


class SessionSpec(BaseModel):
    """Everything needed to run (and re-run) one tuning session."""

    model_config = ConfigDict(extra="forbid", strict=True, json_schema_extra=_spec_schema)
    patient_id: str = Field(min_length=1, max_length=64)
    plant: PlantSpec = Field(default_factory=SimPlantSpec)
    mode: Literal["level", "ramp_up", "ramp_down"] = "level"
    target_curve: str = Field(default="adult_natural", json_schema_extra={"enum": [*CURVE_NAMES]})
    initial_params: dict[PhaseName, dict[str, float]] | None = None
    phases: dict[PhaseName, PhaseOptions] = Field(default_factory=dict, validate_default=True)
    max_updates: Integer = Field(default=135, ge=1, le=10_000)
    approve_mode: bool = False
    seed: Integer = Field(default=0, ge=0, le=2**32 - 1, description="random seed (32 bits)")
    cycles_per_update: Integer = Field(default=4, ge=1, le=20)
    safety_bound_deg: float = Field(default=12.0, gt=0, le=90)
    session_model_every: Integer = Field(
        default=2,
        ge=0,
        le=100,
        description="every n-th update the session's own linear model of all phases' errors "
        "over the 12 parameters proposes the whole set (a trust-region step, "
        "tuner.session_model) in place of the phase policies; 0: never (docs/research/tuning.md).",
    )
    session_model_gate: bool = Field(
        default=True,
        description="in a session with a phase started from a pre-trained policy, on the "
        "other updates the session model judges the phase policies' step: when it predicts "
        "that step worse than holding the set and its own step better, it takes its own step "
        "(docs/research/tuning.md, fix 12); false: the policies always act there.",
    )
    session_model_prior: bool = Field(
        default=True,
        description="phases started from a pre-trained policy give the session model their "
        "population response as its prior, so it steps from 6 updates on (docs/research/tuning.md, "
        "fix 12); false: it waits for 16 of the session's own.",
    )
    session_model_hinge: bool = Field(
        default=True,
        description="on time-state phases the session model's cost weighs every error "
        "beyond three quarters of its tolerance more (a squared hinge), so that the last "
        "errors out of target are not traded against those in it (docs/research/tuning.md, "
        "fix 13); false: the squared errors only, as on the harmonic state.",
    )
    return_to_best: bool = Field(
        default=True,
        description="when the median cost of the last 10 updates is more than twice that of "
        "the best set the session walked 20 or more updates ago, the phases still out of "
        "target go back to that set (tuner.rules.back_to_best; docs/research/tuning.md, fix "
        "15); false: never.",
    )
    twin: TwinOptions | None = Field(
        default=None,
        description="start from a virtual twin: tune a sim twin of the patient record first "
        "and start from its set (docs/dev/app.md, 'Virtual twin warm start'); null: the "
        "initial_params as given.",
    )

    @model_validator(mode="before")
    @classmethod
    def _no_research_field(cls, data: Any) -> Any:
        """A research variant asked for by a field is refused by name (InvalidInputError,
        raised through pydantic so the HTTP body check gives the same 422)."""
        research = _research_field(data) if isinstance(data, dict) else None
        if research is not None:
            raise InvalidInputError(
                f"invalid session spec: {research}: a research variant, not a session option "
                "(app.session.variant)",
                field=research,
                fix="leave it out: clinical sessions run the product's tuning; the research "
                "harness runs the variants (kneetune cohort --variant)",
            )
        return data

    @field_validator("target_curve")
    @classmethod
    def _known_curve(cls, v: str) -> str:
        return one_of(v, CURVE_NAMES, "target curve")

    @field_validator("phases")
    @classmethod
    def _known_phases(cls, v: dict[str, PhaseOptions]) -> dict[str, PhaseOptions]:
        for name in v:
            if name not in PHASES:
                raise ValueError(f"unknown phase {name!r}: use one of {', '.join(PHASES)}")
        for name, opt in v.items():
            if opt.initial_policy == "pretrained" and not opt.policy_id:  # schema: if/then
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
        return self.phases.get(name, PhaseOptions())  # type: ignore[call-overload]

    def tuned_phases(self) -> list[str]:
        return [p for p in PHASES if self.phase(p).tune]

    def initial(self) -> ImpedanceParams | None:
        return (
            None
            if self.initial_params is None
            else ImpedanceParams.from_mapping({str(k): v for k, v in self.initial_params.items()})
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
        # a valid spec that conflicts with this installation's setting: 409, not 422
        raise ConflictError(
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


LEGACY_FIELDS = ("action_scaling", "safety_reset", "duration_scale_frac", "timing")
"""Fields a session spec stored before the tuning variant (app.session.variant) held."""


def stored_spec(data: dict[str, Any]) -> SessionSpec:
    """The spec of a stored session. One stored before the tuning variant held its fields
    (LEGACY_FIELDS, a phase's algorithm, initial_policy "random") stays readable: those
    are dropped (the random start reads as zero), what a clinician chose is kept."""
    out = {k: v for k, v in data.items() if k not in LEGACY_FIELDS}
    phases = out.get("phases")
    if isinstance(phases, dict):
        out["phases"] = {
            name: _stored_phase(opt) if isinstance(opt, dict) else opt
            for name, opt in phases.items()
        }
    return SessionSpec.model_validate(out)


def _stored_phase(opt: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in opt.items() if k != "algorithm"}
    if out.get("initial_policy") == "random":
        out["initial_policy"] = "zero"
    return out


def _research_field(data: dict[str, Any]) -> str | None:
    """The first field of data that asks for a research variant (LEGACY_FIELDS, a phase's
    algorithm, initial_policy "random"), or None."""
    for name in LEGACY_FIELDS:
        if name in data:
            return name
    phases = data.get("phases")
    for phase, opt in phases.items() if isinstance(phases, dict) else ():
        if isinstance(opt, dict) and "algorithm" in opt:
            return f"phases.{phase}.algorithm"
        if isinstance(opt, dict) and opt.get("initial_policy") == "random":
            return f"phases.{phase}.initial_policy"
    return None


def parse_spec(
    data: dict[str, Any] | SessionSpec, *, generated_patients: bool = False
) -> SessionSpec:
    """Validate a session spec; raises InvalidInputError naming the first bad field.

    generated_patients: a sim plant may name a generated cohort patient gen<seed>_<index>
    (the research harness, TuningVariant.generated_patients); refused otherwise (the HTTP API).
    """
    if isinstance(data, SessionSpec):
        data = data.model_dump()
    if not isinstance(data, dict):
        raise InvalidInputError("session spec must be an object", fix="send a JSON object")
    try:
        spec = SessionSpec.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        parts = [str(p) for p in err["loc"] if not str(p).startswith("function-")]
        if parts[:1] == ["plant"] and parts[1:2] in (["sim"], ["device"]):
            del parts[1]  # the tag of the discriminated union, not a field
        if "[key]" in parts:  # a bad key of a mapping: name the mapping
            parts = parts[: max(parts.index("[key]") - 1, 0)]
        loc = ".".join(parts)
        msg = str(err["msg"]).removeprefix("Value error, ")
        raise InvalidInputError(
            f"invalid session spec: {loc or 'spec'}: {msg}",
            field=loc or None,
            fix="correct this field (see the SessionSpec documentation in app/session/specs.py)",
        ) from None
    if (
        isinstance(spec.plant, SimPlantSpec)
        and re.fullmatch(GENERATED_PATIENT, spec.plant.preset)
        and not generated_patients
    ):
        raise InvalidInputError(
            f"invalid session spec: plant.preset: {spec.plant.preset!r} is a generated cohort "
            "patient, which only the research harness runs",
            field="plant.preset",
            fix=f"use one of {', '.join(OFFERED)} (run generated patients with kneetune cohort)",
        )
    if not spec.tuned_phases():
        raise InvalidInputError(
            "no phase is tuned", field="phases", fix="set tune: true for at least one phase"
        )
    if isinstance(spec.plant, DevicePlantSpec):
        # checked when a session is created, not each time a stored spec is read: a session
        # stored under older rules stays readable, and its e-stop still reaches the plant
        problem = address_problem(spec.plant.address)
        if problem is not None:
            raise InvalidInputError(
                f"invalid session spec: plant.address: {problem}",
                field="plant.address",
                fix="give the address the device shows, e.g. ws://192.168.1.20:8765",
            )
    return spec


def spec_kind(spec: Mapping[str, Any], phase: str) -> StateKind:
    """The state kind of a phase of a stored spec (a SessionSpec's JSON)."""
    opt = (spec.get("phases") or {}).get(phase) or {}
    return state_kind(opt.get("features", DEFAULT_STATE_KIND))
