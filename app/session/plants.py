"""The plant factory: a session spec's plant section -> a Plant.

kind "sim" builds sim.plant.SimPlant for the named patient preset, with the body frozen into
the spec at creation (app.session.simbody: the patient's mass, height, side and cadence) when
there is one; kind "device" connects
app.device.plant.DeviceLinkPlant to a prosthesis controller (or the emulator). Imports are
local so the app works without MuJoCo loaded until a simulated session starts.
"""

from __future__ import annotations

from typing import Any

from app.errors import InvalidInputError
from app.session.specs import DevicePlantSpec, SimPlantSpec
from plant.protocol import Plant


def make_plant(
    plant: SimPlantSpec | DevicePlantSpec,
    patient: dict[str, Any] | None = None,
    mode: str = "level",
    seed: int = 0,
    record_poses: bool = False,
) -> Plant:
    """Build the plant a session runs on; unknown presets give InvalidInputError.

    record_poses asks a sim plant for body poses per cycle (the 3D view); a device ignores it.
    """
    if isinstance(plant, SimPlantSpec):
        from sim.patients import UnknownPatientError, get_patient, with_changes
        from sim.plant import SimPlant

        try:
            person = get_patient(plant.preset)
        except UnknownPatientError as e:
            raise InvalidInputError(
                str(e), field="plant.preset", fix="use a listed preset"
            ) from None
        if plant.body is not None:
            person = with_changes(person, **plant.body.model_dump(exclude={"from_patient"}))
        return SimPlant(person, mode=mode, seed=seed, pace=plant.pace, record_poses=record_poses)
    from app.device.plant import DeviceLinkPlant

    return DeviceLinkPlant(plant.address, plant.pairing_key, timeout_s=plant.timeout_s)
