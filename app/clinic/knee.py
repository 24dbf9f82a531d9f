"""What the plant reports the knee holds after a session, from the session's events (the
session view, the report and the visit comparison read it here; docs/dev/app.md "Deploying the
result")."""

from __future__ import annotations

from typing import Any, Final

from app.paramtext import params_text
from app.storage.store import Store
from plant.types import ImpedanceParams

CHOICES: Final[dict[str, str]] = {
    "tuned": "tuned set",
    "best": "best set seen",
    "start": "starting set",
}
"""Choice -> how the clinician reads it."""
LASTS: Final[dict[str, str]] = {
    "everyday": "stored on the knee as its everyday set: it walks on it after every power-up",
    "until_power_off": "this knee cannot store an everyday set: the set lasts until the knee "
    "is switched off (it then starts on its safe set)",
    "simulation": "the simulated knee holds it; the next simulated visit of this patient "
    "starts from it",
}
"""How long a deployed set lasts, by what the plant can do."""


KNEE_EVENTS: Final[tuple[str, ...]] = (
    "stopped", "failed", "succeeded", "estop", "estop_released", "deployed",
)  # fmt: skip
"""Events whose details.knee_params record what the plant reported it holds."""
_KNEE_WORDS: Final[dict[str, str]] = {
    "stopped": "the set in force at the stop (the knee keeps walking on it)",
    "succeeded": "the tuned set at the success (the knee keeps walking on it)",
    "failed": "its safe set (failure cleanup)",
    "estop": "its safe set, latched by the emergency stop",
    "estop_released": "its safe set (emergency stop released)",
}


def knee_record(store: Store, sid: str) -> dict[str, Any] | None:
    """What the plant last reported it holds for this session: {kind, knee_params, actor,
    choice, lasts, text} from the last of KNEE_EVENTS, or None before any."""
    marks = ", ".join("?" for _ in KNEE_EVENTS)
    rows = store.rows(
        f"SELECT kind, actor, details_json FROM events WHERE session_id = ? AND kind IN "
        f"({marks}) ORDER BY id DESC LIMIT 1",
        (sid, *KNEE_EVENTS),
    )
    if not rows:
        return None
    d = rows[0].get("details") or {}
    knee = d.get("knee_params")
    if not isinstance(knee, dict):
        return None
    kind = rows[0]["kind"]
    if kind == "deployed":
        label = CHOICES.get(str(d.get("choice")), "chosen set")
        what = f"the {label}, deployed by {rows[0]['actor']}; {LASTS.get(str(d.get('lasts')), '')}"
    else:
        what = _KNEE_WORDS[kind]
    return {
        "kind": kind,
        "knee_params": knee,
        "actor": rows[0]["actor"],
        "choice": d.get("choice"),
        "lasts": d.get("lasts"),
        "text": f"{what}: {params_text(ImpedanceParams.from_mapping(knee))}",
    }
