"""The state kinds by name (tuner.statekind.StateKind): the one place that lists them.

A session names a phase's kind once (PhaseOptions.features); everything after asks the
kind object. A new kind is one module and one line of STATE_KINDS.
"""

from __future__ import annotations

from tuner.harmonic_kind import HarmonicKind
from tuner.statekind import StateKind
from tuner.time_kind import TimeKind

STATE_KINDS: dict[str, StateKind] = {
    "time": TimeKind(),
    "harmonic": HarmonicKind(),
}
"""Every state kind by its name (the spec's PhaseOptions.features)."""

DEFAULT_STATE_KIND = "time"
"""The kind of a phase whose spec or stored row names none."""


class UnknownStateKindError(ValueError):
    """A name that is not in STATE_KINDS."""


def state_kind(name: str) -> StateKind:
    """The state kind called name (UnknownStateKindError when there is none)."""
    kind = STATE_KINDS.get(name)
    if kind is None:
        raise UnknownStateKindError(
            f"unknown state kind {name!r}: use one of {', '.join(STATE_KINDS)}"
        )
    return kind
