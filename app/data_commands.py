"""Data commands: `kneetune export | import | record | pretrain` on the settings' database.

Headless counterparts of the dashboard's export, import, recording and pre-training, for
research pipelines. Typed errors print their message and fix and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from app.errors import KneetuneError
from app.settings import get_settings
from app.storage.store import Store
from tuner.state_registry import STATE_KINDS


def _guard(
    fn: Callable[[argparse.Namespace, Store], int], writes: bool = False
) -> Callable[[argparse.Namespace], int]:
    """Run fn on the settings' database; a command that writes takes the writer lock."""

    def handler(args: argparse.Namespace) -> int:
        try:
            store = Store(get_settings().database, writer=writes)
        except KneetuneError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        try:
            return fn(args, store)
        except KneetuneError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        finally:
            store.close()

    return handler


def _export(args: argparse.Namespace, store: Store) -> int:
    from app.storage.c3d import export_c3d, export_c3d_zip
    from app.storage.export import export_json, export_zip

    writers = {"json": export_json, "zip": export_zip, "c3d": export_c3d, "c3d.zip": export_c3d_zip}
    data = writers[args.format](store, args.session_id)
    out = Path(args.out or f"session-{args.session_id}.{args.format}")
    out.write_bytes(data)
    print(out)
    return 0


def _import(args: argparse.Namespace, store: Store) -> int:
    from app.storage.export import import_session

    print(import_session(store, Path(args.file)))  # streamed, with a size limit
    return 0


def _record(args: argparse.Namespace, store: Store) -> int:
    from app.storage.recording import write_rrd

    print(write_rrd(store, args.session_id, args.out or f"session-{args.session_id}.rrd"))
    return 0


def _pretrain(args: argparse.Namespace, store: Store) -> int:
    from app.pretrain import pretrain

    pid = pretrain(
        store,
        {
            "patient_ids": args.patient or None,
            "session_ids": args.session or None,
            "mode": args.mode,
            "features": args.features,
            "algorithm": args.algorithm,
            "name": args.name,
        },
        actor="cli",
    )
    print(pid)
    return 0


def add_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "export", help="export a session as JSON, as CSV tables in a zip, or its cycles as C3D"
    )
    p.add_argument("session_id", help="id of the session to export (see GET /api/sessions)")
    p.add_argument(
        "--format",
        choices=("json", "zip", "c3d", "c3d.zip"),
        default="json",
        help="json: one document; zip: one CSV file per table; c3d: the gait cycles for "
        "gait-lab software (knee angle, velocity, load, phase, gait events; not importable); "
        "c3d.zip: one C3D file per impedance update, for sessions longer than one C3D file "
        "holds (default json)",
    )
    p.add_argument("--out", default=None, help="file to write (default session-<id>.<format>)")
    p.set_defaults(func=_guard(_export))
    p = sub.add_parser("import", help="import an exported session (JSON or zip) as a new one")
    p.add_argument("file", help="a file written by `kneetune export` (.json or .zip)")
    p.set_defaults(func=_guard(_import, writes=True))
    p = sub.add_parser("record", help="write a session's Rerun .rrd recording")
    p.add_argument("session_id", help="id of the session to record")
    p.add_argument("--out", default=None, help="file to write (default session-<id>.rrd)")
    p.set_defaults(func=_guard(_record))
    p = sub.add_parser("pretrain", help="offline PICE from stored samples; prints the policy id")
    p.add_argument("--patient", action="append", default=[], help="patient id (repeatable)")
    p.add_argument("--session", action="append", default=[], help="session id (repeatable)")
    p.add_argument(
        "--mode", default="level", help="walking mode of the samples: level, ramp_up, ramp_down"
    )
    p.add_argument(
        "--features",
        choices=tuple(STATE_KINDS),
        default="time",
        help="state: time (peak errors) or harmonic (Fourier coefficients) (default time)",
    )
    p.add_argument(
        "--algorithm",
        choices=("pice", "lspi"),
        default="pice",
        help="pice: PSD-constrained policy iteration; lspi: the unconstrained baseline",
    )
    p.add_argument("--name", default="", help="a label stored with the policy")
    p.set_defaults(func=_guard(_pretrain, writes=True))
