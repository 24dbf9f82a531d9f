"""`python -m app demo` through the command registry: prints the summary, writes the files."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.cli import main


def test_demo_command_writes_db_export_and_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["demo", "--quiet", "--data-dir", str(tmp_path), "--max-updates", "3"])
    out = capsys.readouterr().out
    assert code == 1  # 3 updates cannot reach 8 of 10
    assert "after 3 impedance updates" in out
    for phase in ("STF", "STE", "SWF", "SWE"):
        assert f"  {phase}: " in out and "policy updates" in out
    assert (tmp_path / "kneetune.db").exists()
    assert len(list((tmp_path / "exports").glob("*.json"))) == 1
    assert len(list((tmp_path / "exports").glob("*.zip"))) == 1
    assert len(list((tmp_path / "exports").glob("*.rrd"))) == 1
    assert str((tmp_path / "kneetune.db").resolve()) in out
