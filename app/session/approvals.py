"""Approve mode of the SessionManager: turn it on or off, approve (as proposed or edited) or
reject the waiting proposal. Turning approve mode off while a proposal waits needs an explicit
apply or reject, so a proposal is never left pending; every change is published as an
`approval` message, so every open tab shows the same checkbox and proposal."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from app.bus import Bus
from app.errors import ConflictError, InvalidInputError
from app.session.worker import Worker
from app.storage.store import Store
from app.storage.typed_rows import SessionView
from plant.types import ImpedanceParams


def estopped_first(sid: str, action: str) -> ConflictError:
    """The true answer to an action that an emergency stop overtook: nothing was applied."""
    return ConflictError(
        f"cannot {action} session {sid!r}: an emergency stop came first, nothing was applied",
        field="state",
        fix="the knee is latched on its safe set; review the emergency stop",
    )


class ApprovalControls:
    """Mixed into app.session.manager.SessionManager (which provides the members below)."""

    bus: Bus
    store: Store
    _require_worker: Callable[[str, str], Worker]
    _audit: Callable[..., None]
    get: Callable[[str], SessionView]

    def set_approve_mode(
        self, sid: str, on: bool, actor: str, pending: str | None = None
    ) -> SessionView:
        """Turn approve mode on or off. Turning it off while a proposal waits (or is about to)
        needs pending = "approve" or "reject": the proposal is applied or discarded at once,
        never left waiting. Every open tab learns of the change through an `approval`
        message."""
        w = self._require_worker(sid, "change approve mode of")
        if pending not in (None, "approve", "reject"):
            raise InvalidInputError(
                f"pending={pending!r}", field="pending", fix="use approve or reject"
            )
        waiting = w.engine.proposed is not None
        if not on and waiting and pending is None:
            raise ConflictError(
                f"session {sid!r} has a proposal waiting for approval",
                field="pending",
                fix="say whether to apply (approve) or discard (reject) the waiting proposal "
                "when turning approve mode off",
            )
        fields: dict[str, Any] = {"approve_mode": bool(on), "actor": actor}
        if not on and waiting and pending is not None:
            fields["decision"] = pending
        self._audit(actor, "approve_mode", sid, on=bool(on), pending=fields.get("decision"))
        # Turned off, no proposal stays: the waiting one is decided (pending), a later one is
        # applied at once. The request to the loop and the message go out together (see
        # SessionEngine.publish_approval), so no tab keeps a stale checkbox or proposal.
        w.engine.publish_approval(
            fields.get("decision"), actor, change=lambda: w.control.set(**fields), proposal=bool(on)
        )
        return self.get(sid)

    def _decide(
        self,
        sid: str,
        decision: str,
        actor: str,
        params: ImpedanceParams | None = None,
        timeout_s: float = 30.0,
    ) -> SessionView:
        """Hand the decision to the engine and wait, like pause, until it has recorded it
        (event, parameter history, applied or kept), the session paused (a lost link, or a
        pause while the proposal waited: the decision then takes effect on resume) or the
        worker ended."""
        w = self._require_worker(sid, decision)
        if w.engine.proposed is None or not w.engine.awaiting:
            raise ConflictError(
                f"session {sid!r} has no proposal waiting",
                field="proposed",
                fix="nothing to decide: it was decided already (perhaps in another tab) "
                "or the next proposal is not ready yet",
            )
        if params is not None:
            bad = w.plant.describe().bounds.violations(params)
            if bad:
                raise ConflictError(
                    "edited proposal outside the plant's bounds: " + "; ".join(bad),
                    field="params",
                    fix="choose values inside the ranges shown",
                )
        done = w.engine.decisions
        w.control.set(decision=decision, approved_params=params, actor=actor)
        extra = {} if params is None else {"params": params.to_mapping()}
        self._audit(actor, decision, sid, update_index=w.engine.k, **extra)
        end = time.monotonic() + timeout_s
        while w.engine.decisions == done and w.thread.is_alive() and time.monotonic() < end:
            if w.control.estop or self.store.get_session(sid)["state"] == "paused":
                break
            time.sleep(0.02)
        if w.control.estop and w.engine.decisions == done:
            raise estopped_first(sid, decision)
        return self.get(sid)

    def approve(self, sid: str, actor: str, params: ImpedanceParams | None = None) -> SessionView:
        """Apply the waiting proposal, or the clinician's edit of it (bounds-checked); returns
        once the engine has (see _decide)."""
        return self._decide(sid, "approve", actor, params)

    def reject(self, sid: str, actor: str) -> SessionView:
        """Discard the waiting proposal; returns once the engine has recorded it."""
        return self._decide(sid, "reject", actor)
