"""Settings of the web edge (server layer only), read from KNEETUNE_* environment variables.

The application settings (data directory, database path, session limits) live in
app.settings.Settings; these fields concern only HTTP, the browser cookie and the 3D view.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"


class ServerSettings(BaseSettings):
    """Web edge settings; every field can be set as KNEETUNE_<NAME> in the environment."""

    model_config = SettingsConfigDict(env_prefix="KNEETUNE_", extra="ignore")

    viewer_enabled: bool = Field(
        default=True,
        description="start the viser 3D walker view (127.0.0.1) and embed it in the page",
    )
    viewer_port: int = Field(default=8081, ge=0, le=65535, description="port of the viser 3D view")
    max_body_bytes: int = Field(
        default=2_000_000, ge=1024, description="largest accepted request body in bytes (else 413)"
    )
    token_ttl_s: float = Field(
        default=12 * 3600.0, gt=0, description="lifetime of a login cookie or bearer token in s"
    )
    cookie_secure: bool = Field(
        default=False, description="mark the session cookie Secure (set when served over HTTPS)"
    )
    cookie_name: str = Field(default="kneetune_session", description="name of the session cookie")
    stream_queue_messages: int = Field(
        default=2048, ge=16, description="per-viewer WebSocket send queue bound in messages"
    )
    static_dir: Path = Field(default=STATIC_DIR, description="directory of the browser UI files")
    hash_concurrency: int = Field(
        default=1,
        ge=1,
        le=64,
        description="password hashes (argon2, ~64 MiB and tens of ms of CPU each) computed at "
        "once; further logins wait in their own queue, never in front of session control",
    )
