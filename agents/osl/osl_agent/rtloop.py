"""opensourceleg's SoftRealtimeLoop on a fixed deadline grid (one sleep per tick).

The SDK's loop offers two pacing modes (opensourceleg 3.5.0, utilities/softrealtimeloop.py):
- consistent dt (default): each period is dt plus the sleep overshoot, so a 200 Hz loop
  runs at about 190-196 Hz on a Linux box;
- maintain_original_phase=True: keeps the average rate but its second sleep loop reuses the
  sleep time computed before the first one, so it sleeps about twice per tick and then runs
  the next ticks back to back (periods alternate between ~2 dt and ~0).
PhaseLockedLoop keeps everything else of the SDK loop (its LoopKiller signal handling, the
error statistics and report) and replaces only the original-phase step: sleep once until
the next deadline on the grid t0 + k dt, so the average rate is the target rate. After a
stall (the OS did not run the process) the late ticks run at once to catch up, unless the
loop fell more than `max_behind` periods behind: then the grid moves forward (the missed
ticks are counted in `skipped`) rather than bursting.
"""

from __future__ import annotations

import time

from opensourceleg.utilities import SoftRealtimeLoop


class PhaseLockedLoop(SoftRealtimeLoop):
    def __init__(self, dt: float, report: bool = False, max_behind: int = 10) -> None:
        super().__init__(dt=dt, report=report, maintain_original_phase=True)
        self.max_behind = max_behind
        self.skipped = 0

    def _next_original_phase(self) -> float:
        if self.killer.kill_now:
            raise StopIteration
        if self.n == 0:
            self.n += 1
            return self.time_since_start
        remaining = self.loop_deadline - time.monotonic()
        if remaining > 0:
            t_pre_sleep = time.monotonic()
            time.sleep(remaining)
            self.sleep_t_agg += time.monotonic() - t_pre_sleep
        if self.killer.kill_now:
            raise StopIteration
        now = time.monotonic()
        error = now - self.loop_deadline
        self.sum_err += error
        self.sum_var += error**2
        self.n += 1
        self.loop_deadline += self.dt
        behind = int((now - self.loop_deadline) / self.dt)
        if behind > self.max_behind:  # a long stall: re-anchor the grid instead of a burst
            self.skipped += behind + 1
            self.loop_deadline += (behind + 1) * self.dt
        return now - self.loop_start_time
