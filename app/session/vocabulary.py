"""The vocabularies of a session: its states and the kinds of its events.

One StrEnum each: the engine, the manager, the records and the stored rows use these values;
docs/dev/stream-messages.md lists them and tests/app/session/test_vocabulary.py checks that the doc,
the UI and every event the code can record agree with these enums. A StrEnum member is its
string, so stored rows and JSON carry plain strings.
"""

from __future__ import annotations

from enum import StrEnum


class SessionState(StrEnum):
    """Where a session is in its life. ENDED states are final."""

    CREATED = "created"
    RUNNING = "running"
    PAUSED = "paused"
    SUCCEEDED = "succeeded"
    STOPPED = "stopped"
    FAILED = "failed"
    INTERRUPTED = "interrupted"  # the process ended during the session: resumable
    ESTOPPED = "estopped"  # ended by an emergency stop; the knee latched until released


ACTIVE_STATES = frozenset({SessionState.RUNNING, SessionState.PAUSED})
ENDED_STATES = frozenset(
    {SessionState.SUCCEEDED, SessionState.STOPPED, SessionState.FAILED, SessionState.ESTOPPED}
)


class EventKind(StrEnum):
    """What an event row (and the published `event` message) records."""

    STARTED = "started"
    PAUSED = "paused"
    RESUMED = "resumed"
    STOPPED = "stopped"
    ESTOP = "estop"
    ESTOP_CONFIRMED = "estop_confirmed"
    ESTOP_RELEASED = "estop_released"
    DEPLOYED = "deployed"  # the clinician chose what the knee keeps after the end
    SAFETY_RESET = "safety_reset"
    POLICY_UPDATE = "policy_update"
    EARLY_STOP = "early_stop"
    LEARNING_REACTIVATED = "learning_reactivated"
    PHASE_SUCCESS = "phase_success"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    OVERRIDE = "override"
    APPROVED = "approved"
    REJECTED = "rejected"
    LINK_LOST = "link_lost"
    LINK_RESTORED = "link_restored"
    FAULT = "fault"
    DEVICE_FAULT = "device_fault"
    IMPLAUSIBLE_CYCLE = "implausible_cycle"
    STORAGE_FULL = "storage_full"  # a commit failed for a full disk: paused, retried on resume
    INTERRUPTED = "interrupted"
    RESUMED_AFTER_CRASH = "resumed_after_crash"
    OUT_OF_REACH = "out_of_reach"  # a target feature the session's evidence says cannot be met
    TARGET_CHANGED = "target_changed"  # a new revision of the session's target took effect
    TWIN_READY = "twin_ready"  # the virtual twin search ended (app.session.twin)


def session_state(value: str) -> SessionState:
    """The SessionState of value; ValueError naming the known states otherwise."""
    try:
        return SessionState(value)
    except ValueError:
        raise ValueError(
            f"unknown session state {value!r}: use one of {', '.join(SessionState)}"
        ) from None


def event_kind(value: str) -> EventKind:
    """The EventKind of value; ValueError naming the known kinds otherwise."""
    try:
        return EventKind(value)
    except ValueError:
        raise ValueError(
            f"unknown event kind {value!r}: use one of {', '.join(EventKind)}"
        ) from None
