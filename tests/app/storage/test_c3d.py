"""C3D export of a session's cycles, read back with ezc3d: the knee angle, velocity, load and
phase of every stored cycle at their times, the gait events where the phases begin, and the
cycle bookkeeping in the KNEETUNE group."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import ezc3d
import numpy as np
import pytest

from app.errors import ConflictError
from app.storage.c3d import ANALOG_LABELS, export_c3d
from plant.types import SAMPLE_RATE_HZ
from tests.app.conftest import Harness


def _read(data: bytes, tmp_path: Path) -> ezc3d.c3d:
    path = tmp_path / "read_back.c3d"
    path.write_bytes(data)
    return ezc3d.c3d(str(path))


def _value(c: ezc3d.c3d, group: str, name: str) -> list:
    return list(np.ravel(c["parameters"][group][name]["value"]))


def test_c3d_holds_every_cycle_with_its_events(
    harness: Callable[..., Harness], tmp_path: Path
) -> None:
    h = harness()
    s = h.run(max_updates=3, seed=4)
    cycles = h.store.list_cycles(s["id"])
    assert len(cycles) >= 3
    c = _read(export_c3d(h.store, s["id"]), tmp_path)
    rate = SAMPLE_RATE_HZ
    assert _value(c, "POINT", "RATE") == [rate] and _value(c, "ANALOG", "RATE") == [rate]
    assert _value(c, "ANALOG", "LABELS") == list(ANALOG_LABELS)
    assert _value(c, "ANALOG", "UNITS")[:3] == ["deg", "deg/s", "N"]
    assert _value(c, "POINT", "LABELS") == ["RKneeAngles"]  # the patient's right side
    assert _value(c, "POINT", "ANGLES") == ["RKneeAngles"]
    assert _value(c, "KNEETUNE", "SESSION_ID") == [s["id"]]
    frames = [int(v) for v in _value(c, "KNEETUNE", "CYCLE_FRAME")]
    assert [int(v) for v in _value(c, "KNEETUNE", "UPDATE_INDEX")] == [
        x["update_index"] for x in cycles
    ]
    analogs = c["data"]["analogs"][0]
    points = c["data"]["points"]
    n = analogs.shape[1]
    assert points.shape[2] == n
    ends = [*frames[1:], n]
    for x, f0, f1 in zip(cycles, frames, ends, strict=True):
        assert f1 - f0 == round(x["duration_s"] * rate)
        t = np.asarray(x["t_s"]) - x["t_s"][0]
        grid = np.arange(f1 - f0) / rate
        want = np.interp(grid, t, x["knee_angle_deg"])
        np.testing.assert_allclose(analogs[0, f0:f1], want, atol=1e-4)  # float32 in the file
        np.testing.assert_allclose(points[0, 0, f0:f1], want, atol=1e-4)
        np.testing.assert_allclose(
            analogs[1, f0:f1], np.interp(grid, t, x["knee_velocity_deg_s"]), rtol=1e-5, atol=1e-3
        )
        np.testing.assert_allclose(
            analogs[2, f0:f1], np.interp(grid, t, x["load_n"]), rtol=1e-5, atol=1e-3
        )
        assert analogs[3, f0] == x["phase"][0] == 0  # each cycle starts in STF
    labels = _value(c, "EVENT", "LABELS")
    contexts = _value(c, "EVENT", "CONTEXTS")
    times = np.asarray(c["parameters"]["EVENT"]["TIMES"]["value"])
    seconds = times[0] * 60.0 + times[1]
    strikes = sorted(seconds[[i for i, lb in enumerate(labels) if lb == "Foot Strike"]])
    np.testing.assert_allclose(strikes, np.asarray(frames) / rate, atol=1e-4)
    offs = [i for i, lb in enumerate(labels) if lb == "Foot Off"]
    assert len(offs) == len(cycles) and {contexts[i] for i in offs} == {"Right"}
    for i in offs:  # the analog phase turns SWF (2) at each foot off
        frame = round(seconds[i] * rate)
        assert analogs[3, frame] == 2 and analogs[3, frame - 1] == 1


def test_c3d_of_a_session_without_cycles_is_refused(harness: Callable[..., Harness]) -> None:
    h = harness()
    sid = h.manager.create(h.spec(), "tester")["id"]
    with pytest.raises(ConflictError) as e:
        export_c3d(h.store, sid)
    assert e.value.field == "session_id" and "walk" in e.value.fix


def test_one_update_per_file_and_a_session_too_long_for_one(
    harness: Callable[..., Harness], tmp_path: Path
) -> None:
    """C3D holds at most 255 events: a session of 35 updates (140 cycles, 280 gait events)
    is refused as one file, naming the fix, and exported as one file per update, each read
    back with exactly that update's cycles."""
    import io
    import zipfile

    from app.storage.c3d import MAX_EVENTS, export_c3d_zip

    h = harness()
    # without the session model the fake plant's session runs its 35 updates (with it, it
    # can reach its target earlier, and this test needs more than 255 events)
    s = h.run(max_updates=35, seed=6, session_model_every=0)
    cycles = h.store.list_cycles(s["id"])
    assert 2 * len(cycles) > MAX_EVENTS
    with pytest.raises(ConflictError) as e:
        export_c3d(h.store, s["id"])
    assert "export.c3d.zip" in e.value.fix and "events" in e.value.message
    with zipfile.ZipFile(io.BytesIO(export_c3d_zip(h.store, s["id"]))) as z:
        names = z.namelist()
        updates = sorted({c["update_index"] for c in cycles})
        assert names == [f"update-{k:04d}.c3d" for k in updates]
        for k, name in zip(updates, names, strict=True):
            c = _read(z.read(name), tmp_path)
            mine = [x for x in cycles if x["update_index"] == k]
            assert [int(v) for v in _value(c, "KNEETUNE", "UPDATE_INDEX")] == [k] * len(mine)
            assert [int(v) for v in _value(c, "KNEETUNE", "CYCLE_INDEX")] == [
                x["cycle_index"] for x in mine
            ]
            first = np.asarray(mine[0]["knee_angle_deg"])
            np.testing.assert_allclose(c["data"]["analogs"][0][0, 0], first[0], atol=1e-4)
    with pytest.raises(ConflictError) as e:
        export_c3d(h.store, s["id"], update_index=10_000)
    assert e.value.field == "update"
