"""Visits (appointments) in storage: migration 0005 groups existing sessions into one visit
per patient and local day, new sessions join the day's visit, an opened visit takes the
later sessions, an import joins the visit on its own date, and bad visit fields are refused
naming the field."""

from __future__ import annotations

import shutil
import sqlite3
import time
from collections.abc import Callable
from pathlib import Path

import orjson
import pytest

from app.errors import ConflictError, InvalidInputError, NotFoundError
from app.storage.export import export_json, import_session
from app.storage.migrate import MIGRATIONS_DIR, migrate
from app.storage.store import Store
from app.storage.visitstore import (
    create_visit,
    get_visit,
    list_visits,
    local_date,
    move_session,
    update_visit,
)
from tests.app.conftest import Harness

DAY_S = 86400.0


def test_migration_0005_groups_existing_sessions_by_patient_and_day(tmp_path: Path) -> None:
    old = tmp_path / "old_migrations"
    old.mkdir()
    for p in sorted(MIGRATIONS_DIR.glob("000[1-4]_*.sql")):
        shutil.copy(p, old / p.name)
    conn = sqlite3.connect(tmp_path / "k.db")
    migrate(conn, old)
    now = time.time()
    t0 = now - 30 * DAY_S  # a past day, at the same local time of day
    for pid in ("p1", "p2"):
        conn.execute(
            "INSERT INTO patients (id, name, created_at, updated_at) VALUES (?, ?, ?, ?)",
            (pid, pid, t0, t0),
        )
    sessions = [  # (id, patient, created_at, created_by)
        ("a", "p1", t0, "ann"),
        ("b", "p1", t0 + 60, "bob"),
        ("c", "p1", t0 + 2 * DAY_S, "bob"),
        ("d", "p2", t0 + 120, "cy"),
    ]
    for sid, pid, at, who in sessions:
        conn.execute(
            "INSERT INTO sessions (id, patient_id, mode, state, spec_json, created_by, "
            "created_at, updated_at) VALUES (?, ?, 'level', 'stopped', '{}', ?, ?, ?)",
            (sid, pid, who, at, at),
        )
    conn.commit()
    conn.close()
    store = Store(tmp_path / "k.db")
    try:
        assert store.applied[0] == "0005_clinical_record_visits.sql"  # then the later ones
        visit_of = {s["id"]: s["visit_id"] for s in store.list_sessions()}
        assert visit_of["a"] == visit_of["b"] != visit_of["c"]
        assert visit_of["d"] not in (visit_of["a"], visit_of["c"])
        first = get_visit(store, visit_of["a"])
        assert first["visit_date"] == local_date(t0) and first["clinician"] == "ann"
        assert [v["id"] for v in list_visits(store, "p1")] == [visit_of["a"], visit_of["c"]]
        assert store.get_patient("p1")["clinical"] == {}
    finally:
        store.close()


def test_sessions_join_the_days_visit_and_an_opened_visit(
    harness: Callable[..., Harness],
) -> None:
    h = harness()
    pid = h.patient["id"]
    a = h.manager.create(h.spec(), "ann")
    b = h.manager.create(h.spec(), "bob")
    assert a["visit_id"] == b["visit_id"]
    v1 = get_visit(h.store, a["visit_id"])
    assert v1["visit_date"] == local_date(time.time()) and v1["clinician"] == "ann"
    v2 = create_visit(h.store, pid, {"clinician": "Dr Lee", "reason": "new foot"}, "bob")
    c = h.manager.create(h.spec(), "bob")
    assert c["visit_id"] == v2["id"]
    assert [v["id"] for v in list_visits(h.store, pid)] == [v1["id"], v2["id"]]
    assert move_session(h.store, b["id"], v2["id"], "bob")["id"] == v2["id"]
    assert h.store.get_session(b["id"])["visit_id"] == v2["id"]
    later = create_visit(h.store, pid, {"visit_date": "2031-02-03"}, "ann")
    assert later["visit_date"] == "2031-02-03" and later["clinician"] == "ann"
    assert update_visit(h.store, later["id"], {"reason": "review"}, "ann")["reason"] == "review"
    audit = h.store.list_audit()
    upd = [x for x in audit if x["action"] == "visit.update"]
    assert upd[-1]["details"] == {"old": {"reason": ""}, "new": {"reason": "review"}}
    other = h.store.create_patient({"name": "Other"})
    foreign = create_visit(h.store, other["id"], {}, "ann")
    with pytest.raises(ConflictError):
        move_session(h.store, a["id"], foreign["id"], "ann")
    with pytest.raises(NotFoundError):
        move_session(h.store, a["id"], "nope", "ann")


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"visit_date": "2026-02-30"}, "visit_date"),
        ({"visit_date": "yesterday"}, "visit_date"),
        ({"clinician": "   "}, "clinician"),
        ({"reason": "x" * 501}, "reason"),
        ({"room": "3"}, "room"),
    ],
)
def test_bad_visit_fields_are_refused_by_name(
    store: Store, fields: dict[str, str], field: str
) -> None:
    pid = store.create_patient({"name": "P"})["id"]
    with pytest.raises(InvalidInputError) as e:
        create_visit(store, pid, fields, "ann")
    assert e.value.field == field and e.value.fix
    assert list_visits(store, pid) == []


