"""The knee's everyday parameter set, kept in a file across power cycles (capability
everyday_set, docs/device-protocol.md section 11).

At power-up the agent walks on the stored set (applied_seq 0: the device's own set) instead
of its safe set; stop, an emergency stop and a fault still put the knee on the safe set.
`everyday_store` writes a set (checked against the declared bounds, written atomically: a
temporary file, fsync, rename, then read back); `everyday_get` reads it. Both are answered
with `everyday` {ref_n, accepted, params (or null), code and detail when refused}. A file that
is missing, unreadable or outside the bounds is no everyday set (the knee boots on its safe
set, and the reason is logged).
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Final

from osl_agent import wire as w
from osl_agent.params import Bounds, Params
from osl_agent.state import DeviceState

log = logging.getLogger(__name__)

CAPABILITY: Final[str] = "everyday_set"
TYPES: Final[frozenset[str]] = frozenset({"everyday_store", "everyday_get"})


class Everyday:
    """The everyday set at `path`, checked against `bounds`."""

    def __init__(self, path: str | os.PathLike[str], bounds: Bounds) -> None:
        self.path, self.bounds = Path(path), bounds

    def load(self) -> Params | None:
        try:
            raw = json.loads(self.path.read_text(encoding="utf-8"))
            w.check_params_field("params", raw["params"])
            params = Params.from_wire(raw["params"])
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError, w.ProtocolError) as e:
            log.warning("everyday set %s ignored (unreadable): %s", self.path, e)
            return None
        bad = self.bounds.violations(params)
        if bad:
            log.warning("everyday set %s ignored (outside the bounds): %s", self.path, bad)
            return None
        return params

    def store(self, params: Params) -> Params:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        body = json.dumps({"params": params.to_wire(), "stored_at_unix_s": time.time()})
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(body)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        held = self.load()
        if held is None:
            raise OSError(f"everyday set {self.path} did not read back")
        return held

    def boot(self, state: DeviceState) -> None:
        """Power-up: the stored set becomes the device's own set (before anyone connects)."""
        held = self.load()
        if held is None:
            return
        with state.lock:
            state.params = held
            state.immediate = (0, held)
        log.info("walking on the everyday set from %s", self.path)

    def welcome(self) -> dict[str, Any]:
        held = self.load()
        return {"everyday_params": None if held is None else held.to_wire()}

    def answer(self, msg: dict[str, Any]) -> dict[str, Any]:
        """The `everyday` reply fields to an everyday_store / everyday_get."""
        n = msg["n"]
        if msg["type"] == "everyday_get":
            held = self.load()
            return {
                "ref_n": n,
                "accepted": True,
                "params": None if held is None else held.to_wire(),
            }
        params = Params.from_wire(msg["params"])
        bad = self.bounds.violations(params)
        if bad:
            return {"ref_n": n, "accepted": False, "code": w.ErrorCode.OUT_OF_BOUNDS.value,
                    "detail": "; ".join(bad), "params": None}  # fmt: skip
        try:
            stored = self.store(params)
        except OSError as e:
            return {"ref_n": n, "accepted": False, "code": w.ErrorCode.INTERNAL.value,
                    "detail": f"everyday set not stored: {e}", "params": None}  # fmt: skip
        log.info("everyday set stored in %s", self.path)
        return {"ref_n": n, "accepted": True, "params": stored.to_wire()}


def welcome_fields(everyday: Everyday | None) -> dict[str, Any]:
    """The welcome's capabilities and everyday_params (none without an everyday file)."""
    caps = ["resend", "estop_latch"]
    if everyday is None:
        return {"capabilities": caps}
    return {"capabilities": [*caps, CAPABILITY], **everyday.welcome()}


def reply(everyday: Everyday | None, msg: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """(type, fields) answering an everyday message: `everyday`, or an UNKNOWN_TYPE error
    on an agent without an everyday file."""
    if everyday is None:
        detail = f"{msg['type']}: this device has no capability {CAPABILITY}"
        return "error", {
            "code": w.ErrorCode.UNKNOWN_TYPE.value,
            "detail": detail,
            "ref_n": msg["n"],
        }
    return "everyday", everyday.answer(msg)
