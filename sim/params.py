"""Declared parameter bounds of the simulated knee, its start set and a near-target set.

Units: K in Nm/deg, theta_e in deg, C in Nm s/deg. The bounds are ranges that walked
(docs/dev/sim.md: each parameter swept alone, and random sets drawn inside the box); the start
set walks with peak errors of several degrees (about -4, -4, +4, -3 deg on the default
patient); the near-target set puts every peak within 0.5 deg and every peak time within
2 % of the cycle of the Bovi 2011 targets on the default patient, showing that the tuning
problem has a solution in this model.
"""

from __future__ import annotations

from typing import Final

from plant.types import ImpedanceParams, ParamBounds

DEFAULT_BOUNDS: Final[ParamBounds] = ParamBounds(
    lower=((2.0, 0.0, 0.01), (2.0, 2.0, 0.01), (0.15, 42.0, 0.005), (0.4, 4.0, 0.03)),
    upper=((12.0, 22.0, 0.2), (10.0, 22.0, 0.2), (0.55, 68.0, 0.045), (1.3, 20.0, 0.16)),
)
"""Inclusive bounds per phase (STF, STE, SWF, SWE) x (K Nm/deg, theta_e deg, C Nm s/deg)."""

START_PARAMS: Final[ImpedanceParams] = ImpedanceParams.from_array(
    [[5.0, 7.5, 0.06], [4.0, 10.0, 0.06], [0.35, 55.0, 0.015], [0.8, 10.0, 0.08]]
)
"""Known-safe start set (also the plant's safe_params). STF K is 5, not 6: with a stiffer
STF spring and theta_e below about 7 deg the heel-strike bump becomes the stance maximum and
the STF peak time jumps from about 13 % to 5.5 % of the cycle (docs/dev/sim.md); at K 5 that
edge lies at theta_e 5-6, about 2 deg below the start."""

NEAR_TARGET_PARAMS: Final[ImpedanceParams] = ImpedanceParams.from_array(
    [[5.0, 10.6, 0.06], [4.0, 13.0, 0.06], [0.35, 49.5, 0.015], [0.8, 13.6, 0.08]]
)
"""A set whose peaks lie inside the PICE target set for the default patient."""
