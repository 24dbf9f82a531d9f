"""kneetune command line (`python -m app`): application commands.

Each command lives in its own module listed in COMMANDS; the module defines
`add_command(subparsers)` which registers a subparser with `set_defaults(func=handler)`,
where handler(args) -> int is the exit code. server/cli.py extends this list with the
commands of the server layer (serve, create-admin) for the `kneetune` entry point.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

COMMANDS: tuple[str, ...] = (
    "app.demo",  # kneetune demo
    "app.datacli",  # kneetune export / import / record / pretrain
    "app.device.cli",  # kneetune device-emulator
)


def build_parser(modules: Sequence[str] = COMMANDS) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="kneetune", description="kneetune: PICE knee tuning")
    sub = p.add_subparsers(dest="command", required=True)
    for name in modules:
        importlib.import_module(name).add_command(sub)
    return p


def main(argv: list[str] | None = None, modules: Sequence[str] = COMMANDS) -> int:
    """Run one command; an application error (a refused database, bad input) is printed as
    one line naming the problem and its fix, exit code 2, never a traceback."""
    from app.errors import KneetuneError

    args = build_parser(modules).parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(args.func(args))
    except KneetuneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
