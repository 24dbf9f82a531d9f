"""DeviceLinkPlant: the Plant interface over device protocol v1 (docs/device-protocol.md).

The session engine calls this plant synchronously from a worker thread. The WebSocket client
runs on a private asyncio loop in its own thread (app.device.link.Link); this class only
waits on its condition variable. Safety: apply() checks the device's declared bounds and
refuses before anything is sent; the device checks again. Parameter sets carry sequence
numbers, are retried until acknowledged, and every returned gait cycle ran entirely under
the last acknowledged set (its param_seq). Link loss surfaces as plant.types.LinkLostError
from walk(); is_linked() reports the link and the link reconnects by itself.
"""

from __future__ import annotations

import logging
import time
import uuid
from typing import Any

from app.device.link import DeviceAddressError, DeviceAuthError, Link
from app.device.messages import cycle_from_wire, params_from_wire
from app.device.protocol import ACK_TIMEOUT_S, PARAM_ATTEMPTS
from plant.protocol import EVERYDAY_SET, Plant
from plant.types import (
    EmergencyStopLatchedError,
    GaitCycle,
    ImpedanceParams,
    LinkLostError,
    OutOfBoundsError,
    PlantDescription,
    PlantError,
    PlantFaultError,
)

log = logging.getLogger(__name__)

ACK_WINDOW_MAX_S = 4.0
"""The longest acknowledgment window (s) per attempt that a slow device can earn."""
ACK_WINDOW_FACTOR = 3.0
"""The first attempt's window is this many times the last acknowledgment's latency (s, from
the (re)send it answered), at least ACK_TIMEOUT_S; each further attempt doubles it."""

__all__ = ["DeviceAddressError", "DeviceAuthError", "DeviceLinkPlant"]


