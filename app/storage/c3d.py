"""A session's gait cycles as C3D files (written with ezc3d), for gait-lab software.

A C3D file holds the selected stored cycles (all of the session's, or those of one impedance
update), in storage order, back to back on one time axis at the plant's sample rate
(plant.types.SAMPLE_RATE_HZ, 200 Hz): cycle k starts at frame sum(n_0 .. n_{k-1}),
n_i = round(duration_i x rate). Each cycle's samples are interpolated linearly onto its
frames (the FSM phase is the phase of the last sample at or before the frame). Time between
stored cycles (while an update was being decided) is not in the file;
KNEETUNE:CYCLE_START_S gives each cycle's start on the plant's own clock.

Contents:

- POINT ``<S>KneeAngles`` (S = R or L, the prosthetic side), listed in POINT:ANGLES as gait
  labs store joint angles: x = knee flexion (deg, flexion positive), y = z = 0;
- ANALOG channels, one sample per frame: ``KneeAngle`` (deg), ``KneeVelocity`` (deg/s),
  ``KneeLoad`` (N, axial load under the prosthetic foot), ``KneePhase`` (FSM phase index 0
  STF, 1 STE, 2 SWF, 3 SWE: every phase start is where it changes);
- EVENT: ``Foot Strike`` at the start of every cycle (heel strike, STF begins) and
  ``Foot Off`` where SWF begins, context Right or Left;
- group KNEETUNE: SESSION_ID, PATIENT_ID, the per-cycle UPDATE_INDEX, CYCLE_INDEX,
  CYCLE_START_S, CYCLE_FRAME (first frame) and CYCLE_FLAGGED (1 when the cycle carries a
  flag such as fall or incomplete and was not used for tuning).

The format caps what one file holds: at most MAX_EVENTS events and MAX_ARRAY values per
parameter (so at most MAX_EVENTS / 2 cycles) and MAX_FRAMES frames (about 5.5 min at
200 Hz). A selection beyond that is refused (ConflictError naming the fix) rather than cut
short; export_c3d_zip() writes one file per impedance update (a trial of a few cycles), which
always fits.
"""

from __future__ import annotations

import io
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import ConflictError
from app.storage.store import Store
from plant.types import SAMPLE_RATE_HZ

ANALOG_LABELS = ("KneeAngle", "KneeVelocity", "KneeLoad", "KneePhase")
ANALOG_UNITS = ("deg", "deg/s", "N", "")
SWF = 2
"""The FSM phase whose start is the foot off (plant.types.PHASES)."""
MAX_EVENTS = MAX_ARRAY = 255
"""C3D parameter dimensions are single bytes: at most 255 events, 255 values per array."""
MAX_FRAMES = 65535
"""C3D frame counts are 16-bit."""


def _frames(c: dict[str, Any], rate_hz: float) -> dict[str, np.ndarray]:
    t = np.asarray(c["t_s"], dtype=np.float64)
    n = max(1, round(float(c["duration_s"]) * rate_hz))
    tau = t - t[0]
    grid = np.arange(n) / rate_hz
    phase = np.asarray(c["phase"], dtype=np.int64)
    last = np.clip(np.searchsorted(tau, grid, side="right") - 1, 0, len(tau) - 1)
    return {
        "angle": np.interp(grid, tau, np.asarray(c["knee_angle_deg"], dtype=np.float64)),
        "velocity": np.interp(grid, tau, np.asarray(c["knee_velocity_deg_s"], dtype=np.float64)),
        "load": np.interp(grid, tau, np.asarray(c["load_n"], dtype=np.float64)),
        "phase": phase[last].astype(np.float64),
    }


def _select(store: Store, sid: str, update_index: int | None) -> list[Any]:
    cycles = store.list_cycles(sid)
    if update_index is not None:
        cycles = [c for c in cycles if c["update_index"] == update_index]
    if not cycles:
        where = "" if update_index is None else f" in update {update_index}"
        raise ConflictError(
            f"session {sid!r} has no gait cycles{where}",
            field="session_id" if update_index is None else "update",
            fix="walk at least one impedance update before exporting C3D"
            if update_index is None
            else "choose an update that walked (GET /api/sessions/{id}/updates)",
        )
    return cycles


