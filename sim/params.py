"""Declared parameter bounds of the simulated knee, its start set and a near-target set.

Units: K in Nm/deg, theta_e in deg, C in Nm s/deg. The bounds are ranges that walked when
varied one phase at a time (docs/sim.md); the start set walks with peak errors of several
degrees; the near-target set puts every peak within the PICE target set of the default
patient's targets, showing that the tuning problem has a solution in this model.
"""

from __future__ import annotations

from typing import Final

from sim.gait import ImpedanceParams, ParamBounds

DEFAULT_BOUNDS: Final[ParamBounds] = ParamBounds(
    lower=((0.5, -5.0, 0.0), (0.5, -5.0, 0.0), (0.05, 35.0, 0.0), (0.05, -10.0, 0.0)),
    upper=((14.0, 25.0, 0.3), (14.0, 20.0, 0.3), (0.6, 80.0, 0.08), (1.5, 20.0, 0.08)),
)
"""Inclusive bounds per phase (STF, STE, SWF, SWE) x (K Nm/deg, theta_e deg, C Nm s/deg)."""

START_PARAMS: Final[ImpedanceParams] = ImpedanceParams.from_array(
    [[4.0, 5.0, 0.06], [4.0, 6.0, 0.06], [0.35, 60.0, 0.012], [0.35, 4.0, 0.03]]
)
"""Known-safe start set (also the plant's safe_params)."""

NEAR_TARGET_PARAMS: Final[ImpedanceParams] = ImpedanceParams.from_array(
    [[3.0, 15.0, 0.06], [4.0, 7.0, 0.06], [0.35, 50.0, 0.015], [0.3, 4.0, 0.055]]
)
"""A set whose peaks lie inside the target set for the default patient."""
