"""The typed row models (app.storage.typed_rows) match the migrated schema and what the Store and
the manager really return, key for key, so a new column or a renamed field cannot drift."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import get_type_hints

from app.storage import typed_rows as rows
from app.storage.store import Store
from tests.app.conftest import Harness


def _columns(store: Store, table: str) -> set[str]:
    names = {r[1] for r in store.connection().execute(f"PRAGMA table_info({table})")}
    return {n.removesuffix("_json") for n in names}


def _keys(model: type) -> set[str]:
    return set(get_type_hints(model))


def test_each_model_lists_the_columns_of_its_table(tmp_path: Path) -> None:
    store = Store(tmp_path / "k.db")
    try:
        assert _keys(rows.SessionRow) == _columns(store, "sessions")
        assert _keys(rows.UpdateRow) == _columns(store, "impedance_updates")
        assert _keys(rows.CycleRow) == _columns(store, "gait_cycles")
        assert _keys(rows.EventRow) == _columns(store, "events")
        assert rows.SessionRow.__optional_keys__ == {"engine"}  # only on request
        assert _keys(rows.SessionSummary) < _keys(rows.SessionRow)
    finally:
        store.close()


def test_the_rows_of_a_real_session_have_exactly_the_modelled_keys(
    harness: Callable[..., Harness],
) -> None:
    h = harness(delay_s=0.0)
    sid = h.manager.create(h.spec(max_updates=2, seed=1), "tester")["id"]
    h.manager.start(sid, "tester")
    h.manager.wait(sid, 60)
    row = h.store.get_session(sid)
    assert set(row) == _keys(rows.SessionRow) - {"engine"}
    assert set(h.store.get_session(sid, with_engine=True)) == _keys(rows.SessionRow)
    assert all(set(r) == _keys(rows.SessionSummary) for r in h.store.list_sessions())
    ups, cycles, events = (
        h.store.list_updates(sid),
        h.store.list_cycles(sid),
        h.store.list_events(sid),
    )
    assert ups and cycles and events
    assert all(set(u) == _keys(rows.UpdateRow) for u in ups)
    assert all(set(c) == _keys(rows.CycleRow) for c in cycles)
    assert all(set(e) == _keys(rows.EventRow) for e in events)
    view = h.manager.get(sid)
    assert set(view) == _keys(rows.SessionView) - {"engine"}
    assert set(view["safety"]) == _keys(rows.SafetyView)
    assert isinstance(cycles[0]["knee_angle_deg"], list) and isinstance(ups[0]["params"], dict)
