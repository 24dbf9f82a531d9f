"""The proposal a session in approve mode waits on, as shown to the clinician.

proposal_view() joins the engine's waiting proposal with the committed update that made it
(its per-phase errors, state x and action u) and each phase's learned Q (app.clinic.explain);
approval_message() is the `approval` stream message (docs/dev/stream-messages.md) that keeps every
open tab's approve checkbox and proposal box in step.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from app.clinic.explain import explain
from app.session.phase_tuner import PhaseTuner
from app.storage.store import Store
from plant.types import ImpedanceParams


class ProposalSource(Protocol):
    """What a proposal is read from: the session engine (app.session.engine.SessionEngine),
    named by its members so that this module sits below the engine that imports it."""

    sid: str
    store: Store
    k: int
    params: ImpedanceParams
    proposed: ImpedanceParams | None
    awaiting: bool
    tuners: list[PhaseTuner]


def proposal_view(engine: ProposalSource) -> dict[str, Any] | None:
    """The waiting proposal with its explanation, or None when nothing waits."""
    proposed = engine.proposed
    if proposed is None or not engine.awaiting:
        return None
    rows = engine.store.rows(
        "SELECT phases_json FROM impedance_updates WHERE session_id = ? AND update_index = ?",
        (engine.sid, engine.k),
    )
    phases = rows[0]["phases"] if rows else {}
    hs: dict[str, np.ndarray | None] = {}
    for t in engine.tuners:
        h = getattr(t.learner, "H", None) if t.learner is not None else None
        hs[t.name] = None if h is None else np.asarray(h, dtype=np.float64)
    return {
        "update_index": engine.k,
        "params": proposed.to_mapping(),
        "current": engine.params.to_mapping(),
        "explanation": explain(phases, engine.params.to_mapping(), proposed.to_mapping(), hs),
    }


def approval_message(
    engine: ProposalSource | None,
    approve_mode: bool,
    k: int,
    decision: str | None = None,
    actor: str | None = None,
) -> dict[str, Any]:
    """The `approval` message: approve mode, the waiting proposal (or null), the decision."""
    view = None if engine is None else proposal_view(engine)
    return {
        "type": "approval",
        "approve_mode": approve_mode,
        "update_index": k,
        "proposal": view,
        "decision": decision,
        "actor": actor,
    }
