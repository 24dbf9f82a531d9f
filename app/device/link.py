"""Client side of device protocol v1: connection, handshake, heartbeats, reconnection.

Link owns a private asyncio loop in a daemon thread. Callers (DeviceLinkPlant, in the
session engine's worker thread) only touch the shared state under `_cond` and schedule
sends with call_soon_threadsafe. Received cycles are kept by device index; gaps (a dropped
or corrupt frame) are re-requested with `resend`, duplicates are ignored, so each cycle the
device walked is delivered once, in order.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Any

from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI

from app.device import messages as m
from app.device.errors import ErrorCode, ProtocolError
from app.device.inbox import CycleInbox
from app.device.loopthread import LoopThread
from app.device.protocol import (
    HEARTBEAT_INTERVAL_S,
    HEARTBEAT_TIMEOUT_S,
    MAX_FRAME_BYTES,
    PROTOCOL_VERSION,
    SUBPROTOCOL,
    FrameCounter,
    Outbox,
    Sender,
    derive_session_key,
    new_nonce,
    pairing_key_bytes,
    unseal,
)
from plant.types import ImpedanceParams, LinkLostError, PlantDescription, PlantFaultError

log = logging.getLogger(__name__)

ESTOP_FAULT = "ESTOP"
"""Fault code with which a device reports its own (device-side) emergency stop."""
RESEND_INTERVAL_S = 0.1
"""At most one resend request per this interval (s) while a gap is open."""
HANDSHAKE_TIMEOUT_S = 1.5
"""The client gives up on a connection whose welcome does not arrive within this time (s)."""
ESTOP_RESENDS = 5
"""How many times an emergency stop the device refused (`error` naming its n) is sent again."""
LATCH_HOLD_S = 2.0
"""How long (s) an acknowledged latch transition outranks heartbeats and statuses that
contradict it (frames the device had queued before it sent the urgent ack)."""


class DeviceAuthError(PlantFaultError):
    """The device rejected the pairing key (or its reply failed authentication)."""


class DeviceAddressError(PlantFaultError):
    """The address can never be connected to as written (a host name the resolver refuses, a
    port out of range): reported once, never retried (a new session's address is checked
    when it is created, app.device.address)."""


@dataclass
class _Desired:
    seq: int
    params: ImpedanceParams
    reset: bool
    ack: dict[str, Any] | None = None
    estops: int | None = None  # a release: the e-stop count it clears (a later one wins)


class _Conn:
    def __init__(self, ws: ClientConnection, key: bytes) -> None:
        self.ws, self.key = ws, key
        self.outbox = Outbox(Sender(key), ws.send)
        self.counter = FrameCounter()
        self.last_rx = time.monotonic()
        self.last_resend = 0.0


class Link:
    """Self-healing connection to one device; shared state guarded by `_cond`."""

    def __init__(self, address: str, pairing_key: str, client_id: str) -> None:
        self.address, self.client_id = address, client_id
        self._key = pairing_key_bytes(pairing_key)
        self._cond = threading.Condition()
        self._linked = False
        self.auth_error: str | None = None
        self.address_error: str | None = None
        self._desc: PlantDescription | None = None
        self._welcome_params: ImpedanceParams | None = None
        self._boot_id = ""
        self._seq = 0
        self._desired: _Desired | None = None
        self._acked: _Desired | None = None
        self._device_applied = 0
        self._latched = False
        self._not_ready = ""  # the device's optional `not_ready` reason ("" when ready)
        # (latch value, monotonic deadline in s) of the last explicit latch transition (stop_ack,
        # release ack, ESTOP fault) until a heartbeat or status confirms it: the device answers
        # urgent frames first, so a snapshot queued before the ack may arrive after it.
        self._latch_hold: tuple[bool, float] | None = None
        self._estop_pending: str | None = None  # reason of an unconfirmed emergency stop
        # emergency stops requested, counted before each is sent: a release made for an older
        # count is never sent (docs/device-protocol.md section 7, "Stop and release")
        self._estops = 0
        self._estop_resends = 0  # re-sends of the current e-stop after a device's refusal
        self.device_id: str | None = None  # from the last welcome
        self._stop_acks: list[tuple[float, dict[str, Any]]] = []
        self._everyday: list[dict[str, Any]] = []  # `everyday` replies (capability everyday_set)
        self._fatal: dict[str, Any] | None = None
        self._faults: deque[dict[str, Any]] = deque(maxlen=256)  # every fault, for the engine
        self._stats: Counter[str] = Counter()
        self._inbox = CycleInbox(self._stats)
        self.sent: list[tuple[str, int, dict[str, Any] | None]] = []  # audit of param frames
        self._closing = False
        self._conn: _Conn | None = None
        self._lt = LoopThread("device-link")
        self._loop = self._lt.loop

    # ---- caller thread --------------------------------------------------------------------
    def start(self) -> None:
        self._lt.start()
        self._lt.spawn(self._manager())

    def close(self) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify_all()
        self._lt.close()

    @property
    def linked(self) -> bool:
        with self._cond:
            return self._linked

    def wait_linked(self, timeout_s: float) -> bool:
        """True once linked; False after timeout_s (s) or once the key or address is refused."""
        with self._cond:
            self._cond.wait_for(
                lambda: self._linked or (self.auth_error or self.address_error) is not None,
                timeout_s,
            )
            return self._linked

    def not_ready(self) -> str:
        """Why the device says it cannot walk (its optional `not_ready`), "" when ready."""
        with self._cond:
            return self._not_ready

    def description(self) -> PlantDescription:
        with self._cond:
            if self._desc is None:
                raise LinkLostError(f"no handshake with {self.address} yet")
            return self._desc

    def already_applied(self, params: ImpedanceParams) -> bool:
        with self._cond:
            d = self._desired
            return bool(
                self._linked and not self._latched and d is not None and d.ack is not None
                and d.ack["accepted"] and d.params == params and not d.reset
                and self._device_applied == d.seq
            )  # fmt: skip

    def set_desired(self, params: ImpedanceParams, reset: bool, estops: int | None = None) -> None:
        """Send a set (or, reset, the release of the latch made for `estops` e-stops)."""
        with self._cond:
            self._seq += 1
            self._desired = _Desired(self._seq, params, reset, estops=estops)
        self._lt.call(self._send_desired)

    def estop_count(self) -> int:
        """Emergency stops requested on this link so far (counted before each is sent)."""
        with self._cond:
            return self._estops

    def acked_params(self) -> ImpedanceParams:
        with self._cond:
            if self._acked is not None:
                return self._acked.params
            if self._welcome_params is None:
                raise LinkLostError(f"no handshake with {self.address} yet")
            return self._welcome_params

    def desired_seq(self) -> int | None:
        with self._cond:
            return None if self._desired is None else self._desired.seq

    def clear_desired(self) -> None:
        """After a refusal: the desired set is the last accepted one again."""
        with self._cond:
            self._desired = self._acked

    def wait_ack(self, timeout_s: float, resend: bool) -> dict[str, Any] | None:
        """The desired set's acknowledgment, or None on timeout or while unlinked."""
        if resend:
            self.count("param_retries")
            self._lt.call(self._send_desired)
        with self._cond:
            if self._desired is None:
                return {"accepted": True}
            self._cond.wait_for(
                lambda: self._desired is None or self._desired.ack is not None or not self._linked,
                timeout_s,
            )
            return {"accepted": True} if self._desired is None else self._desired.ack

    def take_cycles(self, seq: int | None, k: int, timeout_s: float) -> list[dict[str, Any]]:
        """Up to k next cycles walked under `seq` (any when None); others are discarded."""
        with self._cond:
            if not self._inbox.ready():
                self._cond.wait(timeout_s)
            return self._inbox.take(seq, k)

    def put_back(self, cycles: list[dict[str, Any]]) -> None:
        """Return cycles of an interrupted walk so that the next walk can use them."""
        with self._cond:
            self._inbox.put_back(cycles)

    def latched(self) -> bool:
        with self._cond:
            return self._latched

    def take_fatal_fault(self) -> dict[str, Any] | None:
        with self._cond:
            f, self._fatal = self._fatal, None
            return f

    def take_faults(self) -> list[dict[str, Any]]:
        """Every fault frame received since the last call (code, detail, fatal)."""
        with self._cond:
            out = list(self._faults)
            self._faults.clear()
            return out

    def estop_pending(self) -> bool:
        with self._cond:
            return self._estop_pending is not None

    def emergency_stop(self, reason: str, timeout_s: float) -> float | None:
        """Latch: forget any pending parameter set, send stop(emergency) and wait for its
        stop_ack. Returns the latency in s, or None when unconfirmed (link down or no ack in
        timeout_s): then it stays pending and is sent first after the next handshake."""
        with self._cond:
            self._estops += 1
            self._estop_resends = 0
            self._estop_pending = reason
            self._desired = None  # nothing queued for the knee survives an emergency stop
            linked = self._linked
        if not linked:
            return None
        try:
            return self.send_stop(emergency=True, reason=reason, timeout_s=timeout_s)
        except LinkLostError:
            return None

    def drop_desired(self) -> None:
        """Forget the desired set without sending anything (a release that failed must never
        be re-sent by itself after a reconnection)."""
        with self._cond:
            self._desired = None

    def send_stop(self, emergency: bool, reason: str, timeout_s: float) -> float:
        """Send stop and wait for stop_ack; returns the latency in s."""
        t0 = time.perf_counter()
        with self._cond:
            before = len(self._stop_acks)
        self._lt.call(self._post, "stop", {"emergency": emergency,
                                        "reason": reason}, True)  # fmt: skip
        with self._cond:
            if not self._cond.wait_for(lambda: len(self._stop_acks) > before, timeout_s):
                raise LinkLostError(f"stop not acknowledged by {self.address} in {timeout_s} s")
            return self._stop_acks[before][0] - t0

    def everyday_request(
        self, type_: str, fields: dict[str, Any], timeout_s: float
    ) -> dict[str, Any]:
        """Send everyday_store / everyday_get and wait for the device's `everyday` reply
        (docs/device-protocol.md section 11); LinkLostError without one in timeout_s."""
        with self._cond:
            if not self._linked:
                raise LinkLostError(f"device link to {self.address} is down")
            before = len(self._everyday)
        self._lt.call(self._post, type_, fields, False)
        with self._cond:
            if not self._cond.wait_for(lambda: len(self._everyday) > before, timeout_s):
                raise LinkLostError(f"{type_} not answered by {self.address} in {timeout_s} s")
            return self._everyday[before]

    def count(self, name: str, k: int = 1) -> None:
        with self._cond:
            self._stats[name] += k

    def stats_snapshot(self) -> dict[str, Any]:
        with self._cond:
            return dict(self._stats)

    # ---- loop thread ----------------------------------------------------------------------
    def _post(self, type_: str, fields: dict[str, Any], urgent: bool = False) -> None:
        if self._conn is not None:
            self._conn.outbox.post(type_, fields, urgent)

    def _send_desired(self) -> None:
        """Post the desired set (loop thread). Checked and posted in one step of the loop,
        which also posts every stop: a release made before a later e-stop is never sent (or,
        sent first, is followed by that stop), and no param_set goes to a latched knee."""
        with self._cond:
            d = self._desired
            if d is None or self._conn is None:
                return
            refusal = self._refusal(d)
            if refusal is not None:
                self._stats[f"withheld_{refusal['code']}"] += 1
                d.ack = refusal
                self._cond.notify_all()
                return
            if d.reset:
                self.sent.append(("reset_to_safe", d.seq, None))
                fields: dict[str, Any] = {"seq": d.seq}
            else:
                self.sent.append(("param_set", d.seq, d.params.to_mapping()))
                fields = {"seq": d.seq, "params": d.params.to_mapping()}
        self._post("reset_to_safe" if d.reset else "param_set", fields, True)

    def _refusal(self, d: _Desired) -> dict[str, Any] | None:
        """Why `d` must not be sent now (under the lock), as a refused ack; None: send it."""
        if d.reset and d.estops is not None and d.estops != self._estops:
            detail = "an emergency stop came after the latch this release was for"
            return {"seq": d.seq, "accepted": False, "code": "SUPERSEDED", "detail": detail}
        if not d.reset and (self._latched or self._estop_pending is not None):
            return {"seq": d.seq, "accepted": False, "code": "ESTOPPED",
                    "detail": "the knee is latched: only the latched stop is sent"}  # fmt: skip
        return None

    async def _manager(self) -> None:
        backoff = 0.1
        last_failure = ""
        while not self._closing:
            try:
                await self._session()
                backoff = 0.1
            except DeviceAddressError as e:  # no later attempt can succeed: stop trying
                with self._cond:
                    self.address_error = str(e)
                    self._cond.notify_all()
                log.warning("%s", e)
                return
            except DeviceAuthError as e:
                with self._cond:
                    self.auth_error = str(e)
                    self._cond.notify_all()
                log.warning("%s", e)
                backoff = 2.0
            except (OSError, TimeoutError, ConnectionClosed, InvalidHandshake, InvalidURI) as e:
                log.debug("connect to %s failed: %r", self.address, e)
            except ProtocolError as e:
                log.warning("handshake with %s failed: %s", self.address, e)
            except Exception as e:  # never let a bad device reply end the reconnection loop
                if repr(e) != last_failure:  # the traceback once, not on every reconnection
                    log.exception("device link to %s failed", self.address)
                else:
                    log.debug("device link to %s failed again: %r", self.address, e)
                last_failure = repr(e)
            finally:
                with self._cond:
                    if self._linked:
                        self._stats["link_losses"] += 1
                    self._linked = False
                    self._conn = None
                    self._cond.notify_all()
            await asyncio.sleep(backoff)
            backoff = min(backoff * 2, 1.0)

    async def _session(self) -> None:
        try:
            ws = await connect(
                self.address, subprotocols=[SUBPROTOCOL], compression=None, ping_interval=None,  # type: ignore[list-item]
                proxy=None, open_timeout=HANDSHAKE_TIMEOUT_S, max_size=MAX_FRAME_BYTES,
                close_timeout=0.5,
            )  # fmt: skip
        except (InvalidURI, ValueError) as e:  # UnicodeError: a host name IDNA cannot encode
            raise DeviceAddressError(
                f"device address {self.address[:80]!r} cannot be connected to ({e}): correct "
                "the session's plant.address"
            ) from None
        try:
            conn = await self._handshake(ws)
            self._conn = conn
            # the proof of the key: the device acts on nothing (the hello included) before
            # the first frame under the session key (docs/device-protocol.md section 2). An
            # unconfirmed emergency stop is that first frame (it goes before anything else);
            # otherwise get_status is.
            with self._cond:
                pending = self._estop_pending
            if pending is not None:
                self.count("estops_resent")
                conn.outbox.post("stop", {"emergency": True, "reason": pending}, True)
            else:
                conn.outbox.post("get_status", {}, urgent=True)
            tasks = [
                asyncio.create_task(conn.outbox.run()),
                asyncio.create_task(self._reader(conn)),
                asyncio.create_task(self._heartbeat(conn)),
            ]
            self._send_desired()
            try:
                await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for t in tasks:
                    t.cancel()
        finally:
            self._conn = None
            ws.transport.abort()

    async def _handshake(self, ws: ClientConnection) -> _Conn:
        nonce = new_nonce()
        with self._cond:
            resume, boot_id = self._inbox.next_rx, self._boot_id
        await ws.send(
            Sender(self._key).frame(
                "hello", versions=[PROTOCOL_VERSION], client_id=self.client_id,
                client_nonce=nonce.hex(), boot_id=boot_id, resume_from=resume,
            )
        )  # fmt: skip
        frame = await asyncio.wait_for(ws.recv(decode=False), HANDSHAKE_TIMEOUT_S)
        try:
            msg = unseal(self._key, bytes(frame))
        except ProtocolError as e:
            if e.code == ErrorCode.BAD_TAG:
                raise DeviceAuthError(
                    f"device at {self.address} rejected the pairing key: enter the key shown "
                    "on the device"
                ) from None
            raise
        if msg["type"] == "error":
            if msg.get("code") == ErrorCode.AUTH_FAILED:
                raise DeviceAuthError(f"device at {self.address} rejected the pairing key")
            raise ProtocolError(ErrorCode(msg.get("code", "INTERNAL")), str(msg.get("detail")))
        m.validate(msg, frozenset({"welcome"}))
        if msg["client_nonce"] != nonce.hex():
            raise ProtocolError(ErrorCode.BAD_FIELD, "welcome echoes another nonce", "client_nonce")
        try:
            device_nonce = bytes.fromhex(msg["device_nonce"])
        except ValueError:
            device_nonce = b""
        if len(device_nonce) != len(nonce):
            raise ProtocolError(ErrorCode.BAD_FIELD, "need 32 hex digits", "device_nonce")
        key = derive_session_key(self._key, nonce, device_nonce)
        self._on_welcome(msg)
        return _Conn(ws, key)

    def _on_welcome(self, w: dict[str, Any]) -> None:
        with self._cond:
            self._desc = PlantDescription(
                kind="device", name=f"{w['device_id']} ({w['firmware']})",
                bounds=m.bounds_from_wire(w["bounds"]),
                safe_params=m.params_from_wire(w["safe_params"]),
                sample_rate_hz=float(w["sample_rate_hz"]),
                capabilities=tuple(w["capabilities"]), units=dict(w["units"]),
            )  # fmt: skip
            self._welcome_params = m.params_from_wire(w["params"])
            self.device_id = str(w["device_id"])
            rebooted = w["boot_id"] != self._boot_id
            if rebooted:
                if self._boot_id:
                    self._stats["device_reboots"] += 1
                self._boot_id = w["boot_id"]
                self._inbox.reset(w["next_cycle"])
                self._acked = None  # a restarted device runs its own set until re-sent
            self._seq = max(self._seq, w["last_seq"])
            self._inbox.reconnected()  # the device replays from resume_from first
            self._device_applied, self._latched = w["applied_seq"], w["latched"]
            self._not_ready = str(w.get("not_ready", ""))
            self._latch_hold = None
            d = self._desired
            if d is not None and (d.ack is None or w["applied_seq"] != d.seq):
                if rebooted or w["last_seq"] >= d.seq:
                    self._seq += 1
                    d.seq = self._seq  # a new number: the device has answered the old one
                d.ack = None
            self._linked = True
            self._stats["handshakes"] += 1
            self._cond.notify_all()

    async def _reader(self, conn: _Conn) -> None:
        async for frame in conn.ws:
            if not isinstance(frame, bytes):
                continue
            n = 0
            try:
                msg = unseal(conn.key, frame)
                n = msg["n"]
                conn.counter.check(n)
                m.validate(msg, m.DEVICE_TYPES)
            except ProtocolError as e:
                self.count(f"rejected_{e.code.value}")
                log.warning("rejected device frame: %s %s", e.code.value, e.detail)
                conn.outbox.post("error", {"code": e.code.value, "detail": e.detail, "ref_n": n})
                continue
            conn.last_rx = time.monotonic()
            self._dispatch(conn, msg)

    def _set_latch(self, latched: bool) -> None:
        """An explicit latch transition (under the condition's lock): held against older
        snapshots for up to LATCH_HOLD_S, until a heartbeat or status agrees."""
        self._latched = latched
        self._latch_hold = (latched, time.monotonic() + LATCH_HOLD_S)

    def _snapshot_latch(self, latched: bool) -> None:
        """The `latched` of a heartbeat or status (under the lock). One that contradicts a held
        transition was queued on the device before that transition's ack: it is ignored."""
        hold = self._latch_hold
        if hold is not None and latched != hold[0] and time.monotonic() < hold[1]:
            self._stats["stale_snapshots"] += 1
            return
        self._latch_hold = None
        self._latched = latched

    def _dispatch(self, conn: _Conn, msg: dict[str, Any]) -> None:
        t, want_resend, resend_to = msg["type"], False, 0
        with self._cond:
            if t == "cycle":
                want_resend, resend_to = self._inbox.add(msg, time.monotonic())
            elif t == "param_ack":
                d = self._desired
                if d is not None and msg["seq"] == d.seq:
                    d.ack = msg
                    if msg["accepted"]:
                        self._acked = d
                        self._device_applied = msg["applied_seq"]
                        if d.reset:
                            self._set_latch(False)
                else:
                    self._stats["stale_acks"] += 1
            elif t == "stop_ack":
                self._stop_acks.append((time.perf_counter(), msg))
                self._set_latch(bool(msg["latched"]))
                if msg["emergency"] and msg["latched"]:
                    self._estop_pending = None
                if self._desc is not None:  # the device holds its safe set now
                    self._acked, self._welcome_params = None, self._desc.safe_params
                self._device_applied = 0  # the device runs its own safe set now
            elif t in ("heartbeat", "status"):
                self._device_applied = msg.get("applied_seq", self._device_applied)
                if t == "status":
                    self._not_ready = str(msg.get("not_ready", ""))
                if "latched" in msg:
                    self._snapshot_latch(bool(msg["latched"]))
                resend_to = msg.get("next_cycle", 0)
                want_resend = self._inbox.tail_missing(resend_to)
            elif t == "fault":
                self._stats[f"fault_{msg['code']}"] += 1
                self._faults.append(
                    {"code": msg["code"], "detail": msg["detail"], "fatal": msg["fatal"]}
                )
                if msg["code"] == ESTOP_FAULT:  # the knee's own stop button: latched there
                    self._set_latch(True)
                if msg["fatal"]:
                    self._fatal = msg
                log.warning("device fault %s: %s", msg["code"], msg["detail"])
            elif t == "everyday":
                self._everyday.append(msg)
            elif t == "error":
                self._stats[f"device_error_{msg['code']}"] += 1
                log.warning("device rejected a frame: %s %s", msg["code"], msg["detail"])
                refused = conn.outbox.sent_as(int(msg.get("ref_n") or 0))
                if refused is not None and refused[0] == "stop" and refused[1].get("emergency"):
                    self._estop_refused(conn, refused[1], msg)
            resend_from = self._inbox.next_rx
            self._cond.notify_all()
        now = time.monotonic()
        if want_resend and now - conn.last_resend > RESEND_INTERVAL_S:
            conn.last_resend = now
            self.count("resend_requests")
            conn.outbox.post("resend", {"from_cycle": resend_from, "to_cycle": resend_to})

    def _estop_refused(self, conn: _Conn, fields: dict[str, Any], err: dict[str, Any]) -> None:
        """The device refused an emergency-stop frame (an `error` naming its n): send it again
        at once, under a fresh n, and raise the ESTOP_REFUSED alarm (a fault event). Under the
        lock; posting only queues."""
        self._stats["estops_refused"] += 1
        if self._estop_resends >= ESTOP_RESENDS:
            log.error("device refused the emergency stop %d times: %s", ESTOP_RESENDS, err)
            return
        self._estop_resends += 1
        self._faults.append({"code": "ESTOP_REFUSED", "fatal": False,
                             "detail": f"the device refused the emergency stop ({err['code']}: "
                                       f"{err['detail']}); sent again"})  # fmt: skip
        log.error("device refused the emergency stop (%s); re-sending it", err["code"])
        conn.outbox.post("stop", dict(fields), True)

    async def _heartbeat(self, conn: _Conn) -> None:
        while True:
            await asyncio.sleep(HEARTBEAT_INTERVAL_S)
            if time.monotonic() - conn.last_rx > HEARTBEAT_TIMEOUT_S:
                self.count("heartbeat_timeouts")
                log.warning("device heartbeat lost (> %.1f s)", HEARTBEAT_TIMEOUT_S)
                return
            conn.outbox.post("heartbeat", {"t_ms": int(time.monotonic() * 1000)})
