"""Body shapes of the sim walker for the 3D view, per preset and body (cached)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from app.session.plants import make_plant
from app.session.specs import SimPlantSpec


@lru_cache(maxsize=16)
def _geometry(spec_json: str) -> tuple[dict[str, Any], ...]:
    plant: Any = make_plant(SimPlantSpec.model_validate_json(spec_json))
    try:
        return tuple(plant.geometry())
    finally:
        plant.stop()


def walker_geometry(spec: SimPlantSpec) -> list[dict[str, Any]]:
    """SimPlant.geometry() of the walker the spec builds (segment sizes scale with its
    height and mass; the patient's body when the spec carries one)."""
    return list(_geometry(spec.model_copy(update={"pace": None}).model_dump_json()))
