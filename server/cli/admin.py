"""`kneetune create-admin`: create the admin account or reset its password.

The password comes from --password-env (name of an environment variable) or is asked for
twice on the terminal; it is never taken from the command line itself, where it would end up
in the shell history.
"""

from __future__ import annotations

import argparse
import getpass
import os
import sys
from typing import Any


def add_command(sub: Any) -> None:
    p = sub.add_parser("create-admin", help="create the admin account or reset its password")
    p.add_argument("--username", default="admin", help="admin username (default admin)")
    p.add_argument(
        "--password-env",
        default=None,
        metavar="VAR",
        help="read the password from this environment variable instead of prompting",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.accounts import Accounts
    from app.errors import KneetuneError
    from app.settings import get_settings
    from app.storage.store import Store

    if args.password_env:
        password = os.environ.get(args.password_env, "")
        if not password:
            print(f"environment variable {args.password_env} is empty or unset", file=sys.stderr)
            return 2
    else:
        password = getpass.getpass("New admin password: ")
        if password != getpass.getpass("Repeat it: "):
            print("the two passwords differ; nothing changed", file=sys.stderr)
            return 2
    try:
        store = Store(get_settings().database, writer=True)
    except KneetuneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        user = Accounts(store).set_admin(args.username, password)
    except KneetuneError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        store.close()
    print(f"admin account {user.username!r} is ready")
    return 0