class DeviceLinkPlant(Plant):
    """A prosthesis (or the emulator) reached at `address` (ws://host:port).

    Args:
        address: WebSocket URL of the device, e.g. "ws://127.0.0.1:8765".
        pairing_key: the key shown by the device; authenticates both sides.
        timeout_s: how long (s) the constructor waits for the first handshake.
        cycle_timeout_s: walk() raises PlantFaultError when the linked device sends no
            usable gait cycle for this long (s) (patient not walking).

    Raises (constructor): LinkLostError when no device answers within timeout_s;
    DeviceAuthError when the device rejects the pairing key (or it is under 8 characters);
    DeviceAddressError at the first attempt when the address can never be connected to (a
    host name the resolver refuses, a port out of range; new sessions are checked earlier,
    app.device.address).
    """

    def __init__(
        self,
        address: str,
        pairing_key: str,
        timeout_s: float = 5.0,
        cycle_timeout_s: float = 30.0,
    ) -> None:
        self.address = address
        self.cycle_timeout_s = cycle_timeout_s
        try:
            self.link = Link(address, pairing_key, client_id=f"kneetune-{uuid.uuid4().hex[:12]}")
        except ValueError as e:  # pairing key too short: nothing was opened
            raise DeviceAuthError(f"pairing_key: {e}") from None
        self._returned = 0
        self._stopped = False
        self.last_estop_latency_s: float | None = None
        self.ack_window_s = ACK_TIMEOUT_S  # adaptive per attempt (parameter sets only)
        self.link.start()
        if not self.link.wait_linked(timeout_s):
            err, bad_address = self.link.auth_error, self.link.address_error
            self.link.close()
            if err is not None:
                raise DeviceAuthError(err)
            if bad_address is not None:
                raise DeviceAddressError(bad_address)
            raise LinkLostError(
                f"no device answered at {address} within {timeout_s:g} s: check that the "
                "device (or `kneetune device-emulator`) is running and the address is right"
            )
        not_ready = self.link.not_ready()
        if not_ready:  # the device must be fixed at the device: no session can walk it
            self.link.close()
            raise PlantFaultError(f"device at {address} is not ready: {not_ready}")

    # ---- Plant protocol -------------------------------------------------------------------
    def describe(self) -> PlantDescription:
        return self.link.description()

    @property
    def params(self) -> ImpedanceParams:
        """The last parameter set the device acknowledged (before any: what it reported)."""
        return self.link.acked_params()

    def is_linked(self) -> bool:
        """True while the handshake is done and the device's heartbeats arrive in time."""
        return self.link.linked

    def apply(self, params: ImpedanceParams) -> None:
        """Validate against the declared bounds, then send and wait for the acknowledgment.

        Raises OutOfBoundsError (nothing sent) or, when the device refuses, OutOfBoundsError
        / PlantFaultError with its code. When the link is down or no acknowledgment comes
        after PARAM_ATTEMPTS attempts, the set stays pending: it is re-sent on reconnection
        and the next walk() raises LinkLostError until it is acknowledged.
        """
        self._check_open()
        self.describe().bounds.check(params)
        self._check_latch()
        if self.link.already_applied(params):
            return
        self.link.set_desired(params, reset=False)
        self._confirm(raise_link=False)

    def reset_to_safe(self) -> None:
        """Apply the device's safe parameters as a plain param_set. It never sends the wire
        `reset_to_safe` (which clears a latch in protocol v1: only release_emergency_stop()
        sends it); while latched the device holds its safe set already, and nothing is sent."""
        self._check_open()
        if self.link.latched() or self.link.estop_pending():
            return
        self.apply(self.describe().safe_params)

    def walk(self, n_cycles: int) -> list[GaitCycle]:
        """The next n complete gait cycles walked under the last acknowledged parameters.

        Raises LinkLostError when the link drops or the pending set cannot be acknowledged
        (cycles collected so far are kept for the next call, so none is lost),
        PlantFaultError on a fatal device fault, an estop, or cycle_timeout_s without cycles.
        """
        if n_cycles < 0:
            raise ValueError(f"n_cycles must be >= 0, got {n_cycles}")
        self._check_open()
        self._check_latch()
        self._confirm(raise_link=True)
        seq = self.link.desired_seq()
        got: list[dict[str, Any]] = []
        deadline = time.monotonic() + self.cycle_timeout_s
        try:
            while len(got) < n_cycles:
                got += self.link.take_cycles(seq, n_cycles - len(got), timeout_s=0.05)
                if len(got) >= n_cycles:
                    break
                self._check_open()
                if not self.link.linked:
                    raise LinkLostError(
                        f"device link to {self.address} lost (no heartbeat); tuning must "
                        "pause until is_linked() is True again"
                    )
                if self.link.desired_seq() != seq:
                    # superseded (reset_to_safe from another thread, or re-sent with a new
                    # number after a reboot): only cycles under the new set count
                    seq, got = self.link.desired_seq(), []
                    self.link.count("walks_restarted")
                self._check_fault()
                if time.monotonic() > deadline:
                    raise PlantFaultError(
                        f"no gait cycle from the device for {self.cycle_timeout_s:g} s: is "
                        "the patient walking? (cycle_timeout_s)"
                    )
        except BaseException:
            self.link.put_back(got)
            raise
        out = []
        for w in got:
            out.append(cycle_from_wire(w, index=self._returned))
            self._returned += 1
        return out

    def stop(self) -> None:
        """Stop the knee into its safe parameters (stop, not latched) and close the link.
        A latched device gets nothing (its latch already holds the safe set)."""
        if self._stopped:
            return
        self._stopped = True
        if self.link.estop_pending():
            log.error("closing the link to %s with an unconfirmed emergency stop", self.address)
        if self.link.linked and not self.link.latched():
            try:
                self.link.send_stop(emergency=False, reason="session end", timeout_s=1.0)
            except LinkLostError as e:
                log.warning("stop not acknowledged: %s", e)
        self.link.close()

    def hold(self, params: ImpedanceParams) -> ImpedanceParams:
        """End of a session keeping `params`: apply them (acknowledged), then close the link
        without a stop, so the device keeps walking on its last applied set (section 7, link
        loss). Returns what the device then holds: the last set it acknowledged (the set
        before, when this one could not be confirmed)."""
        if not self._stopped:
            try:
                self.apply(params)
            except (LinkLostError, PlantFaultError, OutOfBoundsError) as e:
                log.warning("keeping %s on the knee failed: %s", params, e)
            self.close()
        return self.params

    def holds(self) -> ImpedanceParams:
        """What the device holds: its last acknowledged set, else what its welcome said."""
        return self.params

    def store_everyday(self, params: ImpedanceParams) -> ImpedanceParams | None:
        """Write `params` as the device's everyday set (capability everyday_set: it walks on
        them after every power-up; docs/device-protocol.md section 11) and return the set the
        device reports it stored. None when the device has no such capability (the set then
        lasts until it is switched off). Raises OutOfBoundsError (nothing sent) or PlantError
        when the device refuses or does not answer."""
        self._check_open()
        desc = self.describe()
        if EVERYDAY_SET not in desc.capabilities:
            return None
        desc.bounds.check(params)
        reply = self.link.everyday_request(
            "everyday_store", {"params": params.to_mapping()}, timeout_s=2.0
        )
        if not reply["accepted"] or reply.get("params") is None:
            raise PlantError(
                f"device did not store the everyday set: {reply.get('code', 'REFUSED')} "
                f"{reply.get('detail', '')}"
            )
        return params_from_wire(reply["params"])

    def everyday(self) -> ImpedanceParams | None:
        """The everyday set the device reports it stores (None: none stored, or no such
        capability)."""
        self._check_open()
        if EVERYDAY_SET not in self.describe().capabilities:
            return None
        reply = self.link.everyday_request("everyday_get", {}, timeout_s=2.0)
        got = reply.get("params")
        return None if got is None else params_from_wire(got)

    def emergency_stop(self, reason: str = "clinician emergency stop") -> bool:
        """Send the latched stop (`stop`, emergency true) and wait up to 1 s for stop_ack.

        True when the device acknowledged the latch. False when the link is down (or no
        acknowledgment came): the stop stays pending, is sent first after the next handshake,
        and is_latched() turns True once the device confirms it. Any pending parameter set
        is dropped. Clear the latch only with release_emergency_stop().
        """
        if self._stopped:  # the link is closed: nothing can be sent any more
            return self.link.latched()
        latency_s = self.link.emergency_stop(reason, timeout_s=1.0)
        self.last_estop_latency_s = latency_s
        return latency_s is not None

    def release_emergency_stop(self) -> None:
        """The clinician's explicit release: the wire `reset_to_safe` (safe set, latch
        cleared, walking resumes), acknowledged before this returns. Raises LinkLostError
        while the link is down or unacknowledged (nothing stays pending: a release is never
        sent by itself after a reconnection)."""
        self.release_latch(None)

    def latch_epoch(self) -> int:
        """Emergency stops sent so far (counted before each is sent)."""
        return self.link.estop_count()

    def release_latch(self, epoch: int | None) -> None:
        """release_emergency_stop() for the latch of `epoch` e-stops (None: whatever latch):
        refused with EmergencyStopLatchedError, nothing sent or the stop sent after it, when
        an emergency stop came since."""
        self._check_open()
        if not self.link.linked:
            raise LinkLostError(f"device link to {self.address} is down: cannot release yet")
        if self.link.estop_pending():
            raise LinkLostError("the emergency stop is not confirmed by the device yet")
        self.link.set_desired(self.describe().safe_params, reset=True, estops=epoch)
        try:
            self._confirm(raise_link=True)
        except BaseException:
            self.link.drop_desired()
            raise

    def is_latched(self) -> bool:
        """True while the device reports its emergency-stop latch (ours or its own)."""
        return self.link.latched()

    def take_faults(self) -> list[dict[str, Any]]:
        """Every fault the device reported since the last call (code, detail, fatal)."""
        return self.link.take_faults()

    # ---- close and device_id (Plant members with a default), then the link's own ------------
    def close(self) -> None:
        """Close the link without sending anything (a latched knee keeps its latch)."""
        self._stopped = True
        self.link.close()

    @property
    def device_id(self) -> str | None:
        """The device's id from its last welcome."""
        return self.link.device_id

    def stats(self) -> dict[str, Any]:
        """Counters of the link: rejected frames by code, retries, losses, reconnects, ..."""
        return self.link.stats_snapshot()

    # ---- internals ------------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._stopped:
            raise PlantFaultError("device link plant was stopped; create a new one")

    def _check_latch(self) -> None:
        if self.link.latched() or self.link.estop_pending():
            raise EmergencyStopLatchedError(
                "device is emergency-stopped (latched); only release_emergency_stop() clears it"
            )

    def _check_fault(self) -> None:
        self._check_latch()
        fault = self.link.take_fatal_fault()
        if fault is not None:
            raise PlantFaultError(f"device fault {fault['code']}: {fault['detail']}")

    def _confirm(self, raise_link: bool) -> None:
        """Make sure the desired set is acknowledged (retrying), or raise/leave pending."""
        for attempt in range(PARAM_ATTEMPTS):
            sent_at = time.monotonic()  # the (re)send this attempt waits for
            window_s = min(self.ack_window_s * 2**attempt, ACK_WINDOW_MAX_S)
            ack = self.link.wait_ack(window_s, resend=attempt > 0)
            if ack is None:
                if not self.link.linked:
                    break
                continue
            latency_s = time.monotonic() - sent_at
            self.ack_window_s = min(max(ACK_TIMEOUT_S, ACK_WINDOW_FACTOR * latency_s),
                                    ACK_WINDOW_MAX_S)  # fmt: skip
            if ack["accepted"]:
                return
            code, detail = ack.get("code", "REFUSED"), ack.get("detail", "")
            self.link.clear_desired()
            if code == "OUT_OF_BOUNDS":
                raise OutOfBoundsError(f"device refused the parameters: {detail}")
            if code == "SUPERSEDED":
                raise EmergencyStopLatchedError(f"release not sent: {detail}")
            if code == "ESTOPPED":
                raise EmergencyStopLatchedError(
                    "device is emergency-stopped (latched); only release_emergency_stop() clears it"
                )
            raise PlantFaultError(f"device refused parameter set: {code} {detail}")
        seq = self.link.desired_seq()
        msg = (
            f"parameter set seq {seq} not acknowledged by {self.address} after "
            f"{PARAM_ATTEMPTS} attempts; it stays pending and is re-sent on reconnection"
        )
        self.link.count("unacked_surfaced")
        if raise_link:
            raise LinkLostError(msg)
        log.warning(msg)
