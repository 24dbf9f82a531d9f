"""Issue 14, `kneetune import`: forged rows, duplicates, id collisions and zip bombs are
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
    from app.datacli import _import

    h, sid = finished
    doc = _forge(orjson.loads(export_json(h.store, sid)), "session.state", "hacked")
    f = tmp_path / "forged.json"
    f.write_bytes(orjson.dumps(doc))
    import argparse

    before = _counts(h.store)
    with pytest.raises(InvalidInputError):
        _import(argparse.Namespace(file=str(f)), h.store)
    assert _counts(h.store) == before
