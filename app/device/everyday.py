"""The emulated device's everyday parameter set, stored in a file across restarts
(capability everyday_set, docs/device-protocol.md section 11).

The file holds `{"params": {...}, "stored_at_unix_s": t}`. It is written atomically (a
temporary file in the same directory, fsync, rename), so a power cut leaves either the old
set or the new one. A file that is missing, unreadable or outside the device's bounds is no
everyday set: the device boots on its safe set and logs why.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

from app.device.errors import ProtocolError
from app.device.messages import params_from_wire, validate_params
from plant.types import ImpedanceParams, ParamBounds

log = logging.getLogger(__name__)


class EverydayFile:
    """The everyday set of one emulated device, at `path`."""

    def __init__(self, path: str | os.PathLike[str], bounds: ParamBounds) -> None:
        self.path, self.bounds = Path(path), bounds

    def load(self) -> ImpedanceParams | None:
        """The stored set, or None (no file, unreadable, or outside the bounds)."""
        try:
            raw = json.loads(self.path.read_text(encoding="utf-8"))
            validate_params("params", raw["params"])
            params = params_from_wire(raw["params"])
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError, ProtocolError) as e:
            log.warning("everyday set %s ignored (unreadable): %s", self.path, e)
            return None
        bad = self.bounds.violations(params)
        if bad:
            log.warning("everyday set %s ignored (outside the bounds): %s", self.path, bad)
            return None
        return params

    def store(self, params: ImpedanceParams) -> ImpedanceParams:
        """Write `params` durably (bounds checked by the caller) and return what the file now
        holds, read back."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        body = json.dumps({"params": params.to_mapping(), "stored_at_unix_s": time.time()})
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(body)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        held = self.load()
        if held is None:
            raise OSError(f"everyday set {self.path} did not read back")
        return held
