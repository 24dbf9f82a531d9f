"""The .rrd recording of a stored session is a Rerun file holding the logged entities."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from rerun.chunk import RrdReader

from app.storage.recording import write_rrd
from tests.app.conftest import Harness


def test_write_rrd(harness: Callable[..., Harness], tmp_path: Path) -> None:
    h = harness()
    s = h.run(max_updates=6)
    out = write_rrd(h.store, s["id"], tmp_path / "rec" / "s.rrd")
    assert out.read_bytes()[:4] == b"RRF2"
    reader = RrdReader(out)
    assert len(reader.recordings()) == 1
    summary = reader.store().summary()
    for entity in ("/knee/profile", "/cost/SWF", "/params/STF/k_nm_per_deg", "/events"):
        assert entity in summary, summary[:2000]
