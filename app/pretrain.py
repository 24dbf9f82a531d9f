"""Offline pre-training (PICE Algorithm 1) from stored samples, and a background job API.

Samples are selected by patient(s), mode, session(s) and phase; each phase's policy is
trained off-policy on its own samples (PICE, or LSPI as a baseline) and the set is stored as
one offline policy whose id a session spec names (initial_policy "pretrained").
"""

from __future__ import annotations

import threading
import time
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from app.errors import InvalidInputError
from app.storage.jsoncol import dumps
from app.storage.store import Store, new_id
from plant.types import PHASES
from tuner.baselines import train_lspi
from tuner.pice import OfflineResult, PICEConfig, Transitions, on_ball_edge, train_offline
from tuner.session_model import phase_response
from tuner.state_registry import DEFAULT_STATE_KIND, STATE_KINDS, state_kind

MIN_SAMPLES = 15
"""Fewest samples a time-state phase needs to be trained (one online batch); a harmonic
phase needs its own batch (28, the unknowns of its Q): min_samples()."""


def min_samples(features: str) -> int:
    """Fewest samples one phase of this state kind needs: one online batch."""
    return max(MIN_SAMPLES, state_kind(features).config().batch_size)


class Selection(BaseModel):
    """Which stored samples train the policy (all given filters apply together)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    patient_ids: list[str] | None = None
    session_ids: list[str] | None = None
    mode: Literal["level", "ramp_up", "ramp_down"] | None = "level"
    phases: list[Literal["STF", "STE", "SWF", "SWE"]] = Field(
        default=["STF", "STE", "SWF", "SWE"], min_length=1
    )
    features: str = Field(default=DEFAULT_STATE_KIND, json_schema_extra={"enum": [*STATE_KINDS]})
    algorithm: Literal["pice", "lspi"] = "pice"
    name: str = Field("", max_length=200)


def _selection(sel: Selection | dict[str, Any]) -> Selection:
    if isinstance(sel, Selection):
        s = sel
    else:
        try:
            s = Selection.model_validate(sel)
        except ValidationError as e:
            err = e.errors()[0]
            loc = ".".join(str(p) for p in err["loc"])
            raise InvalidInputError(
                f"invalid selection: {loc}: {err['msg']}",
                field=loc,
                fix="see app.pretrain.Selection",
            ) from None
    for p in s.phases:
        if p not in PHASES:
            raise InvalidInputError(
                f"unknown phase {p!r}", field="phases", fix=f"use one of {', '.join(PHASES)}"
            )
    if s.features not in STATE_KINDS or s.algorithm not in ("pice", "lspi"):
        raise InvalidInputError(
            f"features must be {'|'.join(STATE_KINDS)} and algorithm pice|lspi",
            field="features" if s.features not in STATE_KINDS else "algorithm",
            fix="use one of the listed values",
        )
    return s


def transitions(store: Store, sel: Selection, phase: str) -> Transitions | None:
    """The selected usable samples of one phase as a Transitions buffer (None if too few)."""
    rows = [
        r
        for r in store.list_samples(
            patient_ids=sel.patient_ids,
            session_ids=sel.session_ids,
            mode=sel.mode,
            phase=phase,
            usable_only=True,
        )
        if r["features"] == sel.features
    ]
    if len(rows) < min_samples(sel.features):
        return None
    return Transitions(
        np.array([r["x"] for r in rows], dtype=np.float64),
        np.array([r["u"] for r in rows], dtype=np.float64),
        np.array([r["g"] for r in rows], dtype=np.float64),
        np.array([r["x_next"] for r in rows], dtype=np.float64),
    )


def deployable(result: OfflineResult, radius: float) -> str | None:
    """None when an offline result may be deployed, else why not: its final evaluation is
    uncertified, or ends on the ||r|| = delta ball edge (the ball bound, not the data,
    decided the answer; such Q matrices are 20-30x a typical ||H|| and drive actions to the
    box corners)."""
    if not result.evaluations:
        return "no evaluation"
    last = result.evaluations[-1]
    if not last.converged:
        return f"final evaluation uncertified (relative natural residual {last.rel_residual:.2e})"
    if on_ball_edge(last.ball_r, radius):
        return f"final evaluation on the ||H|| = {radius:g} ball edge"
    return None


TRIM_FRACTIONS = (0.05, 0.10, 0.20)
"""Fractions of a phase's samples dropped, in turn, when its offline result is not deployable:
those whose largest |state| coefficient (now or next) is the largest. A few far-out states
(a harmonic SWE pool of the cohort held one at 17.7 normative SD where 95 % lie within 5)
make the quadratic Bellman fit unbounded: the zero policy's Q grows with the ball radius."""


def _trim(d: Transitions, frac: float) -> Transitions:
    """The samples whose largest |x| or |x_next| coefficient is within the (1 - frac)
    quantile of that score."""
    score = np.maximum(np.abs(d.x).max(axis=1), np.abs(d.x_next).max(axis=1))
    keep = score <= np.quantile(score, 1.0 - frac)
    return Transitions(d.x[keep], d.u[keep], d.g[keep], d.x_next[keep])


