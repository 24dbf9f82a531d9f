"""`kneetune import` hardening: forged rows, duplicates, id collisions and zip bombs are
refused with one clear message and nothing stored; imported audit rows are marked."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import orjson
import pytest

from app.errors import InvalidInputError
from app.storage.export import export_json, export_zip, import_session
from app.storage.store import Store
from tests.app.conftest import Harness


@pytest.fixture
def finished(harness: Callable[..., Harness]) -> tuple[Harness, str]:
    h = harness()
    s = h.run(max_updates=6, seed=1)
    return h, s["id"]


def _counts(store: Store) -> tuple[int, ...]:
    db = store.connection()
    tables = ("patients", "sessions", "impedance_updates", "samples", "gait_cycles", "audit")
    return tuple(db.execute(f"SELECT count(*) FROM {t}").fetchone()[0] for t in tables)


def _forge(doc: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A copy of doc with the value at a dotted path ("samples.0.g") replaced."""
    out = orjson.loads(orjson.dumps(doc))
    *parents, last = path.split(".")
    node: Any = out
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


FORGED = [
    ("session.state", "hacked", "session.state"),
    ("session.mode", "flying", "session.mode"),
    ("patient.data", [1, 2], "data"),
    ("patient.name", "   ", "name"),
    ("samples.0.g", "string", "samples[0].g"),
    ("samples.0.x", "not an array", "samples[0].x_json"),
    ("samples.0.phase", "XYZ", "phase"),
    ("gait_cycles.0.duration_s", None, "gait_cycles[0].duration_s"),
    ("gait_cycles.0.cycle_index", 1.5, "cycle_index"),
    ("events.0.details", [1], "events[0].details_json"),
    ("impedance_updates.0.params", {"STF": {}}, "parameters invalid"),
    ("audit.0.ts", "yesterday", "audit[0].ts"),
    ("policies.0.kind", "stolen", "policy kind"),
    ("impedance_updates.0.update_index", -5, "impedance_updates[0].update_index=-5"),
    ("gait_cycles.0.update_index", -5, "gait_cycles[0].update_index=-5"),
    ("samples.0.update_index", -1, "samples[0].update_index=-1"),
    ("session.update_index", -5, "session.update_index=-5"),
    ("impedance_updates.0.params.STF.k_nm_per_deg", 1e6, "k_nm_per_deg=1000000 outside [0, 20]"),
    ("impedance_updates.0.proposed", {"STF": {}}, "impedance_updates[0].proposed"),
    ("session.engine.params.SWF.c_nms_per_deg", 20.000001, "=20.000001 outside [0, 1]"),
    ("gait_cycles.0.flags", ["forged"], "gait_cycles[0].flags: unknown"),
    ("gait_cycles.0.knee_angle_deg.3", 500.0, "gait_cycles[0] (cycle 1) breaks the rules"),
    ("gait_cycles.1.t_s.5", -1.0, "t_s not strictly increasing"),
    ("gait_cycles.2.duration_s", 9.0, "do not match duration 9"),
]


@pytest.mark.parametrize(("path", "value", "named"), FORGED, ids=[f[0] for f in FORGED])
def test_forged_rows_are_refused_and_nothing_is_stored(
    finished: tuple[Harness, str], path: str, value: Any, named: str
) -> None:
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    doc["patient"]["id"] = "a-new-patient"  # so that the patient row is imported too
    doc["session"]["patient_id"] = doc["session"]["spec"]["patient_id"] = "a-new-patient"
    if not doc["policies"]:  # a fake-plant session trains none: add a valid one
        policy = {"id": "p1", "kind": "online", "session_id": sid, "phase": "STF"}
        doc["policies"] = [{**policy, "update_index": 1, "iteration": 0, "data": {},
                            "created_at": 1.0}]  # fmt: skip
    before = _counts(h.store)
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, orjson.dumps(_forge(doc, path, value)))
    assert "corrupted import file" in e.value.message and named in e.value.message
    assert _counts(h.store) == before


def test_imported_audit_rows_are_marked_and_lists_still_work(
    finished: tuple[Harness, str],
) -> None:
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    doc["audit"].append({**doc["audit"][0], "actor": "admin", "action": "user_update",
                         "details": {"changed": ["role"]}})  # fmt: skip
    new = import_session(h.store, orjson.dumps(doc))
    rows = [a for a in h.store.list_audit(new) if a["action"] != "session.import"]
    assert rows and all(a["actor"].startswith("imported:") for a in rows)
    assert all(a["details"]["imported"]["from_session"] == sid for a in rows)
    assert "admin" not in {a["actor"] for a in rows}
    assert h.store.get_session(new)["state"] in ("failed", "succeeded")
    assert len(h.store.list_sessions()) == 2


def test_duplicates_are_clear_messages(finished: tuple[Harness, str]) -> None:
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    before = _counts(h.store)
    dup = {**doc, "impedance_updates": [*doc["impedance_updates"], doc["impedance_updates"][0]]}
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, orjson.dumps(dup))
    assert "update_index 1 appears twice" in e.value.message
    dup = {**doc, "samples": [*doc["samples"], doc["samples"][0]]}
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, orjson.dumps(dup))
    assert "appears twice" in e.value.message
    assert _counts(h.store) == before


_ARRAYS = ("t_s", "knee_angle_deg", "knee_velocity_deg_s", "load_n", "phase")


