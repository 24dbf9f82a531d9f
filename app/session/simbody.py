"""A patient record mapped onto the simulated walker (patient data reaches the sim).

A simulated session for a patient walks the patient's sim preset (sim.patients.PRESETS) with
the record's body mass, height, prosthetic side and cadence in place of the preset's (the
preset still gives the gait style: variability, hip/knee/ankle reference shape, seed). The
mapping is frozen into the session spec at creation (SimPlantSpec.body), so a later edit of
the patient never changes a session's walker, and the form and report can say exactly what
walks. A record value outside the range the sim walks is refused, naming the range.
"""

from __future__ import annotations

from typing import Any

from app.errors import ConflictError, InvalidInputError
from app.session.specs import SessionSpec, SimBody, SimPlantSpec

BODY_FIELDS = ("body_mass_kg", "height_m", "side", "cadence_steps_per_min")
"""Patient record fields that replace the preset's (same names on sim.patients.Patient)."""


def body_of(preset: str, patient: dict[str, Any]) -> SimBody:
    """The walker's body for this patient: record values where given, else the preset's;
    ConflictError (409) naming the field when the sim cannot walk the record's value."""
    from sim.patients import PatientError, UnknownPatientError, get_patient, with_changes

    try:
        base = get_patient(preset)
    except UnknownPatientError as e:
        raise InvalidInputError(str(e), field="plant.preset", fix="use a listed preset") from None
    changes = {k: patient[k] for k in BODY_FIELDS if patient.get(k) is not None}
    try:
        walker = with_changes(base, **changes)
    except PatientError as e:  # the request is fine; the stored patient record conflicts
        raise ConflictError(
            f"the simulated walker cannot use this patient's body: {e}",
            field="plant.use_patient_body",
            fix="edit the patient, or untick 'walk the patient's body' to walk the preset as is",
        ) from None
    return SimBody(
        body_mass_kg=walker.body_mass_kg,
        height_m=walker.height_m,
        side=walker.side,
        cadence_steps_per_min=walker.cadence_steps_per_min,
        from_patient=sorted(changes),
    )


def with_patient_body(spec: SessionSpec, patient: dict[str, Any]) -> SessionSpec:
    """The spec with its sim body filled from the patient (unchanged for devices, for
    use_patient_body false, and when a body is already given)."""
    plant = spec.plant
    if not isinstance(plant, SimPlantSpec) or not plant.use_patient_body or plant.body:
        return spec
    body = body_of(plant.preset, patient)
    return spec.model_copy(update={"plant": plant.model_copy(update={"body": body})})


def describe_walker(plant: SimPlantSpec) -> str:
    """One line for the form and the report: which preset walks, with which body."""
    b = plant.body
    if b is None:
        return f"sim preset '{plant.preset}' as defined (the patient's body is not used)"
    names = {"body_mass_kg": "mass", "height_m": "height", "cadence_steps_per_min": "cadence"}
    given = ", ".join(names.get(f, f) for f in b.from_patient) or "none"
    return (
        f"sim preset '{plant.preset}' with {b.body_mass_kg:g} kg, {b.height_m:g} m, "
        f"{b.side} side, {b.cadence_steps_per_min:g} steps/min (from the patient: {given})"
    )
