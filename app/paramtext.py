"""Parameter values in words: every event or message that names parameters lists the phases and
values it changed (docs/dev/app.md "Words equal state").

A change reads `STF K 11.870 -> 5.000 Nm/deg, θe 15.00 -> 11.00 deg; SWE C 0.0550 -> 0.0400
Nm s/deg`; a whole set reads `STF K 4.000 Nm/deg, θe 11.00 deg, C 0.0600 Nm s/deg; STE ...`.
Values are rounded to DECIMALS (K to 0.001 Nm/deg, θe to 0.01 deg, C to 0.0001 Nm s/deg), the
resolution the dashboard shows; a value counts as changed when it moved by more than half of
that step. parse_values() reads either form back (the tests compare it with what the plant
received).
"""

from __future__ import annotations

import re
from typing import Final

from plant.types import PARAM_NAMES, PHASES, ImpedanceParams

SYMBOLS: Final[dict[str, str]] = {
    "k_nm_per_deg": "K",
    "theta_e_deg": "θe",
    "c_nms_per_deg": "C",
}
"""The clinician's symbol of each parameter."""
UNITS: Final[dict[str, str]] = {
    "k_nm_per_deg": "Nm/deg",
    "theta_e_deg": "deg",
    "c_nms_per_deg": "Nm s/deg",
}
DECIMALS: Final[dict[str, int]] = {"k_nm_per_deg": 3, "theta_e_deg": 2, "c_nms_per_deg": 4}
"""Decimals shown per parameter: the resolution of every text."""
ARROW: Final[str] = " -> "

Change = tuple[str, str, float, float]
"""(phase, parameter name, old value, new value)."""


def _num(name: str, v: float) -> str:
    return f"{v:.{DECIMALS[name]}f}"


def changes(
    before: ImpedanceParams, after: ImpedanceParams, phases: tuple[str, ...] | list[str] = PHASES
) -> list[Change]:
    """The values of `phases` that differ at the shown resolution (PHASES order)."""
    out: list[Change] = []
    for p in (q for q in PHASES if q in phases):
        for name, old, new in zip(
            PARAM_NAMES, before[p].as_tuple(), after[p].as_tuple(), strict=True
        ):
            if abs(new - old) > 0.5 * 10.0 ** -DECIMALS[name]:
                out.append((p, name, float(old), float(new)))
    return out


def changes_text(
    before: ImpedanceParams, after: ImpedanceParams, phases: tuple[str, ...] | list[str] = PHASES
) -> str:
    """'STF K 11.870 -> 5.000 Nm/deg, θe 15.00 -> 11.00 deg; SWE ...' (only `phases`), or
    'no value changed'."""
    by_phase: dict[str, list[str]] = {}
    for p, name, old, new in changes(before, after, phases):
        by_phase.setdefault(p, []).append(
            f"{SYMBOLS[name]} {_num(name, old)}{ARROW}{_num(name, new)} {UNITS[name]}"
        )
    if not by_phase:
        return "no value changed"
    return "; ".join(f"{p} {', '.join(items)}" for p, items in by_phase.items())


def changes_map(
    before: ImpedanceParams, after: ImpedanceParams
) -> dict[str, dict[str, list[float]]]:
    """The changes as {phase: {parameter: [old, new]}} (event details)."""
    out: dict[str, dict[str, list[float]]] = {}
    for p, name, old, new in changes(before, after):
        out.setdefault(p, {})[name] = [old, new]
    return out


def params_text(params: ImpedanceParams, phases: tuple[str, ...] | list[str] = PHASES) -> str:
    """'STF K 4.000 Nm/deg, θe 11.00 deg, C 0.0600 Nm s/deg; STE ...' for the given phases."""
    return "; ".join(
        f"{p} "
        + ", ".join(
            f"{SYMBOLS[n]} {_num(n, v)} {UNITS[n]}"
            for n, v in zip(PARAM_NAMES, params[p].as_tuple(), strict=True)
        )
        for p in phases
    )


_PHASE_RE = re.compile(r"\b(STF|STE|SWF|SWE) (?=K |θe |C )")


def values_part(message: str) -> str:
    """The part of a message that lists values (from its first 'PHASE K|θe|C'), or ''."""
    m = _PHASE_RE.search(message)
    return message[m.start() :] if m else ""
