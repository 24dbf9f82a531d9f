"""`kneetune serve`: run the dashboard on uvicorn (127.0.0.1 by default).

On the first run (no user accounts yet) an admin account is created and its password printed
once; set it yourself beforehand with `kneetune create-admin`.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_command(sub: Any) -> None:
    p = sub.add_parser("serve", help="run the clinician dashboard")
    p.add_argument("--host", default=None, help="bind address (default KNEETUNE_HOST, 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="TCP port (default KNEETUNE_PORT, 8000)")
    p.add_argument(
        "--viewer-port",
        type=int,
        default=None,
        help="TCP port of the 3D walker view on 127.0.0.1 (default KNEETUNE_VIEWER_PORT, 8081; "
        "0 picks a free port); the dashboard frames the view at the port it really runs on",
    )
    p.add_argument("--no-viewer", action="store_true", help="do not start the 3D walker view")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.settings import get_settings
    from server.config import ServerSettings
    from server.main import create_app

    settings = get_settings()
    server_settings = ServerSettings()
    if args.no_viewer:
        server_settings = server_settings.model_copy(update={"viewer_enabled": False})
    if args.viewer_port is not None:
        # validated like KNEETUNE_VIEWER_PORT (0..65535): a bad port is refused, not clipped
        from pydantic import ValidationError

        try:
            server_settings = ServerSettings.model_validate(
                {**server_settings.model_dump(), "viewer_port": args.viewer_port}
            )
        except ValidationError:
            print(f"error: --viewer-port {args.viewer_port}: use 0 to 65535", file=sys.stderr)
            return 2
    from app.storage.lock import DatabaseLockedError

    try:
        app = create_app(settings, server_settings)
    except DatabaseLockedError as e:  # a second writer on this database: refuse to start
        print(f"error: {e}", file=sys.stderr, flush=True)
        return 2
    password = app.state.ctx.accounts.ensure_admin("admin")
    if password is not None:
        print(
            "First run: created the admin account\n"
            f"    username: admin\n    password: {password}\n"
            "This password is shown only once. Change it with `kneetune create-admin`.",
            flush=True,
        )
    # Hand the GIL over every 1 ms (default 5 ms): the emergency-stop thread waits less
    # behind the session workers for it (benchmarks/bench_estop.py).
    sys.setswitchinterval(0.001)
    host = args.host or settings.host
    port = args.port or settings.port
    print(
        f"kneetune dashboard on http://{host}:{port}/  (database {settings.database})", flush=True
    )
    viewer = app.state.ctx.viewer
    if viewer is not None:
        print(f"3D walker view on {viewer.origin}/ (framed by the dashboard)", flush=True)
    uvicorn.run(app, host=host, port=port, log_level="info", ws="websockets-sansio")
    return 0
