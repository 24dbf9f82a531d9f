"""The device-side record: one CSV row per control tick (`--tick-log FILE`).

Columns (units in the names): t_s (the agent's sample clock), phase (STF, STE, SWF, SWE, or
the mode that overrides the phase: SIT, HOLD for a latched stop or a fatal fault, PASSIVE
while not ready), knee_deg (flexion +), knee_vel_deg_s, load_n (axial, compression +),
cmd_k_nm_per_deg, cmd_theta_e_deg (after the torque clamp), cmd_c_nms_per_deg,
cmd_torque_nm (the commanded impedance torque K (theta_e - theta) - C omega, flexion +),
current_ma, winding_c, latched (1 while an emergency stop is latched).

The file is appended to (the header is written once, when it is empty). Rows are buffered
and flushed once per second of ticks (a crash loses at most that) and at close; a write
never raises into the control loop: after an I/O error the log stops and says so once.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import TextIO

log = logging.getLogger(__name__)

COLUMNS = (
    "t_s", "phase", "knee_deg", "knee_vel_deg_s", "load_n", "cmd_k_nm_per_deg",
    "cmd_theta_e_deg", "cmd_c_nms_per_deg", "cmd_torque_nm", "current_ma", "winding_c",
    "latched",
)  # fmt: skip


class TickLog:
    def __init__(self, path: str | Path, flush_every: int) -> None:
        self.path = Path(path)
        # appended, never truncated: a restart of the service keeps the earlier rows (t_s
        # restarts at 0; the audit log's hello lines tell the wall-clock times)
        self._f: TextIO | None = self.path.open("a", encoding="utf-8", buffering=1 << 16)
        if self._f.tell() == 0:
            self._f.write(",".join(COLUMNS) + "\n")
            self._f.flush()
        self._every, self._n = max(1, flush_every), 0
        self.rows = 0

    def write(
        self, t_s: float, phase: str, knee_deg: float, knee_vel_deg_s: float, load_n: float,
        cmd: tuple[float, float, float], torque_nm: float, current_ma: float, winding_c: float,
        latched: bool,
    ) -> None:  # fmt: skip
        if self._f is None:
            return
        line = (
            f"{t_s:.6f},{phase},{knee_deg:.4f},{knee_vel_deg_s:.3f},{load_n:.2f},"
            f"{cmd[0]:.5g},{cmd[1]:.4f},{cmd[2]:.5g},{torque_nm + 0.0:.4f},{current_ma:.1f},"
            f"{winding_c:.2f},{int(latched)}\n"
        )
        try:
            self._f.write(line)
            self.rows += 1
            self._n += 1
            if self._n >= self._every:
                self._n = 0
                self._f.flush()
        except OSError:
            log.exception("tick log %s: write failed; the tick log stops here", self.path)
            self._f = None

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                log.exception("tick log %s: close failed", self.path)
            self._f = None
