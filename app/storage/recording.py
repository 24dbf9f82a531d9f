"""A Rerun recording (.rrd) of a stored session, for the Rerun viewer (never spawned here).

Timelines: ``update`` (impedance update index) and ``cycle`` (the plant's cycle counter).
Entities: ``knee/profile`` (each cycle's knee angle over 0..100 % of the cycle, deg),
``knee/duration_s``, ``cost/<phase>``, ``error/peak_deg/<phase>``,
``error/time_pct/<phase>``, ``params/<phase>/<name>`` and ``events`` (text log).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from app.storage.store import Store
from plant.types import PARAM_NAMES, PHASES
from tuner.features import resample_cycle


def write_rrd(store: Store, sid: str, path: str | Path) -> Path:
    """Write the session's recording to path (parent directories created); returns it."""
    session = store.get_session(sid)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("kneetune", recording_id=sid, send_properties=False)
    rec.save(out)
    rec.log(
        "session",
        rr.TextDocument(
            f"session {sid}\npatient {session['patient_id']}\nmode {session['mode']}\n"
            f"state {session['state']} ({session['reason']})\nupdates {session['update_index']}"
        ),
        static=True,
    )
    pct = np.linspace(0.0, 100.0, 101)
    for c in store.list_cycles(sid):
        rec.set_time("update", sequence=int(c["update_index"]))
        rec.set_time("cycle", sequence=int(c["cycle_index"]))
        angle = resample_cycle(np.asarray(c["knee_angle_deg"]), 101, np.asarray(c["t_s"]))
        rec.log("knee/profile", rr.LineStrips2D([np.column_stack([pct, angle])]))
        rec.log("knee/duration_s", rr.Scalars(float(c["duration_s"])))
    rec.disable_timeline("cycle")
    for u in store.list_updates(sid):
        rec.set_time("update", sequence=int(u["update_index"]))
        for p in PHASES:
            ph = u["phases"][p]
            rec.log(f"cost/{p}", rr.Scalars(float(ph["cost"])))
            rec.log(f"error/peak_deg/{p}", rr.Scalars(float(ph["peak_error_deg"])))
            rec.log(f"error/time_pct/{p}", rr.Scalars(float(ph["time_error_pct"])))
            for name in PARAM_NAMES:
                rec.log(f"params/{p}/{name}", rr.Scalars(float(u["params"][p][name])))
    for e in store.list_events(sid):
        rec.set_time("update", sequence=int(e["update_index"]))
        level = "WARN" if e["kind"] in ("safety_reset", "estop", "fault", "link_lost") else "INFO"
        text = f"[{e['kind']}] {e['phase'] + ': ' if e['phase'] else ''}{e['message']}"
        rec.log("events", rr.TextLog(text, level=level))
    rec.flush()
    rec.disconnect()
    return out
