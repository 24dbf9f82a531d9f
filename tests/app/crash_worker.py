"""Subprocess body of the crash test: run a fake-plant session until killed.

Usage: python -m tests.app.crash_worker DB_PATH MAX_UPDATES. Prints the session id, then runs.
"""

from __future__ import annotations

import sys

from app.bus import Bus
from app.session.manager import SessionManager
from app.storage.store import Store
from tests.fakes import START, FakePlant


def main() -> None:
    store = Store(sys.argv[1])
    mgr = SessionManager(
        store,
        Bus(),
        plant_factory=lambda spec, patient, mode, seed, sid: FakePlant(seed, delay_s=0.03),
    )
    patient = store.create_patient({"name": "Crash Test"})
    s = mgr.create(
        {
            "patient_id": patient["id"],
            "initial_params": START.to_mapping(),
            "max_updates": int(sys.argv[2]),
            "seed": 7,
        },
        "tester",
    )
    print(s["id"], flush=True)
    mgr.start(s["id"], "tester")
    mgr.wait(s["id"])


if __name__ == "__main__":
    main()