def train_trimmed(
    d: Transitions, cfg: PICEConfig, min_n: int
) -> tuple[OfflineResult, float, str | None]:
    """Offline PICE on a phase's samples; a result that may not be deployed (deployable) is
    trained again without the most far-out samples (TRIM_FRACTIONS, while at least min_n
    remain). Returns (result, fraction of samples dropped, why not deployable or None)."""
    result = train_offline(d, cfg)
    why = deployable(result, cfg.ball_radius)
    first = (result, 0.0, why)
    for frac in TRIM_FRACTIONS if why is not None else ():
        sub = _trim(d, frac)
        if len(sub) < min_n:
            break
        result = train_offline(sub, cfg)
        if deployable(result, cfg.ball_radius) is None:
            return result, 1.0 - len(sub) / len(d), None
    return first


def train_phases(
    data: dict[str, Transitions], features: str = "time", algorithm: str = "pice"
) -> tuple[dict[str, Any], dict[str, str]]:
    """Offline policies per phase from each phase's samples.

    Returns (phases, refused): phases maps a phase to its stored entry (H, constant,
    iterations, ...); refused maps a phase whose result may not be deployed (see
    deployable) to the reason. LSPI results are stored as trained (a baseline).
    """
    cfg = state_kind(features).config()
    phases: dict[str, Any] = {}
    refused: dict[str, str] = {}
    for p, d in data.items():
        if algorithm == "lspi":
            result, trimmed = train_lspi(d, cfg), 0.0
        else:
            result, trimmed, why = train_trimmed(d, cfg, min_samples(features))
            if why is not None:
                refused[p] = why
                continue
        phases[p] = {
            "H": result.H.tolist(),
            "constant": float(result.constant),
            "iterations": int(result.iterations),
            "converged": bool(result.converged),
            "r_change": float(result.r_change),
            "n_samples": len(d),
            "features": features,
            # the phase's mean state response to its own action: the session model's prior
            "response": phase_response(d.x, d.u, d.x_next).tolist(),
            **({"trimmed_frac": round(trimmed, 4)} if trimmed else {}),
        }
    return phases, refused


def store_policy(
    store: Store, phases: dict[str, Any], meta: dict[str, Any], actor: str = "system"
) -> str:
    """Store per-phase offline policies (train_phases) as one policy row; returns its id."""
    pid = new_id()
    with store.transaction() as db:
        store.insert(
            db,
            "policies",
            {
                "id": pid,
                "kind": "offline",
                "session_id": None,
                "phase": None,
                "update_index": None,
                "iteration": max(v["iterations"] for v in phases.values()),
                "data_json": dumps({"phases": phases, **meta}),
                "created_at": time.time(),
            },
        )
    store.audit(
        actor, "policy.pretrain", pid, {"samples": {p: v["n_samples"] for p, v in phases.items()}}
    )
    return pid


def pretrain(store: Store, selection: Selection | dict[str, Any], actor: str = "system") -> str:
    """Train and store per-phase policies from the selected samples; returns the policy id.

    A phase whose offline result is uncertified or ends on the ball edge is not stored
    (train_phases); a session naming the policy for that phase is refused at creation.
    """
    sel = _selection(selection)
    counts: dict[str, int] = {}
    data: dict[str, Transitions] = {}
    for p in sel.phases:
        d = transitions(store, sel, p)
        counts[p] = 0 if d is None else len(d)
        if d is not None:
            data[p] = d
    phases, refused = train_phases(data, sel.features, sel.algorithm)
    if not phases:
        raise InvalidInputError(
            f"too few samples for every phase (need {min_samples(sel.features)}, found {counts})"
            + (f"; not deployable: {refused}" if refused else ""),
            field="selection",
            fix="select more sessions or patients, or run sessions first",
        )
    meta = {"selection": sel.model_dump(), "algorithm": sel.algorithm, "name": sel.name,
            "refused": refused}  # fmt: skip
    return store_policy(store, phases, meta, actor)


class PretrainJobs:
    """Pre-training in background threads; progress and results in the jobs table."""

    def __init__(self, store: Store) -> None:
        self.store = store
        self._threads: dict[str, threading.Thread] = {}

    def submit(self, selection: Selection | dict[str, Any], actor: str) -> str:
        """Validate the selection now, train in a thread; returns the job id."""
        sel = _selection(selection)
        job_id = new_id()
        self.store.put_job(job_id, kind="pretrain", state="queued", params=sel.model_dump())

        def work() -> None:
            self.store.put_job(job_id, state="running")
            try:
                pid = pretrain(self.store, sel, actor)
                self.store.put_job(job_id, state="done", result={"policy_id": pid})
            except Exception as e:  # reported through the job row
                self.store.put_job(job_id, state="failed", error=f"{type(e).__name__}: {e}")
            finally:
                self.store.release()

        t = threading.Thread(target=work, name=f"pretrain-{job_id[:8]}", daemon=True)
        self._threads[job_id] = t
        t.start()
        return job_id

    def get(self, job_id: str) -> dict[str, Any]:
        return self.store.get_job(job_id)

    def wait(self, job_id: str, timeout_s: float | None = None) -> dict[str, Any]:
        t = self._threads.get(job_id)
        if t is not None:
            t.join(timeout_s)
        return self.get(job_id)