def test_an_imported_session_joins_the_visit_on_its_date(
    harness: Callable[..., Harness],
) -> None:
    h = harness()
    s = h.run(max_updates=2, seed=3)
    doc = export_json(h.store, s["id"])
    new = import_session(h.store, doc)
    assert h.store.get_session(new)["visit_id"] == s["visit_id"]
    earlier = orjson.loads(doc)
    earlier["session"]["created_at"] -= 10 * DAY_S  # a day without a visit here
    old = import_session(h.store, orjson.dumps(earlier))
    v = get_visit(h.store, h.store.get_session(old)["visit_id"])
    assert v["id"] != s["visit_id"] and v["reason"] == "imported session"
    assert v["visit_date"] == local_date(earlier["session"]["created_at"])
    assert v["clinician"] == "tester"


def test_the_clinical_record_keeps_each_value_it_validated() -> None:
    from app.clinic.record import ClinicalRecord, check_clinical, display_rows
    from tests.server.test_clinic import CLINICAL

    r = ClinicalRecord.model_validate(CLINICAL)
    got = (r.age_years, r.sex, r.amputation_level, r.etiology, r.k_level,
           r.time_since_amputation_years, r.residual_limb_length_cm, r.socket, r.suspension,
           r.knee_component, r.foot_component, r.notes)  # fmt: skip
    assert got == tuple(CLINICAL.values())
    assert check_clinical({**CLINICAL, "socket": "   "}) == {
        k: v for k, v in CLINICAL.items() if k != "socket"
    }  # blank text is not recorded
    rows = dict(display_rows(CLINICAL))
    assert rows["amputation level"] == "knee disarticulation"
    assert rows["K-level (MFCL)"].startswith("K2: walks with low-level barriers")
    assert rows["residual-limb length (cm)"] == "38"


def test_knee_left_on_reads_what_the_plant_reported(harness: Callable[..., Harness]) -> None:
    """The last event that carries knee_params (here the end of the session: the plant's safe
    set; a deployment is app.clinic.knee's, tests/app/clinic/test_deploy.py); a session that
    has not ended holds the parameters in force."""
    from app.clinic.visits import knee_left_on, target_of

    h = harness()
    s = dict(h.run(max_updates=2, seed=5))
    row = dict(h.store.get_session(s["id"]))
    ends = [e for e in h.store.list_events(s["id"]) if "knee_params" in e["details"]]
    assert knee_left_on(h.store, row) == {
        "params": ends[-1]["details"]["knee_params"],
        "source": f"event:{ends[-1]['kind']}",
    }
    fresh = dict(h.manager.create(h.spec(), "tester"))
    assert knee_left_on(h.store, fresh) == {
        "params": h.spec()["initial_params"],
        "source": "in force",
    }
    assert target_of(row) == "adult_natural"


def test_a_patient_with_an_unused_visit_can_be_deleted(store: Store) -> None:
    pid = store.create_patient({"name": "Gone"})["id"]
    create_visit(store, pid, {"reason": "booked, never came"}, "ann")
    store.delete_patient(pid)
    assert store.rows("SELECT * FROM visits WHERE patient_id = ?", (pid,)) == []
    with pytest.raises(NotFoundError):
        store.get_patient(pid)
