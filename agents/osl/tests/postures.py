"""Hand-made gait files in the documented format (gait/README.md) and the tick log they
produce: static postures (standing, partial weight bearing, sitting) and transitions."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from osl_agent.config import load_config
from osl_agent.controller import Controller
from osl_agent.knee import GaitRecording, ReplayKnee
from osl_agent.state import DeviceState
from osl_agent.ticklog import TickLog

RATE_HZ = 200.0


def write_gait(
    path: Path, angle_deg: np.ndarray, load_n: np.ndarray, body_weight_n: float
) -> GaitRecording:
    """A gait file at 200 Hz from knee angles (deg) and loads (N); velocity from the angles."""
    t = np.arange(len(angle_deg)) / RATE_HZ
    vel = np.gradient(angle_deg, t) if len(t) > 1 else np.zeros_like(t)
    lines = [
        "# hand-made posture for the agent's tests",
        f"# sample_rate_hz: {RATE_HZ:g}",
        f"# body_weight_n: {body_weight_n:.4f}",
        "t_s,knee_angle_deg,knee_velocity_deg_s,load_n,phase",
    ]
    lines += [
        f"{ti:.3f},{a:.4f},{v:.3f},{ld:.2f},0"
        for ti, a, v, ld in zip(t, angle_deg, vel, load_n, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return GaitRecording.load(path)


def posture(seconds: float, angle_deg: float, load_n: float) -> tuple[np.ndarray, np.ndarray]:
    n = int(seconds * RATE_HZ)
    return np.full(n, angle_deg), np.full(n, load_n)


def ramp(seconds: float, a0: float, a1: float, l0: float, l1: float) -> tuple[np.ndarray, ...]:
    n = int(seconds * RATE_HZ)
    return np.linspace(a0, a1, n), np.linspace(l0, l1, n)


def read_log(path: Path) -> list[dict[str, Any]]:
    with path.open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            if k != "phase":
                r[k] = float(v)
    return rows


def run_controller(
    gait: GaitRecording, log_path: Path, seconds: float, **overrides: Any
) -> list[dict[str, Any]]:
    """The control loop alone (no client: the safe set) on a replayed gait for `seconds` of
    sample time; returns the tick log's rows."""
    cfg = load_config(None, body_weight_n=gait.body_weight_n, **overrides)
    knee = ReplayKnee(cfg.hardware, cfg.rate_hz, gait)
    ctl = Controller(cfg, knee, DeviceState(cfg.safe()))
    ctl.tick_log = TickLog(log_path, flush_every=int(cfg.rate_hz))
    knee.start()
    try:
        for _ in range(int(seconds * cfg.rate_hz)):
            ctl.tick()
    finally:
        ctl.tick_log.close()
        knee.stop()
    assert not ctl.faults, ctl.faults
    return read_log(log_path)
