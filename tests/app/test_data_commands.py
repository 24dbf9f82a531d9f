"""`kneetune export / import / record / pretrain` against a settings database."""

from __future__ import annotations

import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from app.settings import get_settings
from server.cli import main
from tests.app.conftest import Harness


def test_data_commands(
    harness: Callable[..., Harness],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    h = harness()
    sid = h.run(max_updates=20)["id"]
    monkeypatch.setenv("KNEETUNE_DB_PATH", str(h.store.path))
    get_settings.cache_clear()
    try:
        out = tmp_path / "s.zip"
        assert main(["export", sid, "--format", "zip", "--out", str(out)]) == 0
        assert main(["import", str(out)]) == 0
        new = capsys.readouterr().out.split()[-1]
        assert len(h.store.list_samples(new)) == len(h.store.list_samples(sid)) == 19 * 4
        assert main(["export", sid, "--format", "c3d", "--out", str(tmp_path / "s.c3d")]) == 0
        import ezc3d

        c3d = ezc3d.c3d(str(tmp_path / "s.c3d"))
        frames = c3d["parameters"]["KNEETUNE"]["CYCLE_FRAME"]["value"]
        assert len(frames) == len(h.store.list_cycles(sid))
        assert main(["export", sid, "--format", "c3d.zip", "--out", str(tmp_path / "c.zip")]) == 0
        with zipfile.ZipFile(tmp_path / "c.zip") as z:
            assert len(z.namelist()) == len({c["update_index"] for c in h.store.list_cycles(sid)})
        assert main(["record", sid, "--out", str(tmp_path / "s.rrd")]) == 0
        assert (tmp_path / "s.rrd").stat().st_size > 0
        assert main(["pretrain", "--session", sid]) == 0
        pid = capsys.readouterr().out.split()[-1]
        assert h.store.get_policy(pid)["kind"] == "offline"
        (tmp_path / "bad.json").write_text("{}")
        assert main(["import", str(tmp_path / "bad.json")]) == 2
        assert "corrupted import file" in capsys.readouterr().err
        assert main(["export", "nope"]) == 2
    finally:
        get_settings.cache_clear()
