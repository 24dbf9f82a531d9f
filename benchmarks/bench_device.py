"""Device link latency on loopback: parameter set -> acknowledgment, and emergency stop.

The emulator serves the MuJoCo walker (SimPlant, paced at real time, so the walker thread
competes with the link as on a busy controller); DeviceLinkPlant talks to it over
ws://127.0.0.1. Figures are wall-clock round trips measured in the client.
"""

from __future__ import annotations

import time

import numpy as np

from app.device.emulator import DeviceEmulator
from app.device.plant import DeviceLinkPlant
from plant.types import ImpedanceParams, PhaseParams
from sim.params import START_PARAMS
from sim.plant import SimPlant

KEY = "bench-pairing-key"
N_PARAM_SETS = 1000
N_ESTOPS = 100


def _pct(x: list[float], q: float) -> float:
    return round(float(np.percentile(np.asarray(x) * 1e3, q)), 3)


def run() -> dict[str, object]:
    emu = DeviceEmulator(SimPlant("default", seed=0, pace=1.0), KEY).start()
    plant = DeviceLinkPlant(emu.address, KEY)
    try:
        a = START_PARAMS
        b = START_PARAMS.replace_phase("SWF", PhaseParams(0.36, 58.0, 0.013))
        rtt: list[float] = []
        for i in range(N_PARAM_SETS):
            t0 = time.perf_counter()
            plant.apply(a if i % 2 else b)  # bounds check, send, wait for param_ack
            rtt.append(time.perf_counter() - t0)
        estop: list[float] = []
        for _ in range(N_ESTOPS):
            estop.append(_latched_stop_s(plant))
            plant.release_emergency_stop()
        stop_s = plant.link.send_stop(emergency=False, reason="benchmark", timeout_s=1.0)
        stats = plant.stats()
    finally:
        plant.stop()
        emu.close()
    busy = _estop_while_streaming()
    session_estop = _session_estops()
    return {
        "param_ack_rtt_p50_ms": _pct(rtt, 50),
        "param_ack_rtt_p99_ms": _pct(rtt, 99),
        "param_ack_rtt_max_ms": _pct(rtt, 100),
        "param_sets": N_PARAM_SETS,
        "param_retries": stats.get("param_retries", 0),
        "estop_ack_p50_ms": _pct(estop, 50),
        "estop_ack_p99_ms": _pct(estop, 99),
        "estop_ack_max_ms": _pct(estop, 100),
        "estops": N_ESTOPS,
        "estop_within_100ms_fraction": float(np.mean(np.asarray(estop) < 0.1)),
        "stop_ack_ms": round(stop_s * 1e3, 3),
        "estop_ack_busy_stream_p99_ms": _pct(busy, 99),
        "estop_ack_busy_stream_max_ms": _pct(busy, 100),
        "session_estop_call_p50_ms": _pct(session_estop, 50),
        "session_estop_call_max_ms": _pct(session_estop, 100),
        "session_estops": len(session_estop),
    }


def _latched_stop_s(plant: DeviceLinkPlant) -> float:
    """One emergency stop; its stop -> stop_ack round trip in s."""
    if not plant.emergency_stop("benchmark") or plant.last_estop_latency_s is None:
        raise RuntimeError("emergency stop not acknowledged")
    return plant.last_estop_latency_s


def _session_estops(n: int = 5) -> list[float]:
    """SessionManager.estop() on running device sessions (the dashboard's e-stop button):
    the call returns once the device acknowledged the latched stop and the event is stored."""
    import tempfile
    from pathlib import Path

    from app.bus import Bus
    from app.session.manager import SessionManager
    from app.settings import Settings
    from app.storage.store import Store

    out: list[float] = []
    with tempfile.TemporaryDirectory() as tmp:
        emu = DeviceEmulator(SimPlant("default", seed=1, pace=20.0), KEY).start()
        store = Store(Path(tmp) / "bench.db")
        mgr = SessionManager(store, Bus(), Settings(link_poll_s=0.05))
        try:
            pid = store.create_patient({"name": "Bench", "side": "right"})["id"]
            for i in range(n):
                spec = {
                    "patient_id": pid, "seed": i, "initial_params": START_PARAMS.to_mapping(),
                    "plant": {"kind": "device", "address": emu.address, "pairing_key": KEY},
                }  # fmt: skip
                sid = mgr.create(spec, "bench")["id"]
                mgr.start(sid, "bench")
                while store.get_session(sid)["update_index"] < 1:
                    time.sleep(0.01)
                t0 = time.perf_counter()
                mgr.estop(sid, "bench")
                out.append(time.perf_counter() - t0)
                mgr.wait(sid, 30)
                # the knee stays latched for the next session until the explicit release
                safety = mgr.get(sid)["safety"]
                shown = ImpedanceParams.from_mapping(safety["release_params"])
                mgr.release_estop(sid, shown, safety["latch"], "bench")
        finally:
            mgr.shutdown()
            store.close()
            emu.close()
    return out


def _estop_while_streaming() -> list[float]:
    """Emergency stops while the device streams about 100 cycles/s and replays its buffer:
    the acknowledgment must jump the queue of outgoing cycles."""
    from tests.fakes import FakePlant

    emu = DeviceEmulator(FakePlant(seed=0, delay_s=0.01), KEY).start()
    plant = DeviceLinkPlant(emu.address, KEY)
    out: list[float] = []
    try:
        plant.walk(50)
        for _ in range(30):
            plant.link._loop.call_soon_threadsafe(  # a full-buffer replay is queued first
                plant.link._post, "resend", {"from_cycle": 0, "to_cycle": 10**9}
            )
            time.sleep(0.002)
            out.append(_latched_stop_s(plant))
            plant.release_emergency_stop()
            plant.walk(2)
    finally:
        plant.stop()
        emu.close()
    return out


if __name__ == "__main__":
    print(run())
