"""One running session in the manager: its worker thread, mailbox, plant and engine."""

from __future__ import annotations

import threading
from dataclasses import dataclass

from app.session.control import Control
from app.session.engine import SessionEngine
from plant.protocol import Plant


@dataclass
class Worker:
    """What app.session.manager.SessionManager keeps for a session that runs in this process."""

    thread: threading.Thread
    control: Control
    plant: Plant
    engine: SessionEngine
