"""The one Settings object of kneetune, read from ``KNEETUNE_*`` environment variables.

Tests build their own ``Settings(data_dir=tmp_path)``; the rest of the code calls
``get_settings()`` once at its edge (CLI, server factory) and passes the object down.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Application settings; every field can be set as ``KNEETUNE_<FIELD>`` (upper case)."""

    model_config = SettingsConfigDict(
        env_prefix="KNEETUNE_", extra="ignore", env_parse_none_str="null"
    )

    data_dir: Path = Field(
        default=Path("data"),
        description="Directory for the database, exports and recordings (created on use).",
    )
    db_path: Path | None = Field(
        default=None,
        description="SQLite database file; default <data_dir>/kneetune.db.",
    )
    host: str = Field(default="127.0.0.1", description="Address the dashboard binds to.")
    port: int = Field(default=8000, ge=1, le=65535, description="TCP port of the dashboard.")
    max_updates: int = Field(
        default=135,
        ge=1,
        le=10_000,
        description="Limit of impedance updates of a session whose spec gives none "
        "(the paper's 135).",
    )
    cycles_per_update: int = Field(
        default=4,
        ge=1,
        le=20,
        description="Gait cycles walked and averaged per update, for a spec that gives none.",
    )
    safety_bound_deg: float = Field(
        default=12.0,
        gt=0,
        le=90,
        description="Peak error (deg) beyond which parameters are reset: the default of every "
        "session and its upper limit (a session may only tighten it).",
    )
    link_poll_s: float = Field(
        default=0.5, gt=0, description="Interval (s) at which a lost device link is re-polled."
    )
    sim_pace: float | None = Field(
        default=1.0,
        gt=0,
        le=1000,
        description="Pace of a simulated plant whose session spec gives none: 1.0 real time, "
        "2.0 twice as fast; KNEETUNE_SIM_PACE=null as fast as possible.",
    )
    exports_dir: Path | None = Field(
        default=None, description="Where exports and .rrd files go; default <data_dir>/exports."
    )

    @model_validator(mode="after")
    def _fill_paths(self) -> Settings:
        if self.db_path is None:
            self.db_path = self.data_dir / "kneetune.db"
        if self.exports_dir is None:
            self.exports_dir = self.data_dir / "exports"
        return self

    @property
    def database(self) -> Path:
        """The resolved database path (db_path, or the default inside data_dir)."""
        assert self.db_path is not None
        return self.db_path

    @property
    def exports(self) -> Path:
        """The resolved export directory."""
        assert self.exports_dir is not None
        return self.exports_dir


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Settings from the environment, read once per process."""
    return Settings()
