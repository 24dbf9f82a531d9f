"""Export to JSON and zip, import back: an equal session; corrupted files are refused."""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from typing import Any

import orjson
import pytest

from app.errors import InvalidInputError
from app.storage.export import export_json, export_zip, import_session
from app.storage.store import Store
from tests.app.conftest import Harness


def _normalised(store: Store, sid: str) -> dict[str, Any]:
    doc = orjson.loads(export_json(store, sid))
    doc["session"].pop("id")
    for owner in ("owner_pid", "owner_host"):  # the exporting process: not carried over
        doc["session"].pop(owner)
    for t in ("impedance_updates", "samples", "gait_cycles", "policies", "events", "audit"):
        for r in doc[t]:
            r.pop("session_id", None)
            if t == "policies":
                r.pop("id")
    doc["audit"] = [a for a in doc["audit"] if a["action"] != "session.import"]
    for a in doc["audit"]:
        a["target"] = "-"
        a["actor"] = a["actor"].removeprefix("imported:")  # imported rows are marked
        a["details"].pop("imported", None)
    return doc


@pytest.fixture
def finished(harness: Callable[..., Harness]) -> tuple[Harness, str]:
    h = harness(script={4: {"peak_offset_deg": {"STF": -14.0}}})
    s = h.run(max_updates=18, seed=2)
    return h, s["id"]


@pytest.mark.parametrize("fmt", ["json", "zip"])
def test_round_trip_is_lossless(finished: tuple[Harness, str], fmt: str) -> None:
    h, sid = finished
    data = export_json(h.store, sid) if fmt == "json" else export_zip(h.store, sid)
    new = import_session(h.store, data)
    assert new != sid
    assert _normalised(h.store, new) == _normalised(h.store, sid)
    assert len(h.store.list_samples(new)) == len(h.store.list_samples(sid)) > 0
    again = export_json(h.store, new)
    assert (
        orjson.loads(again)["session"]["engine"]
        == orjson.loads(export_json(h.store, sid))["session"]["engine"]
    )


def test_zip_holds_csv_tables(finished: tuple[Harness, str]) -> None:
    h, sid = finished
    z = zipfile.ZipFile(io.BytesIO(export_zip(h.store, sid)))
    names = set(z.namelist())
    assert {
        "manifest.json",
        "session.csv",
        "samples.csv",
        "gait_cycles.csv",
        "impedance_updates.csv",
        "events.csv",
        "policies.csv",
    } <= names


def test_corrupted_imports_are_refused(finished: tuple[Harness, str]) -> None:
    h, sid = finished
    before = len(h.store.list_sessions())
    good = orjson.loads(export_json(h.store, sid))
    bad_docs: list[bytes] = [b"", b"{not json", orjson.dumps({"format": "other"})]
    broken = dict(good)
    del broken["samples"]
    bad_docs.append(orjson.dumps(broken))
    wrong = dict(good)
    wrong["session"] = {**good["session"], "spec": {"patient_id": 3}}
    bad_docs.append(orjson.dumps(wrong))
    z = export_zip(h.store, sid)
    bad_docs.append(z[: len(z) // 2])
    for data in bad_docs:
        with pytest.raises(InvalidInputError) as e:
            import_session(h.store, data)
        assert "corrupted import file" in str(e.value) and e.value.fix
    assert len(h.store.list_sessions()) == before
