"""The `kneetune` entry point: app.cli commands plus the server's serve and create-admin."""

from __future__ import annotations

from app import cli as app_cli

COMMANDS: tuple[str, ...] = (*app_cli.COMMANDS, "server.cmd_serve", "server.cmd_admin")


def main(argv: list[str] | None = None) -> int:
    """Parse argv (default sys.argv) and run the chosen command; returns the exit code."""
    return app_cli.main(argv, modules=COMMANDS)
