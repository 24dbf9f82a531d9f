"""Body shapes of the sim walker for the 3D view, per patient preset (cached)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any


@lru_cache(maxsize=16)
def _geometry(preset: str) -> tuple[dict[str, Any], ...]:
    from sim.patients import get_patient
    from sim.plant import SimPlant

    plant = SimPlant(get_patient(preset))
    try:
        return tuple(plant.geometry())
    finally:
        plant.stop()


def walker_geometry(preset: str) -> list[dict[str, Any]]:
    """SimPlant.geometry() of a walker built for the preset (segment sizes scale with it)."""
    return list(_geometry(preset))
