"""The clinical record of a patient: who walks on the knee, in the terms of a prosthetic chart.

The record is one object per patient (stored as ``patients.clinical_json``, migration 0005):

| field | values |
|---|---|
| age_years | whole years, 1-120 |
| sex | female, male, intersex, not_stated |
| amputation_level | transfemoral, knee_disarticulation, hip_disarticulation |
| etiology | vascular (diabetes included), trauma, cancer, infection, congenital, other |
| k_level | MFCL functional level K0-K4 (Medicare Functional Classification Level) |
| time_since_amputation_years | 0-110 years, at most age_years |
| residual_limb_length_cm | 0-60 cm (greater trochanter or perineum to the distal end) |
| socket | free text, at most 200 characters (design, material, fit) |
| suspension | suction, elevated_vacuum, pin_lock, lanyard, belt, osseointegration, other |
| knee_component, foot_component | free text, at most 200 characters (maker and model) |
| notes | free clinical text, at most 4000 characters |

Every field is optional; an unknown field, a value outside its range or of the wrong kind is
refused with InvalidInputError (422) naming the field (``clinical.<name>``) and the fix. A
record that contradicts itself (more years since the amputation than of age) is refused
with ConflictError (409), since no schema of a single field can say so.

The patient's free-form ``data`` object never holds what the record or the patient's own
fields hold: a key naming body mass, height, cadence or a clinical field (``mass_kg``,
``height_m``, ``age``, ...) is refused and names the field to use, so that no unchecked
-5 kg or 9 m can sit beside the validated ones.

What the simulated walker uses: body mass, height, side and cadence (app.session.simbody).
The MuJoCo walker is a transfemoral amputee with a fixed thigh length; age, sex, K-level,
etiology, residual-limb length, socket, suspension and components are not modelled by it.
describe_unmodelled() names the recorded ones, so that the form and the report say so.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from app.errors import ConflictError, InvalidInputError
from app.integers import integral

AMPUTATION_LEVELS = ("transfemoral", "knee_disarticulation", "hip_disarticulation")
SEXES = ("female", "male", "intersex", "not_stated")
ETIOLOGIES = ("vascular", "trauma", "cancer", "infection", "congenital", "other")
K_LEVELS = ("K0", "K1", "K2", "K3", "K4")
SUSPENSIONS = (
    "suction",
    "elevated_vacuum",
    "pin_lock",
    "lanyard",
    "belt",
    "osseointegration",
    "other",
)
K_LEVEL_MEANING = {
    "K0": "does not ambulate or transfer safely; a prosthesis does not improve mobility",
    "K1": "transfers and walks on level surfaces at a fixed cadence (household walker)",
    "K2": "walks with low-level barriers such as curbs and stairs (limited community walker)",
    "K3": "walks with variable cadence and most barriers (community walker)",
    "K4": "exceeds basic walking: high impact, stress or energy (child, active adult, athlete)",
}
"""MFCL functional levels, as a chart states them."""

LABELS = {
    "age_years": "age (years)",
    "sex": "sex",
    "amputation_level": "amputation level",
    "etiology": "etiology",
    "k_level": "K-level (MFCL)",
    "time_since_amputation_years": "time since amputation (years)",
    "residual_limb_length_cm": "residual-limb length (cm)",
    "socket": "socket",
    "suspension": "suspension",
    "knee_component": "knee component",
    "foot_component": "foot component",
    "notes": "clinical notes",
}
"""Each field's label with its unit, in display order (the report and the form)."""

Text = Field(None, max_length=200)


