"""The 12 impedance parameters (4 phases x K, theta_e, C) in protocol units, and bounds.

Units: K in Nm/deg, theta_e in deg, C in Nm s/deg (docs/device-protocol.md). The agent
checks every received set against its own declared bounds, whatever the client did.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from osl_agent.units import SdkImpedance, to_sdk
from osl_agent.wire import PARAM_NAMES, PHASES

Row = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Params:
    """One impedance set: rows in PHASES order, each (K Nm/deg, theta_e deg, C Nm s/deg)."""

    rows: tuple[Row, Row, Row, Row]

    @classmethod
    def from_wire(cls, m: Mapping[str, Mapping[str, Any]]) -> Params:
        """From a validated protocol `params` object (wire.check_params_field)."""
        rows = tuple(tuple(float(m[p][k]) for k in PARAM_NAMES) for p in PHASES)
        return cls(rows=rows)  # type: ignore[arg-type]

    def to_wire(self) -> dict[str, dict[str, float]]:
        return {
            p: dict(zip(PARAM_NAMES, r, strict=True))
            for p, r in zip(PHASES, self.rows, strict=True)
        }

    def sdk(self, phase: int) -> SdkImpedance:
        """Phase `phase` (0..3) in the SDK's units (Nm/rad, rad, Nm s/rad)."""
        return to_sdk(*self.rows[phase])


@dataclass(frozen=True, slots=True)
class Bounds:
    """Inclusive [lower, upper] per phase and parameter, in protocol units."""

    lower: Params
    upper: Params

    @classmethod
    def from_wire(cls, m: Mapping[str, Mapping[str, Any]]) -> Bounds:
        lo = {p: {k: m[p][k][0] for k in PARAM_NAMES} for p in PHASES}
        hi = {p: {k: m[p][k][1] for k in PARAM_NAMES} for p in PHASES}
        b = cls(lower=Params.from_wire(lo), upper=Params.from_wire(hi))
        for i, p in enumerate(PHASES):
            for j, k in enumerate(PARAM_NAMES):
                if not b.lower.rows[i][j] <= b.upper.rows[i][j]:
                    raise ValueError(f"bounds {p}.{k}: lower above upper")
        return b

    def to_wire(self) -> dict[str, dict[str, list[float]]]:
        return {
            p: {
                k: [self.lower.rows[i][j], self.upper.rows[i][j]] for j, k in enumerate(PARAM_NAMES)
            }
            for i, p in enumerate(PHASES)
        }

    def violations(self, params: Params) -> list[str]:
        """One message per value outside its range (or not finite), naming field and range."""
        out = []
        for i, p in enumerate(PHASES):
            for j, k in enumerate(PARAM_NAMES):
                v, lo, hi = params.rows[i][j], self.lower.rows[i][j], self.upper.rows[i][j]
                if not (math.isfinite(v) and lo <= v <= hi):
                    out.append(f"{p}.{k}={_real(v)} outside [{_real(lo)}, {_real(hi)}]")
        return out


def _real(x: float) -> str:
    """x in shortest round-trip form without a trailing ".0" (56.000001 stays visible next to a
    bound of 56, which `:g` would print as 56 too)."""
    return repr(float(x)).removesuffix(".0")
