"""Off the treadmill: standing, partial weight bearing and sitting, replayed from hand-made
gait files through the real control loop, checked in its tick log (--tick-log)."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from osl_agent.knee import GaitRecording
from osl_agent.ticklog import COLUMNS
from tests.postures import posture, ramp, read_log, run_controller, write_gait

BW = 735.75


@pytest.mark.parametrize("fraction", [1.0, 0.3])
def test_standing_holds_stance_without_swing_targets(tmp_path: Path, fraction: float) -> None:
    """Quiet standing at 3 deg, full weight and 0.3 BW (parallel bars): 35 s of sample time
    without swing, and the knee is never driven hard."""
    ang, load = posture(2.0, 3.0, fraction * BW)
    gait = write_gait(tmp_path / "stand.csv", ang, load, BW)
    rows = run_controller(gait, tmp_path / "ticks.csv", 35.0)
    assert len(rows) == 35 * 200
    phases = [r["phase"] for r in rows]
    # passive until the load is seen (swe_min_s), then stance for good
    assert set(phases) == {"SIT", "STF", "STE"}
    assert phases.index("STF") <= 11 and phases[-1] == "STE"
    assert "SIT" not in phases[phases.index("STF") :]
    torque = np.array([r["cmd_torque_nm"] for r in rows])
    assert np.abs(torque).max() <= 20.0
    print(f"\nstanding at {fraction:g} BW: |torque| max {np.abs(torque).max():.2f} Nm")


@pytest.mark.parametrize("load_n", [20.0, 0.3 * BW])
def test_sitting_is_passive(tmp_path: Path, load_n: float) -> None:
    """Seated, knee at 90 deg, 20 N through the leg (or 0.3 BW: the foot resting on the
    floor): the sit mode's damping only."""
    ang, load = posture(2.0, 90.0, load_n)
    gait = write_gait(tmp_path / "sit.csv", ang, load, BW)
    rows = run_controller(gait, tmp_path / "ticks.csv", 30.0)
    assert {r["phase"] for r in rows} == {"SIT"}
    assert max(abs(r["cmd_torque_nm"]) for r in rows) <= 8.0
    assert {(r["cmd_k_nm_per_deg"], r["cmd_c_nms_per_deg"]) for r in rows} == {(0.0, 0.02)}


def test_walk_sit_down_lift_the_leg_stand_up(tmp_path: Path, gait: GaitRecording) -> None:
    """Walking, then sitting down (load off, knee to 90 deg), the leg lifted while seated
    (knee to 20 deg, unloaded), then standing up: passive while seated, stance on loading."""
    n = len(gait.t_s)
    parts = [
        (gait.knee_angle_deg[:n], gait.load_n[:n]),
        ramp(1.0, float(gait.knee_angle_deg[n - 1]), 90.0, float(gait.load_n[n - 1]), 20.0),
        posture(3.0, 90.0, 20.0),
        ramp(1.0, 90.0, 20.0, 20.0, 5.0),  # leg lifted while seated
        posture(2.0, 20.0, 5.0),
        ramp(1.0, 20.0, 90.0, 5.0, 20.0),
        ramp(1.5, 90.0, 3.0, 20.0, BW),  # standing up
        posture(3.0, 3.0, BW),
    ]
    ang = np.concatenate([p[0] for p in parts])
    load = np.concatenate([p[1] for p in parts])
    made = write_gait(tmp_path / "walk_sit.csv", ang, load, BW)
    rows = run_controller(made, tmp_path / "ticks.csv", made.duration_s)
    phases = [r["phase"] for r in rows]
    seated = slice(n + 200 + 100, n + 200 + 600 + 200 + 400 + 200)  # from 0.5 s into the sit
    assert set(phases[seated]) == {"SIT"}
    assert max(abs(r["cmd_torque_nm"]) for r in rows[seated]) <= 8.0
    runs = [p for p, _ in itertools.groupby(phases[n:])]
    # sitting down ends the swing it started in, then sit until the leg is loaded and the
    # knee straighter than 45 deg (rising from the chair is passive), then stance
    assert runs[-2:] == ["SIT", "STE"]
    up = phases.index("STE", n + 200 + 600 + 200 + 400 + 200)
    assert rows[up]["knee_deg"] < 45.0 and rows[up - 1]["knee_deg"] >= 45.0
    assert rows[up]["load_n"] > 0.2 * BW


def test_tick_log_columns(tmp_path: Path, gait: GaitRecording) -> None:
    rows = run_controller(gait, tmp_path / "ticks.csv", 2.0)
    header = (tmp_path / "ticks.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    assert len(rows) == 400
    dt = np.diff([r["t_s"] for r in rows])
    assert np.allclose(dt, 1 / 200)
    walking = {r["phase"] for r in rows}
    assert walking == {"SIT", "STF", "STE", "SWF", "SWE"}  # SIT: the first ticks, unloaded
    # cmd_torque_nm is K (theta_e - theta) - C omega, flexion positive, on every row
    for r in rows:
        tau = (
            r["cmd_k_nm_per_deg"] * (r["cmd_theta_e_deg"] - r["knee_deg"])
            - r["cmd_c_nms_per_deg"] * r["knee_vel_deg_s"]
        )
        assert tau == pytest.approx(r["cmd_torque_nm"], abs=0.02)
    assert any(r["current_ma"] > 0 for r in rows) and all(r["latched"] == 0 for r in rows)


def test_tick_log_of_a_static_file_from_the_readme_format(tmp_path: Path) -> None:
    """A two-line posture file (the smallest gait file) replays and logs."""
    gait = write_gait(tmp_path / "two.csv", np.array([3.0, 3.0]), np.array([BW, BW]), BW)
    rows = run_controller(gait, tmp_path / "ticks.csv", 1.0)
    assert [r["phase"] for r in rows[-5:]] == ["STE"] * 5
    assert read_log(tmp_path / "ticks.csv") == rows
    # a restart appends (one header, the earlier rows kept)
    again = run_controller(gait, tmp_path / "ticks.csv", 0.5)
    assert again[: len(rows)] == rows and len(again) == len(rows) + 100
    assert (tmp_path / "ticks.csv").read_text().count("t_s,phase") == 1