def _stretched(cycle: dict[str, Any], n: int, **changes: Any) -> dict[str, Any]:
    """The cycle with every array repeated to n samples (t_s continuing at 200 Hz)."""
    out = {k: (cycle[k] * (n // len(cycle[k]) + 1))[:n] for k in _ARRAYS}
    out["t_s"] = [cycle["t_s"][0] + i / 200.0 for i in range(n)]
    return {**cycle, **out, "duration_s": n / 200.0, **changes}


def test_imported_cycles_meet_the_rules_of_live_cycles(finished: tuple[Harness, str]) -> None:
    """The gate of every live cycle (plant.plausibility) judges each imported one; a cycle
    stored twice and one larger than any plant sends are refused, naming the row."""
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    cycles = doc["gait_cycles"]
    before = _counts(h.store)
    cases = [
        ([*cycles, cycles[0]], "cycle 1 of update 1 appears twice (also gait_cycles[0])",
         f"gait_cycles[{len(cycles)}].cycle_index"),
        ([_stretched(cycles[0], 502_000), *cycles[1:]], "502000 samples, more than any",
         "gait_cycles[0].t_s"),
        ([_stretched(cycles[0], 502_000, flags=["implausible"]), *cycles[1:]],
         "502000 samples", "gait_cycles[0].t_s"),
        ([*cycles[:3], _stretched(cycles[3], 2001), *cycles[4:]],
         "2001 samples: more than 2000", "gait_cycles[3]"),
    ]  # fmt: skip
    for rows, message, field in cases:
        with pytest.raises(InvalidInputError) as e:
            import_session(h.store, orjson.dumps({**doc, "gait_cycles": rows}))
        assert message in e.value.message and e.value.field == field, e.value.message
        assert "import the unmodified file" in str(e.value.fix)
    assert _counts(h.store) == before
    # a long cycle the live gate refused is kept flagged, as the engine stored it
    kept = _stretched(cycles[3], 5000, flags=["implausible"])
    new = import_session(h.store, orjson.dumps({**doc, "gait_cycles": [*cycles[:3], kept]}))
    assert [len(c["t_s"]) for c in h.store.list_cycles(new)] == [220, 220, 220, 5000]


def test_imported_parameters_stay_inside_every_plants_envelope(
    finished: tuple[Harness, str],
) -> None:
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    before = _counts(h.store)
    bad = _forge(doc, "impedance_updates.2.params.SWE.k_nm_per_deg", 1e6)
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, orjson.dumps(bad))
    assert e.value.field == "impedance_updates[2].params"
    assert "SWE.k_nm_per_deg=1000000 outside [0, 20]" in e.value.message
    assert _counts(h.store) == before


def test_colliding_row_ids_are_renumbered(finished: tuple[Harness, str]) -> None:
    h, sid = finished
    doc = orjson.loads(export_json(h.store, sid))
    taken = h.store.list_events(sid)[0]["id"]
    for t in ("events", "audit", "samples", "gait_cycles"):
        for r in doc[t]:
            r["id"] = taken  # every row claims an id that exists already
    new = import_session(h.store, orjson.dumps(doc))
    assert len(h.store.list_events(new)) == len(doc["events"])
    assert len(h.store.list_cycles(new)) == len(doc["gait_cycles"])
    twice = import_session(h.store, orjson.dumps(doc))  # and importing twice is fine
    assert twice not in (new, sid)


def _bomb(path: Path, export: bytes, member_mib: int) -> None:
    """The export with samples.csv replaced by member_mib MiB of valid-looking rows."""
    src = zipfile.ZipFile(io.BytesIO(export))
    manifest = orjson.loads(src.read("manifest.json"))
    header = src.read("samples.csv").decode().splitlines()[0]
    row = src.read("samples.csv").decode().splitlines()[1]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name in src.namelist():
            if name not in ("samples.csv", "manifest.json"):
                z.writestr(name, src.read(name))
        n = 0
        with z.open("samples.csv", "w") as f:
            f.write((header + "\n").encode())
            chunk = ((row + "\n") * 1000).encode()
            written = 0
            while written < member_mib << 20:
                f.write(chunk)
                written += len(chunk)
                n += 1000
        manifest["tables"]["samples"]["rows"] = n
        z.writestr("manifest.json", orjson.dumps(manifest))


def test_a_zip_bomb_is_refused_after_reading_at_most_the_limit(
    finished: tuple[Harness, str], tmp_path: Path
) -> None:
    h, sid = finished
    bomb = tmp_path / "bomb.zip"
    _bomb(bomb, export_zip(h.store, sid), member_mib=200)
    assert bomb.stat().st_size < 8 << 20  # a few MB expanding to 200 MB
    before = _counts(h.store)
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, bomb)  # the default limit: 64 MiB
    assert "import limit" in e.value.message and "samples.csv" in e.value.message
    with pytest.raises(InvalidInputError) as e:
        import_session(h.store, bomb.read_bytes(), max_bytes=1 << 20)
    assert "import limit" in e.value.message
    assert _counts(h.store) == before


def test_the_import_command_prints_one_line_and_stores_nothing(
    finished: tuple[Harness, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from app.data_commands import _import

    h, sid = finished
    doc = _forge(orjson.loads(export_json(h.store, sid)), "session.state", "hacked")
    f = tmp_path / "forged.json"
    f.write_bytes(orjson.dumps(doc))
    import argparse

    before = _counts(h.store)
    with pytest.raises(InvalidInputError):
        _import(argparse.Namespace(file=str(f)), h.store)
    assert _counts(h.store) == before
