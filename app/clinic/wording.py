"""Plain language for clinicians: phase names, option explanations, the state of a
phase against its target, and event texts.

The tuner's own messages (app.session.decide, tuner.online) stay in the log as written (they
are exact); clinician_text() gives the sentence shown beside them in the dashboard and the
report. The browser receives these tables from GET /api/catalog, so this module is the one
source of the wording.
"""

from __future__ import annotations

import re

from app.paramtext import values_part
from tuner.state_registry import STATE_KINDS

PHASE_NAMES = {
    "STF": "stance flexion",
    "STE": "stance extension",
    "SWF": "swing flexion",
    "SWE": "swing extension",
}
"""The four FSM phases by their codes."""

OPTION_TEXT = {
    "features": {name: kind.plain for name, kind in STATE_KINDS.items()},
    "initial_policy": {
        "zero": "start with no knowledge: the first changes are exploration",
        "pretrained": "start from a policy learned offline from earlier sessions",
    },
    "mode": {
        "level": "level walking",
        "ramp_up": "walking up a 5 deg ramp",
        "ramp_down": "walking down a 5 deg ramp",
    },
}
"""One-line explanations of the new-session options."""

STATUS_TEXT = {
    "learning": "learning: the tuner explores and improves its policy",
    "deployed": "deployed: learning paused, the learned policy acts",
    "success": "in target 8 of the last 10 updates: parameters held",
    "reset": "safety reset: this phase's parameters back to the safe set",
    "fixed": "not tuned: parameters fixed",
}


def phase_label(code: str | None) -> str:
    """'STF (stance flexion)', or '' for no phase."""
    if not code:
        return ""
    name = PHASE_NAMES.get(code)
    return f"{code} ({name})" if name else code


EXTENSION_PHASES = ("STE", "SWE")
"""Phases judged at their fullest extension (tuner.features.EXTREMUM_KIND 'min'): a positive
error there means the knee stays more bent than the target, not "too much flexion"."""


def target_text(
    peak_error_deg: float | None,
    time_error_pct: float | None,
    peak_tol_deg: float,
    time_tol_pct: float,
    phase: str | None = None,
) -> str:
    """'in target', or 'out by X deg' / 'late by X % of the cycle' beyond the target box, in
    the words of the phase's extremum (static/js/dom.js targetText says the same)."""
    if peak_error_deg is None or time_error_pct is None:
        return "no data yet"
    parts = []
    extension = phase in EXTENSION_PHASES
    over = abs(peak_error_deg) - peak_tol_deg
    if over > 0:
        if extension:
            parts.append(
                f"does not straighten enough: {over:.1f} deg more bent than the target"
                if peak_error_deg > 0
                else f"straightens too far: {over:.1f} deg beyond the target"
            )
        else:
            more = "too much" if peak_error_deg > 0 else "too little"
            parts.append(f"{more} flexion: out by {over:.1f} deg")
    late = abs(time_error_pct) - time_tol_pct
    if late > 0:
        what = "fullest extension" if extension else ("flexion peak" if phase else "peak")
        parts.append(
            f"{what} {'late' if time_error_pct > 0 else 'early'} by {late:.1f} % of the cycle"
        )
    return "in target" if not parts else "; ".join(parts)


NEAR_LIMIT_FRACTION = 0.02
"""A value within this fraction of its range from a bound is 'near' it (the report's limit
table, app.report.data.limit_history; static/js/dom.js limitText uses the same)."""


def _reason(decision: str) -> str:
    d = decision.lower()
    if "slope" in d and "below zero" in d:
        return "its cost is steadily falling"
    if "mean cost" in d and "<" in d:
        return "its cost is already low"
    if "safety reset" in d:
        return "after a safety reset"
    if "outside the target set" in d:
        m = re.search(r"for (\d+) updates", d)
        n = m.group(1) if m else "many"
        return f"the learned policy kept it out of target for {n} updates"
    if "no longer decreasing" in d:
        return "its cost stopped falling"
    return decision


EVENT_TEXT = {
    "phase_success": "{ph} is in target in 8 of the last 10 updates",
    "safety_reset": "{ph}: safety limit passed, {detail}",
    "estop": "EMERGENCY STOP{who}: the knee holds its safe parameters and does not walk until "
    "a clinician releases it; the session has ended",
    "deployed": "{message}{who}",
    "estop_confirmed": "the knee confirmed the emergency stop: it is latched on its safe "
    "parameters",
    "estop_released": "emergency stop released{who}: the knee is on its safe parameters again",
    "device_fault": "the knee reported a fault: {detail}",
    "storage_full": "the disk is full: tuning paused, nothing lost; free space, then press Resume",
    "implausible_cycle": "a gait cycle was not used for learning (implausible): {detail}",
    "override": "parameters set by hand{who}",
    "rejected": "proposal rejected{who}: the current parameters stay",
    "link_lost": "connection to the knee lost: tuning paused until it is back",
    "link_restored": "connection to the knee is back: parameters sent again, tuning continues",
    "fault": "the knee or the walk reported a problem: {detail}",
    "succeeded": "tuning done: {message}",
    "failed": "session ended without success: {detail}",
    "interrupted": "the server stopped during the session: press Resume to continue",
    **dict.fromkeys(
        ("started", "resumed", "paused", "stopped", "resumed_after_crash", "twin_ready"),
        "{message}{who}",
    ),
}
"""The sentence for an event kind: {ph} its phase ('STF (stance flexion)'), {who} ' by <user>'
for a clinician's action, {message} the engine's message, {detail} what follows its first ': '.
clinician_text() words the kinds whose sentence depends on the message itself."""


def clinician_text(kind: str, phase: str | None, message: str, actor: str = "") -> str:
    """The sentence a clinician reads for one event (kinds of docs/dev/stream-messages.md)."""
    ph = phase_label(phase)
    who = f" by {actor}" if actor and actor not in ("tuner", "system", "plant") else ""
    if kind == "early_stop":
        return f"learning paused for {ph}: {_reason(message.split(': ', 1)[-1])}"
    if kind == "learning_reactivated":
        return f"learning resumed for {ph}: {_reason(message.split(': ', 1)[-1])}"
    if kind == "policy_update":
        m = re.search(r"(\d+)\s*$", message)
        return f"{ph}: the tuner improved its policy" + (f" (#{m.group(1)})" if m else "")
    values = values_part(message)
    if kind == "safety_reset":
        m = re.search(
            r"peak error ([+-][\d.]+) deg beyond the ([\d.]+) deg safety bound: (.+?) went back",
            message,
        )
        if m:
            return (
                f"{ph} bent {m.group(1)} deg off target, beyond the {m.group(2)} deg safety "
                f"limit: {m.group(3)} went back to the safe set"
                + (f" ({values})" if values else " (no value changed)")
            )
    if kind == "approved":
        return (
            f"proposal approved{who}"
            + (" with edits" if "edited" in message else "")
            + (" (approve mode turned off)" if "turned off" in message else "")
            + (f": {values}" if values else "")
        )
    text = EVENT_TEXT.get(kind)
    if text is None:
        return message
    out = text.format(ph=ph, who=who, message=message, detail=message.split(": ", 1)[-1])
    if values and values not in out:
        out += f": {values}"
    return out