class ClinicalRecord(BaseModel):
    """The validated clinical record (see the module docstring for ranges and values)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    # the bounds before the validator, or the schema says "ge"/"le" for minimum/maximum
    age_years: Annotated[int, Field(ge=1, le=120), BeforeValidator(integral)] | None = Field(
        None, description="age in whole years"
    )
    sex: Literal["female", "male", "intersex", "not_stated"] | None = None
    amputation_level: (
        Literal["transfemoral", "knee_disarticulation", "hip_disarticulation"] | None
    ) = None
    etiology: Literal["vascular", "trauma", "cancer", "infection", "congenital", "other"] | None = (
        None
    )
    k_level: Literal["K0", "K1", "K2", "K3", "K4"] | None = Field(
        None, description="MFCL functional level"
    )
    time_since_amputation_years: float | None = Field(
        None, ge=0.0, le=110.0, allow_inf_nan=False, description="years since the amputation"
    )
    residual_limb_length_cm: float | None = Field(
        None, ge=0.0, le=60.0, allow_inf_nan=False, description="residual-limb length in cm"
    )
    socket: str | None = Text
    suspension: (
        Literal[
            "suction", "elevated_vacuum", "pin_lock", "lanyard", "belt", "osseointegration",
            "other",
        ]
        | None
    ) = None  # fmt: skip
    knee_component: str | None = Text
    foot_component: str | None = Text
    notes: str | None = Field(None, max_length=4000)


_FIXES = {
    "age_years": "give whole years from 1 to 120",
    "sex": f"use one of {', '.join(SEXES)}",
    "amputation_level": f"use one of {', '.join(AMPUTATION_LEVELS)}",
    "etiology": f"use one of {', '.join(ETIOLOGIES)}",
    "k_level": f"use one of {', '.join(K_LEVELS)} (MFCL)",
    "time_since_amputation_years": "give years from 0 to 110, at most the age",
    "residual_limb_length_cm": "give centimetres from 0 to 60",
    "socket": "write at most 200 characters",
    "suspension": f"use one of {', '.join(SUSPENSIONS)}",
    "knee_component": "write at most 200 characters",
    "foot_component": "write at most 200 characters",
    "notes": "write at most 4000 characters",
}

DATA_ALIASES = {
    "mass": "body_mass_kg",
    "mass_kg": "body_mass_kg",
    "weight": "body_mass_kg",
    "weight_kg": "body_mass_kg",
    "body_mass": "body_mass_kg",
    "body_mass_kg": "body_mass_kg",
    "height": "height_m",
    "height_m": "height_m",
    "height_cm": "height_m",
    "cadence": "cadence_steps_per_min",
    "cadence_steps_per_min": "cadence_steps_per_min",
    "age": "clinical.age_years",
    "sex": "clinical.sex",
    "k_level": "clinical.k_level",
    "amputation_level": "clinical.amputation_level",
    **{name: f"clinical.{name}" for name in LABELS},
}
"""Keys of the free-form data object that name a validated field, and that field (the
OpenAPI schema lists them as names the object refuses)."""


def check_clinical(value: Any) -> dict[str, Any]:
    """The record with its given fields only (JSON-ready), or InvalidInputError naming the
    first bad field as ``clinical.<name>`` with its fix."""
    if not isinstance(value, dict):
        raise InvalidInputError(
            "the clinical record must be an object", field="clinical", fix="send {} or fields"
        )
    try:
        record = ClinicalRecord.model_validate(value)
    except ValidationError as e:
        err = e.errors()[0]
        loc = [str(p) for p in err["loc"]]
        name = loc[0] if loc else "clinical"
        if err["type"] == "extra_forbidden":
            raise InvalidInputError(
                f"the clinical record has no field {name!r}",
                field=f"clinical.{name}",
                fix=f"use only {', '.join(LABELS)}",
            ) from None
        shown = str(value.get(name))[:40] if name in value else "the value"
        message = err["msg"].removeprefix("Value error, ")
        raise InvalidInputError(
            f"clinical.{name}={shown}: {message}",
            field=f"clinical.{name}",
            fix=_FIXES.get(name, "correct the value"),
        ) from None
    age, since = record.age_years, record.time_since_amputation_years
    if age is not None and since is not None and since > age:
        raise ConflictError(
            f"clinical.time_since_amputation_years={since:g} is more than "
            f"age_years={age}: the amputation cannot predate birth",
            field="clinical.time_since_amputation_years",
            fix="correct the age or the time since amputation",
        )
    out = record.model_dump(exclude_none=True)
    for key in ("socket", "knee_component", "foot_component", "notes"):
        if key in out:
            out[key] = out[key].strip()
            if not out[key]:
                del out[key]
    return out


def check_data_keys(data: dict[str, Any]) -> None:
    """Refuse top-level keys of the free-form data object that duplicate a validated field."""
    for key in data:
        target = DATA_ALIASES.get(key)
        if target is not None:
            raise InvalidInputError(
                f"data.{key} duplicates the patient's field {target}, where it is checked "
                "against human ranges",
                field=f"data.{key}",
                fix=f"send it as the field {target} instead",
            )


def describe_unmodelled(record: dict[str, Any]) -> list[str]:
    """Labels of the recorded clinical fields that the simulated walker does not model
    (all of them: see the module docstring)."""
    return [LABELS[k] for k in LABELS if record.get(k) not in (None, "")]


def display_rows(record: dict[str, Any]) -> list[tuple[str, str]]:
    """(label, value) per recorded field in display order, values as a chart writes them."""
    rows = []
    for key, label in LABELS.items():
        v = record.get(key)
        if v is None or v == "":
            continue
        if key == "k_level":
            text = f"{v}: {K_LEVEL_MEANING[v]}"
        elif isinstance(v, float):
            text = f"{v:g}"
        else:
            text = str(v).replace("_", " ")
        rows.append((label, text))
    return rows
