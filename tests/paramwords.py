"""Read parameter values back out of the texts app.paramtext writes, as a reader would.

The tests that hold the words equal to the state (what a clinician reads against what the
session stored) parse with this, not with the product's own code.
"""

from __future__ import annotations

import re
from typing import Final

from app.paramtext import ARROW, SYMBOLS

_PHASE_RE = re.compile(r"\b(STF|STE|SWF|SWE) (?=K |θe |C )")
_VALUE_RE = re.compile(
    r"(K|θe|C) (-?\d+(?:\.\d+)?)(?:"
    + re.escape(ARROW)
    + r"(-?\d+(?:\.\d+)?))? (?:Nm/deg|deg|Nm s/deg)"
)
_BY_SYMBOL: Final[dict[str, str]] = {v: k for k, v in SYMBOLS.items()}


def parse_values(text: str) -> dict[str, dict[str, float]]:
    """{phase: {parameter: value}} named in a text of app.paramtext (the new value of a
    change); {} when the text names none."""
    out: dict[str, dict[str, float]] = {}
    starts = list(_PHASE_RE.finditer(text))
    for i, m in enumerate(starts):
        end = starts[i + 1].start() if i + 1 < len(starts) else len(text)
        for v in _VALUE_RE.finditer(text, m.end(), end):
            new = v.group(3) if v.group(3) is not None else v.group(2)
            out.setdefault(m.group(1), {})[_BY_SYMBOL[v.group(1)]] = float(new)
    return out
