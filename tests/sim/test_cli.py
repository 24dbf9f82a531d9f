"""`python -m sim`: features printed, PNG written."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim.cli import main


def test_walk_prints_features_and_saves_a_png(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = tmp_path / "knee.png"
    assert main(["walk", "--preset", "light_short", "--cycles", "3", "--png", str(png)]) == 0
    out = capsys.readouterr().out
    for phase in ("STF", "STE", "SWF", "SWE"):
        assert phase in out
    assert png.stat().st_size > 10_000


def test_presets_lists_every_preset(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["presets"]) == 0
    assert "default" in capsys.readouterr().out
