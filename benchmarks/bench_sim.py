"""Simulator speed and memory: gait cycles per wall second, a 540-cycle trial, peak memory.

One core, pace=None (as fast as possible), default patient at the start set. A 540-cycle
trial is 135 impedance updates x 4 cycles, the length of a full PICE session. Wall figures
depend on what else runs on the machine; cycles_per_cpu_s is the single-core rate.
"""

from __future__ import annotations

import time
import tracemalloc

from sim.params import START_PARAMS
from sim.plant import SimPlant


def run() -> dict[str, object]:
    plant = SimPlant("default", seed=0)
    plant.apply(START_PARAMS)
    plant.walk(5)  # warm caches
    t0, c0 = time.perf_counter(), time.process_time()
    cycles = plant.walk(200)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim_s = sum(c.duration_s for c in cycles)

    t1 = time.perf_counter()
    trial = SimPlant("default", seed=1)
    for _ in range(135):
        trial.apply(START_PARAMS)
        trial.walk(4)
    trial_wall = time.perf_counter() - t1

    tracemalloc.start()
    p = SimPlant("default", seed=2)
    p.walk(40)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {
        "cycles_per_wall_s": round(len(cycles) / wall, 1),
        "cycles_per_cpu_s": round(len(cycles) / cpu, 1),
        "real_time_factor": round(sim_s / wall, 1),
        "trial_540_cycles_wall_s": round(trial_wall, 2),
        "python_peak_alloc_mib_40_cycles": round(peak / 2**20, 2),
        "falls": plant.falls + trial.falls,
    }
