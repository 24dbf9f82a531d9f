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


def test_record_writes_a_contiguous_gait_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import numpy as np

    out = tmp_path / "gait.csv"
    assert main(["record", "--out", str(out), "--preset", "light_short", "--cycles", "2"]) == 0
    assert "2 cycles" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    assert any("sample_rate_hz: 200" in ln for ln in header)
    assert any("python -m sim record" in ln for ln in header)
    data = np.loadtxt(out, delimiter=",", comments="#", skiprows=len(header) + 1)
    assert data.shape[1] == 5 and data.shape[0] > 300
    assert np.allclose(np.diff(data[:, 0]), 0.005, atol=1e-3)  # contiguous at 200 Hz
    assert set(np.unique(data[:, 4]).astype(int)) == {0, 1, 2, 3}
    assert data[0, 4] == 0  # starts at a heel strike
