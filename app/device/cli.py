"""`kneetune device-emulator`: the MuJoCo walker behind the device protocol on a port.

Runs until interrupted (Ctrl-C or SIGTERM). The pairing key comes from --pairing-key or the
KNEETUNE_DEVICE_KEY environment variable; the dashboard's device session uses the same key.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import threading
from typing import Any

DEFAULT_PORT = 8765


def add_command(subparsers: Any) -> None:
    """Register `device-emulator` on the kneetune command line."""
    p = subparsers.add_parser(
        "device-emulator",
        help="serve the simulated knee as a device (docs/device-protocol.md)",
        description="Run the MuJoCo walker behind device protocol v1 on a WebSocket port.",
    )
    p.add_argument("--host", default="127.0.0.1", help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=DEFAULT_PORT, help="TCP port (0 = any free)")
    p.add_argument(
        "--pairing-key",
        default=os.environ.get("KNEETUNE_DEVICE_KEY", "kneetune-emulator"),
        help="pairing key (>= 8 chars; default $KNEETUNE_DEVICE_KEY or 'kneetune-emulator')",
    )
    p.add_argument(
        "--speed", type=float, default=1.0, help="pace: 1.0 real time, 5.0 five times faster"
    )
    p.add_argument("--patient", default="default", help="simulated patient preset")
    p.add_argument("--mode", default="level", help="level, ramp_up or ramp_down")
    p.add_argument("--seed", type=int, default=0, help="simulation seed")
    p.add_argument("--device-id", default="kneetune-emulator", help="device id in the handshake")
    p.add_argument(
        "--everyday-file",
        default=None,
        help="file that stores the knee's everyday set across restarts (capability "
        "everyday_set); default: none, a deployed set lasts until the emulator stops",
    )
    p.set_defaults(func=run)


def make_sim_plant(patient: str, mode: str, seed: int, speed: float) -> Any:
    """The simulated knee (sim.plant.SimPlant) paced at `speed` times real time."""
    if speed <= 0:
        raise SystemExit("--speed must be > 0 (1.0 is real time)")
    from sim.patients import get_patient
    from sim.plant import SimPlant

    return SimPlant(get_patient(patient), mode=mode, seed=seed, pace=speed)


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; prints the address once listening."""
    from app.device.emulator import DeviceEmulator

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    plant = make_sim_plant(args.patient, args.mode, args.seed, args.speed)
    emu = DeviceEmulator(
        plant, args.pairing_key, host=args.host, port=args.port, device_id=args.device_id,
        everyday_path=args.everyday_file,
    ).start()  # fmt: skip
    print(f"device emulator listening on {emu.address} (speed x{args.speed:g})", flush=True)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        done.wait()
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0
