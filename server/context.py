"""The objects one running dashboard shares between its routes (held on app.state.ctx)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from app.accounts import Accounts
from app.bus import Bus
from app.pretrain import PretrainJobs
from app.settings import Settings
from app.storage.store import Store
from server.config import ServerSettings
from server.hardening.revocation import StreamRegistry
from server.hardening.throttle import LoginThrottle

if TYPE_CHECKING:
    from app.session.manager import SessionManager
    from server.viewer.scene import Viewer3D


@dataclass
class Context:
    """Settings, storage, bus, accounts, sessions, pre-training jobs and the optional 3D view."""

    settings: Settings
    server: ServerSettings
    store: Store
    bus: Bus
    accounts: Accounts
    manager: SessionManager
    jobs: PretrainJobs
    viewer: Viewer3D | None = None
    throttle: LoginThrottle = field(default_factory=LoginThrottle)
    estop_pool: ThreadPoolExecutor = field(
        default_factory=lambda: ThreadPoolExecutor(4, thread_name_prefix="estop")
    )  # the emergency stop's own lane: never shared with other requests
    hash_pool: ThreadPoolExecutor | None = None  # login / token: bounded password hashing
    streams: StreamRegistry = field(default_factory=StreamRegistry)
