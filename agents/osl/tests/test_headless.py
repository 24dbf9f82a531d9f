"""The service starts headless (standard input closed, as under systemd) and never prompts:
with a stored calibration it is ready; without one it says why in welcome and status, stays
passive and refuses parameter sets. `calibrate` is the one command that prompts.

The hardware path runs on the SDK's offline devices (`--sdk-offline`), in a subprocess."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from osl_agent import calibration
from osl_agent.config import load_config
from osl_agent.knee import OslKnee
from tests.client import KEY, RawClient
from tests.postures import read_log
from tests.test_protocol import _set

HERE = Path(__file__).resolve().parents[1]


def _config(tmp_path: Path) -> Path:
    eye = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    p = tmp_path / "config.json"
    p.write_text(json.dumps({"device_id": "OSL-test", "hardware": {"loadcell_calibration": eye}}))
    return p


def _run(args: list[str], stdin: bytes | None, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "osl_agent", *args, "--log-dir", str(tmp_path / "logs")],
        cwd=HERE, input=None if stdin is None else stdin.decode(),
        stdin=subprocess.DEVNULL if stdin is None else None,
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip


@pytest.fixture
def service(tmp_path: Path) -> Iterator[object]:
    procs: list[subprocess.Popen[bytes]] = []

    def start(cal: Path) -> str:
        ready = tmp_path / f"ready{len(procs)}.json"
        out = (tmp_path / f"agent{len(procs)}.log").open("wb")
        cmd = [
            sys.executable, "-m", "osl_agent", "--sdk-offline", "--config", str(_config(tmp_path)),
            "--calibration", str(cal), "--port", "0", "--pairing-key", KEY,
            "--ready-file", str(ready), "--log-dir", str(tmp_path / "logs"),
            "--tick-log", str(tmp_path / f"ticks{len(procs)}.csv"),
        ]  # fmt: skip
        p = subprocess.Popen(cmd, cwd=HERE, stdin=subprocess.DEVNULL, stdout=out, stderr=out)
        procs.append(p)
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert p.poll() is None, (tmp_path / f"agent{len(procs) - 1}.log").read_text()
            assert time.monotonic() < deadline, "the agent did not listen within 60 s"
            time.sleep(0.05)
        return str(json.loads(ready.read_text())["address"])

    yield start
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            p.wait(15)
        assert p.returncode == 0


def test_without_calibration_not_ready_passive_refuses_sets(service, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    address = service(tmp_path / "missing.json")
    c = RawClient(address)
    reason = c.welcome["not_ready"]
    assert "no calibration file" in reason and "calibrate" in reason
    assert c.welcome["state"] == "idle"
    safe = load_config().safe()
    c.send("param_set", seq=1, params=_set(safe, 0, 0, 2.0))
    ack = c.recv_type("param_ack")
    assert ack["accepted"] is False and ack["code"] == "NOT_READY" and reason in ack["detail"]
    c.send("reset_to_safe", seq=2)
    assert c.recv_type("param_ack")["code"] == "NOT_READY"
    c.send("get_status")
    status = c.recv_type("status")
    assert status["not_ready"] == reason and status["state"] == "idle"
    c.close()
    log = (tmp_path / "agent0.log").read_text()
    assert "NOT READY" in log and "EOFError" not in log
    # only the passive set reaches the actuator (a second of ticks, flushed)
    ticks, deadline = tmp_path / "ticks0.csv", time.monotonic() + 30
    while len(read_log(ticks)) < 200:
        assert time.monotonic() < deadline, "no tick log rows within 30 s"
        time.sleep(0.05)
    rows = read_log(ticks)
    assert {r["phase"] for r in rows} == {"PASSIVE"}
    assert {(r["cmd_k_nm_per_deg"], r["cmd_c_nms_per_deg"]) for r in rows} == {(0.0, 0.02)}


def test_calibrate_prompts_and_the_service_reads_it(service, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cal = tmp_path / "cal" / "calibration.json"
    cfg = ["--sdk-offline", "--config", str(_config(tmp_path)), "--calibration", str(cal)]
    # calibrate with nobody at the keyboard: refused, nothing written
    r = _run(["calibrate", *cfg], None, tmp_path)
    assert r.returncode == 2 and "run it from a terminal" in r.stderr and not cal.exists()
    r = _run(["calibrate", *cfg], b"\n", tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Leg on the stand" in r.stdout
    stored = json.loads(cal.read_text())
    assert stored["device_id"] == "OSL-test" and stored["joint_zero_source"] == "homing"
    assert stored["boot_id"] == calibration.boot_id() and len(stored["loadcell_offset"]) == 6
    assert stored["created_utc"].endswith("+00:00")
    address = service(cal)
    c = RawClient(address)
    assert "not_ready" not in c.welcome and c.welcome["state"] == "walking"
    c.send("param_set", seq=1, params=_set(load_config().safe(), 0, 0, 2.0))
    assert c.recv_type("param_ack")["accepted"] is True
    c.close()


def test_a_calibration_is_checked_before_use(tmp_path: Path) -> None:
    cfg = load_config(None, device_id="OSL-a")
    good = calibration.Calibration(
        created_utc=calibration.now_utc(), device_id="OSL-a", loadcell_offset=[0.0] * 6,
        joint_zero_source="homing", joint_zero_rad=1.5, boot_id=calibration.boot_id(),
    )  # fmt: skip
    p = tmp_path / "c.json"
    calibration.save(p, good)
    assert calibration.load(p, cfg) == (good, "")
    cases = {
        "another device": (replace(good, device_id="OSL-b"), "is for device 'OSL-b'"),
        "another boot": (replace(good, boot_id="0" * 32), "before the leg was last powered off"),
        "short offset": (replace(good, loadcell_offset=[0.0] * 5), "6 finite numbers"),
        "source": (replace(good, joint_zero_source="joint_encoder"), "needs 'homing'"),
    }
    for name, (cal, why) in cases.items():
        calibration.save(p, cal)
        got, reason = calibration.load(p, cfg)
        assert got is None and why in reason and "calibrate" in reason, name
    p.write_text("{not json")
    assert "unreadable" in calibration.load(p, cfg)[1]
    enc = replace(cfg, hardware=replace(cfg.hardware, joint_encoder="as5048b"))
    calibration.save(p, replace(good, joint_zero_source="joint_encoder", boot_id="old"))
    assert calibration.load(p, enc)[1] == ""  # an encoder zero survives power-off


def test_hardware_config_is_honest() -> None:
    for name in ("moteus", "tmotor"):
        with pytest.raises(ValueError, match="no impedance mode"):
            load_config(None, hardware={"actuator": name})
    assert load_config(None, hardware={"firmware_version": "7.2.1"}).hardware.firmware_version == (
        "7.2.1"
    )
    with pytest.raises(ValueError, match="joint_encoder"):
        load_config(None, hardware={"joint_encoder": "magic"})
    with pytest.raises(ValueError, match="hysteresis"):
        load_config(None, fsm={"ste_to_swf_bw": 0.3})


def test_joint_encoder_calibration_on_the_sdk_offline_devices() -> None:
    """With a joint encoder, `calibrate` records the encoder's angle at full extension and
    the service sets the actuator's motor zero from it (SDK offline devices: the encoder
    reads 0 rad, the motor 0 rad)."""
    eye = [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]
    cfg = load_config(None, hardware={"loadcell_calibration": eye, "joint_encoder": "as5048b"})
    prompts: list[str] = []
    knee = OslKnee(cfg.hardware, cfg.rate_hz, offline=True)
    try:
        offset, source, zero_rad = knee.calibrate(prompts.append)
    finally:
        knee.stop()
    assert source == "joint_encoder" and zero_rad == 0.0 and offset == [0.0] * 6
    assert len(prompts) == 2 and "full extension" in prompts[1]
    # a zero 0.3 rad away: the knee reads -0.3 rad, so the motor zero moves by 0.3 x gear
    knee = OslKnee(cfg.hardware, cfg.rate_hz, offline=True)
    knee.calibration = calibration.Calibration(
        created_utc=calibration.now_utc(), device_id=cfg.device_id, loadcell_offset=[1.0] * 6,
        joint_zero_source="joint_encoder", joint_zero_rad=0.3, boot_id="",
    )  # fmt: skip
    try:
        knee.start()
        assert knee.actuator.motor_zero_position == pytest.approx(0.3 * cfg.hardware.gear_ratio)
        assert knee.loadcell.is_calibrated
    finally:
        knee.stop()
