"""`python -m osl_agent`: run the OSL device agent (docs/dev/osl-agent.md).

python -m osl_agent --offline [--gait gait/default_start.csv] [--speed 1] [--port 8765]
python -m osl_agent calibrate --config /etc/osl-agent/config.json --calibration FILE
python -m osl_agent --config /etc/osl-agent/config.json --calibration FILE --host 0.0.0.0

`calibrate` runs once with the leg on the stand and is the only command that prompts; the
service never reads standard input (under systemd it has none).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path

from osl_agent.config import AgentConfig, config_json, load_config

HERE = Path(__file__).resolve().parents[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m osl_agent", description=__doc__.splitlines()[0])
    p.add_argument("command", nargs="?", choices=["run", "calibrate"], default="run",
                   help="run (default): the agent; calibrate: zero the load cell and the joint "
                   "on the stand and write --calibration (prompts)")  # fmt: skip
    p.add_argument("--calibration", default=str(HERE / "var" / "calibration.json"),
                   help="the calibration file `calibrate` writes and the agent reads "
                   "(hardware; without a valid one the knee is not ready)")  # fmt: skip
    p.add_argument("--sdk-offline", action="store_true",
                   help="the hardware path on the SDK's offline devices (constant readings): "
                   "a wiring check without a leg")  # fmt: skip
    p.add_argument(
        "--tick-log", default=None, help="CSV, one row per control tick (docs/dev/osl-agent.md)"
    )
    p.add_argument(
        "--offline", action="store_true", help="no hardware: SDK offline actuator, replayed gait"
    )
    p.add_argument("--gait", default=None, help="gait recording to replay offline (CSV)")
    p.add_argument("--speed", type=float, default=1.0, help="offline replay speed (x real time)")
    p.add_argument(
        "--ambient-c", type=float, default=21.0, help="offline thermal model ambient (deg C)"
    )
    p.add_argument("--config", default=None, help="JSON file overriding the defaults")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to listen on (0.0.0.0: every interface)"
    )
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (0: a free one)")
    p.add_argument("--pairing-key", default=os.environ.get("OSL_AGENT_PAIRING_KEY"),
                   help="pairing key (>= 8 characters; env OSL_AGENT_PAIRING_KEY); "
                   "a fresh one is printed when neither is given")  # fmt: skip
    p.add_argument("--audit-log", default=None, help="JSON lines of received sets, stops, faults")
    p.add_argument(
        "--everyday-file",
        default=None,
        help="file of the knee's everyday set, kept across power cycles (capability "
        "everyday_set); default: none",
    )
    p.add_argument("--log-dir", default=str(HERE / "var" / "log"), help="opensourceleg log files")
    p.add_argument(
        "--ready-file", default=None, help="write {address, boot_id, pid} here once listening"
    )
    p.add_argument(
        "--stats-file", default=None, help="write the loop's tick timing here at exit (JSON)"
    )
    p.add_argument(
        "--duration-s", type=float, default=None, help="stop after this much sample time (s)"
    )
    p.add_argument(
        "--print-config", action="store_true", help="print the effective config and exit"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else list(argv))
    cfg = load_config(args.config)
    if args.print_config:
        print(config_json(cfg))
        return 0
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    # the SDK's logger writes its files to the working directory unless told otherwise
    from opensourceleg.logging.logger import Logger, LogLevel

    Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    # INFO, not the SDK's DEBUG default: at DEBUG its FSM and offline stubs write a file line
    # on every tick
    Logger(log_path=args.log_dir, file_name="opensourceleg", file_level=LogLevel.INFO,
           enable_csv_logging=False)  # fmt: skip

    from osl_agent import calibration
    from osl_agent.agent import Agent
    from osl_agent.controller import format_stats
    from osl_agent.knee import DEFAULT_GAIT, GaitRecording, OslKnee, ReplayKnee

    if args.command == "calibrate":
        if args.offline:
            print("calibrate is for the leg (or --sdk-offline), not --offline", file=sys.stderr)
            return 2
        return _calibrate(cfg, args.calibration, args.sdk_offline)
    not_ready = ""
    if args.offline:
        gait = GaitRecording.load(args.gait or DEFAULT_GAIT)
        if gait.body_weight_n > 0 and args.config is None:
            cfg = load_config(None, body_weight_n=gait.body_weight_n)
        knee: OslKnee | ReplayKnee = ReplayKnee(
            cfg.hardware, cfg.rate_hz, gait, ambient_c=args.ambient_c
        )
    else:
        if args.speed != 1.0:
            print("--speed is for --offline only: a real knee runs in real time", file=sys.stderr)
            return 2
        knee = OslKnee(cfg.hardware, cfg.rate_hz, offline=args.sdk_offline)
        knee.calibration, not_ready = calibration.load(args.calibration, cfg)
        if not_ready:
            logging.getLogger("osl_agent").error("NOT READY (passive, sets refused): %s", not_ready)
    key = args.pairing_key
    if not key:
        key = secrets.token_urlsafe(9)
        print(f"pairing key: {key}  (type it into kneetune's device dialog)", flush=True)
    agent = Agent(
        cfg, knee, key, host=args.host, port=args.port, audit_path=args.audit_log,
        not_ready=not_ready, tick_log=args.tick_log, everyday_path=args.everyday_file,
    ).start()  # fmt: skip
    mode = (
        f"offline replay of {Path(args.gait or DEFAULT_GAIT).name} at x{args.speed:g}"
        if args.offline
        else "hardware"
    )
    print(f"osl-agent {cfg.device_id} ({mode}) listening on {agent.server.address}, "
          f"loop {cfg.rate_hz:g} Hz, boot {agent.server.boot_id}", flush=True)  # fmt: skip
    if args.ready_file:
        tmp = Path(args.ready_file + ".tmp")
        tmp.write_text(json.dumps({"address": agent.server.address, "boot_id": agent.server.boot_id,
                                   "pid": os.getpid()}))  # fmt: skip
        tmp.replace(args.ready_file)
    max_ticks = None if args.duration_s is None else int(args.duration_s * cfg.rate_hz)
    try:
        agent.run(speed=args.speed if args.offline else 1.0, max_ticks=max_ticks, report=True)
    finally:
        agent.close()
        stats = agent.controller.stats.summary(cfg.rate_hz * (args.speed if args.offline else 1.0))
        print("control loop:", format_stats(stats), flush=True)
        if args.stats_file:
            Path(args.stats_file).write_text(json.dumps(stats, indent=2))
    return 0


def _calibrate(cfg: AgentConfig, path: str, sdk_offline: bool) -> int:
    """Interactive, on the stand: load-cell zero and joint zero into the calibration file."""
    from osl_agent import calibration
    from osl_agent.knee import OslKnee

    knee = OslKnee(cfg.hardware, cfg.rate_hz, offline=sdk_offline)
    try:
        offset, source, zero_rad = knee.calibrate(input)
    except EOFError:
        print("calibrate prompts: run it from a terminal, not as a service", file=sys.stderr)
        return 2
    finally:
        knee.stop()
    cal = calibration.Calibration(
        created_utc=calibration.now_utc(), device_id=cfg.device_id, loadcell_offset=offset,
        joint_zero_source=source, joint_zero_rad=zero_rad, boot_id=calibration.boot_id(),
    )  # fmt: skip
    calibration.save(path, cal)
    print(f"calibration written to {path}:\n{cal.to_json()}", flush=True)
    return 0
