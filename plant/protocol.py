"""The Plant interface: the only way the session engine talks to a prosthesis or a simulation."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from plant.types import GaitCycle, ImpedanceParams, PlantDescription


@runtime_checkable
class Plant(Protocol):
    """A prosthesis (real over the device link, or simulated) under FSM impedance control.

    apply() validates against describe().bounds first and raises OutOfBoundsError without
    applying anything when a parameter is outside; out-of-bounds values never reach hardware.
    """

    def describe(self) -> PlantDescription: ...

    def apply(self, params: ImpedanceParams) -> None: ...

    def walk(self, n_cycles: int) -> list[GaitCycle]: ...

    def reset_to_safe(self) -> None: ...

    def stop(self) -> None: ...


def is_linked(plant: Plant) -> bool:
    """True unless the plant exposes is_linked() and it says the link is down."""
    probe = getattr(plant, "is_linked", None)
    return bool(probe()) if callable(probe) else True
