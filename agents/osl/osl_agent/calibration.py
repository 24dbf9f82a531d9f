"""The knee's calibration: the load cell's zero and the joint's zero, in a file the service
reads, so that the service (systemd, no standard input) never has to prompt.

`python -m osl_agent calibrate` runs once with the leg on the stand (the only place the
agent prompts): it zeroes the load cell with the leg unloaded (the SDK's calibrate()) and
records the joint zero, from the joint encoder when the leg has one (the encoder's angle
with the knee held at full extension), otherwise from the SDK's homing (the actuator's motor
zero position after OpenSourceLeg.home()). Both are written, with a timestamp, as JSON to
the calibration file (atomically: a crash leaves the old file or the new one).

The service loads the file at start. It is valid when it parses, belongs to this device and
configuration, and (for a homing zero) was made since the computer last booted: a homing
zero is a count of the actuator's motor encoder, which restarts when the leg is powered off
(the OSL's computer and actuator share the battery). Without a valid calibration the agent
is *not ready* (`not_ready` in welcome and status, with the reason): it commands only the
passive set and refuses parameter sets.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from osl_agent.config import AgentConfig

BOOT_ID_PATH = Path("/proc/sys/kernel/random/boot_id")


def boot_id() -> str:
    """This boot of the computer (Linux's random boot id; "" where there is none)."""
    try:
        return BOOT_ID_PATH.read_text(encoding="ascii").strip()
    except OSError:
        return ""


@dataclass(frozen=True)
class Calibration:
    created_utc: str
    """ISO 8601 time the calibration was made (UTC)."""
    device_id: str
    loadcell_offset: list[float]
    """The load cell's zero-load reading [Fx N, Fy N, Fz N, Mx Nm, My Nm, Mz Nm], subtracted
    from every reading (the SDK's calibration offset)."""
    joint_zero_source: str
    """"joint_encoder" or "homing"."""
    joint_zero_rad: float
    """joint_encoder: the encoder's angle (rad) at full extension; homing: the actuator's
    motor zero position (rad at the motor) after homing."""
    boot_id: str
    """The computer's boot when it was made (a homing zero is valid only in that boot)."""

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)


def expected_source(cfg: AgentConfig) -> str:
    return "joint_encoder" if cfg.hardware.joint_encoder != "none" else "homing"


def save(path: str | Path, cal: Calibration) -> None:
    """Write atomically (temporary file, fsync, rename)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as f:
        f.write(cal.to_json() + "\n")
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(p)


def load(path: str | Path, cfg: AgentConfig) -> tuple[Calibration | None, str]:
    """The calibration at `path` and "" when valid for `cfg`, else None and the reason (what
    is wrong and what to do)."""
    fix = "run `python -m osl_agent calibrate` with the leg on the stand"
    p = Path(path)
    try:
        raw: Any = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None, f"no calibration file {p}: {fix}"
    except (OSError, ValueError) as e:
        return None, f"calibration file {p} unreadable ({e}): {fix}"
    try:
        cal = Calibration(**raw)
        offset = [float(x) for x in cal.loadcell_offset]
        zero = float(cal.joint_zero_rad)
    except (TypeError, ValueError) as e:
        return None, f"calibration file {p} malformed ({e}): {fix}"
    if len(offset) != 6 or not all(math.isfinite(x) for x in [*offset, zero]):
        return None, f"calibration file {p}: loadcell_offset needs 6 finite numbers: {fix}"
    if cal.device_id != cfg.device_id:
        return None, (
            f"calibration file {p} is for device {cal.device_id!r}, this is {cfg.device_id!r}: "
            f"{fix}"
        )
    want = expected_source(cfg)
    if cal.joint_zero_source != want:
        return None, (
            f"calibration file {p} has a {cal.joint_zero_source!r} joint zero; this "
            f"configuration (hardware.joint_encoder={cfg.hardware.joint_encoder!r}) needs "
            f"{want!r}: {fix}"
        )
    if want == "homing" and cal.boot_id != boot_id():
        return None, (
            f"the joint zero in {p} ({cal.created_utc}) is from homing before the leg was last "
            f"powered off (the motor encoder count restarted): {fix}"
        )
    return cal, ""


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
