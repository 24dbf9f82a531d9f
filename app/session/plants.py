"""The plant factory: a session spec's plant section -> a Plant.

kind "sim" builds sim.plant.SimPlant for the named patient preset, with the body frozen into
the spec at creation (app.session.simbody: the patient's mass, height, side and cadence) when
there is one; kind "device" connects
app.device.plant.DeviceLinkPlant to a prosthesis controller (or the emulator). Imports are
local so the app works without MuJoCo loaded until a simulated session starts.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from app.errors import InvalidInputError
from app.session.specs import DevicePlantSpec, SimPlantSpec
from plant.protocol import Plant
from plant.types import ParamBounds

PlantSpec = SimPlantSpec | DevicePlantSpec
PlantFactory = Callable[[PlantSpec, dict[str, Any], str, int, str], Plant]
"""(plant spec, patient row, mode, seed, session id) -> Plant; make_plant is the default."""
PlantBounds = Callable[[PlantSpec], ParamBounds | None]
"""plant spec -> the bounds its plant declares, when known before it is built."""


def bounds_for(plant: PlantSpec) -> ParamBounds | None:
    """The parameter bounds a plant of this spec declares, when they are known before it is
    built: a sim plant's are the sim's DEFAULT_BOUNDS; a device declares its own only once
    connected (None here; start() checks them against describe())."""
    if isinstance(plant, SimPlantSpec):
        from sim.params import DEFAULT_BOUNDS

        return DEFAULT_BOUNDS
    return None


def make_plant(
    plant: PlantSpec,
    patient: dict[str, Any] | None = None,
    mode: str = "level",
    seed: int = 0,
    session_id: str = "",
    record_poses: bool = False,
) -> Plant:
    """Build the plant a session runs on; unknown presets give InvalidInputError.

    session_id names the session the plant serves (a factory may use it, e.g. the 3D view's
    pose tap); record_poses asks a sim plant for body poses per cycle; a device ignores both.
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
