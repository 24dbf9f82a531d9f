"""One-at-a-time sensitivity of the four peak angles to the 12 impedance parameters.

For each parameter, walk n cycles at value x (1 - rel) and x (1 + rel) (clamped to the
bounds), average the per-phase peaks of the unflagged cycles and report the change against
the base set. The authority of a phase is the largest |change| of its own peak over its own
three parameters; coupling is the change of the other phases' peaks. `python -m sim
sensitivity` prints the table used in docs/dev/sim.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from plant.types import PARAM_NAMES, PHASES, ImpedanceParams
from sim.params import DEFAULT_BOUNDS
from sim.patients import Patient
from sim.peaks import mean_peaks
from sim.plant import SimPlant


@dataclass(frozen=True)
class Sensitivity:
    """Base peaks and peak changes (deg) for -rel and +rel of each parameter.

    minus/plus: (4 phases x 3 params, 4 peaks) arrays; row = phase * 3 + param.
    """

    base_angle_deg: NDArray[np.float64]
    base_time_frac: NDArray[np.float64]
    minus: NDArray[np.float64]
    plus: NDArray[np.float64]
    values: NDArray[np.float64]
    rel: float

    def authority_deg(self) -> NDArray[np.float64]:
        """Per phase, the largest |own-peak change| over its own parameters (deg)."""
        out = np.zeros(4)
        for p in range(4):
            rows = slice(3 * p, 3 * p + 3)
            out[p] = np.nanmax(np.abs(np.r_[self.minus[rows, p], self.plus[rows, p]]))
        return out

    def table_markdown(self) -> str:
        """The sensitivity table as GitHub markdown."""
        lines = [
            f"| parameter | value | {' | '.join(f'd{p} -/+{self.rel:.0%}' for p in PHASES)} |",
            "|---" * 6 + "|",
        ]
        for p in range(4):
            for j in range(3):
                r = 3 * p + j
                cells = [f"{self.minus[r, q]:+.2f} / {self.plus[r, q]:+.2f}" for q in range(4)]
                cells[p] = f"**{cells[p]}**"
                lines.append(
                    f"| {PHASES[p]}.{PARAM_NAMES[j]} | {self.values[p, j]:g} | "
                    + " | ".join(cells)
                    + " |"
                )
        return "\n".join(lines)


def _peaks(
    patient: Patient, params: ImpedanceParams, n: int, seed: int, mode: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    plant = SimPlant(patient, mode=mode, seed=seed)
    plant.apply(params)
    plant.walk(2)  # let the new parameters settle
    return mean_peaks(plant.walk(n))


def sensitivity(
    patient: Patient,
    params: ImpedanceParams,
    n_cycles: int = 12,
    rel: float = 0.2,
    seed: int = 0,
    mode: str = "level",
) -> Sensitivity:
    """Walk the base set and +/- rel of each of the 12 parameters (see module docstring)."""
    base_a, base_t = _peaks(patient, params, n_cycles, seed, mode)
    vals = params.to_array()
    minus = np.full((12, 4), np.nan)
    plus = np.full((12, 4), np.nan)
    for p in range(4):
        for j in range(3):
            for sign, out in ((-1.0, minus), (1.0, plus)):
                a = vals.copy()
                a[p, j] = vals[p, j] * (1.0 + sign * rel)
                trial = DEFAULT_BOUNDS.clamp(ImpedanceParams.from_array(a))
                pk, _ = _peaks(patient, trial, n_cycles, seed, mode)
                out[3 * p + j] = pk - base_a
    return Sensitivity(base_a, base_t, minus, plus, vals, rel)