def export_c3d(
    store: Store, sid: str, update_index: int | None = None, rate_hz: float = SAMPLE_RATE_HZ
) -> bytes:
    """The session's cycles (or one update's) as C3D bytes (see the module docstring);
    ConflictError when there is no cycle or the selection exceeds what one file holds."""
    import ezc3d

    session = store.get_session(sid)
    patient = store.get_patient(session["patient_id"])
    cycles = _select(store, sid, update_index)
    side = "Left" if patient.get("side") == "left" else "Right"
    per = [_frames(dict(c), rate_hz) for c in cycles]
    offs = [np.flatnonzero((p["phase"][1:] == SWF) & (p["phase"][:-1] != SWF)) + 1 for p in per]
    n = sum(len(p["angle"]) for p in per)
    n_events = len(per) + sum(len(o) for o in offs)
    if n > MAX_FRAMES or n_events > MAX_EVENTS or len(per) > MAX_ARRAY:
        raise ConflictError(
            f"{len(per)} cycles ({n} frames, {n_events} gait events) are more than one C3D "
            f"file holds ({MAX_FRAMES} frames, {MAX_EVENTS} events)",
            field="update",
            fix="export one update at a time, or all updates as one file each (export.c3d.zip)",
        )
    starts = np.cumsum([0] + [len(p["angle"]) for p in per[:-1]])
    cat = {k: np.concatenate([p[k] for p in per]) for k in per[0]}

    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [rate_hz]
    label = f"{side[0]}KneeAngles"
    c3d["parameters"]["POINT"]["LABELS"]["value"] = [label]
    c3d["parameters"]["POINT"]["DESCRIPTIONS"]["value"] = ["knee flexion (x), deg"]
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["deg"]
    points = np.zeros((4, 1, n))
    points[0, 0, :] = cat["angle"]
    points[3, 0, :] = 1.0
    c3d["data"]["points"] = points
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [rate_hz]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = list(ANALOG_LABELS)
    c3d["parameters"]["ANALOG"]["UNITS"]["value"] = list(ANALOG_UNITS)
    c3d["parameters"]["ANALOG"]["DESCRIPTIONS"]["value"] = [
        "knee flexion",
        "knee angular velocity",
        "axial load under the prosthetic foot",
        "FSM phase: 0 STF, 1 STE, 2 SWF, 3 SWE",
    ]
    analogs = np.stack([cat["angle"], cat["velocity"], cat["load"], cat["phase"]])
    c3d["data"]["analogs"] = analogs[np.newaxis, :, :]
    c3d.add_parameter("POINT", "ANGLES", [label])
    c3d.add_parameter("POINT", "ANGLE_UNITS", ["deg"])
    for k, off in enumerate(offs):
        t0 = float(starts[k]) / rate_hz
        c3d.add_event(_clock(t0), side, "Foot Strike", "heel strike: STF begins")
        for j in off:
            c3d.add_event(_clock(t0 + j / rate_hz), side, "Foot Off", "toe off: SWF begins")
    c3d.add_parameter("SUBJECTS", "NAMES", [str(patient["id"])])
    c3d.add_parameter("KNEETUNE", "SESSION_ID", [sid])
    c3d.add_parameter("KNEETUNE", "PATIENT_ID", [str(patient["id"])])
    for name, values in (
        ("UPDATE_INDEX", [int(c["update_index"]) for c in cycles]),
        ("CYCLE_INDEX", [int(c["cycle_index"]) for c in cycles]),
        ("CYCLE_FRAME", [int(s) for s in starts]),
        ("CYCLE_FLAGGED", [1 if c["flags"] else 0 for c in cycles]),
    ):
        c3d.add_parameter("KNEETUNE", name, values)
    c3d.add_parameter("KNEETUNE", "CYCLE_START_S", [float(c["t_s"][0]) for c in cycles])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{sid}.c3d"
        c3d.write(str(path))
        return path.read_bytes()


def export_c3d_zip(store: Store, sid: str) -> bytes:
    """One C3D file per impedance update that walked, in a zip (update-NNNN.c3d)."""
    updates = sorted({int(c["update_index"]) for c in _select(store, sid, None)})
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for k in updates:
            z.writestr(f"update-{k:04d}.c3d", export_c3d(store, sid, k))
    return buf.getvalue()


def _clock(t_s: float) -> list[float]:
    """An event time as C3D stores it: [minutes, seconds]."""
    minutes = int(t_s // 60)
    return [float(minutes), t_s - 60.0 * minutes]
