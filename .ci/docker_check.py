#!/usr/bin/env python3
"""`make docker-check`: build the project's Dockerfile on the local host and run the image.

No container registry is needed (none is reachable from CI). The steps:

1. Install what is missing from Debian (debootstrap, buildah, podman, runc) with apt-get.
2. Build a minimal Debian bookworm root with debootstrap (python3, python3-venv,
   ca-certificates), copy the host's CA bundle into it so pip can verify TLS the way the host
   does, and commit it with ``buildah from scratch`` as the local base image. It is kept in the
   check's own container storage and reused; ``--cold`` wipes that storage first.
3. Build the Dockerfile with ``buildah bud --isolation chroot --format docker --from <base>
   --pull=never`` (vfs storage, no ``--layers``). pip inside the build gets the host's index
   configuration (index-url, extra-index-url, find-links, trusted-host) as build arguments;
   local indexes (file:// or directories) are bind-mounted read-only at the same path.
4. Run the image with podman (runc, vfs) publishing the dashboard on 127.0.0.1 only and check:
   start, create-admin, /api/health, the image's HEALTHCHECK (and that it follows
   KNEETUNE_PORT), login, a short simulated tuning session and its exports, and the data
   surviving a restart of the container.

Needs root (apt-get, debootstrap, rootful podman). Standard library only, so any python3 runs
it. Timings (s) and the image size (MB) are printed at the end and, with --json, written to a
file.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
TOOLS = {"debootstrap": "debootstrap", "buildah": "buildah", "podman": "podman", "runc": "runc"}
"""Command -> Debian package providing it."""
BASE_PACKAGES = ("python3", "python3-venv", "ca-certificates")
SUITE = "bookworm"
BASE_TAG = f"localhost/kneetune-base:{SUITE}"
IMAGE_TAG = "localhost/kneetune:check"
CONTAINER_CA_BUNDLE = "/etc/ssl/certs/ca-certificates.crt"
"""Where Debian keeps the CA bundle; the host's bundle is copied there in the base."""
INNER_PORT = 8000
"""The image's KNEETUNE_PORT."""
APP_UID = 10001
"""The image's USER; a bind-mounted data directory must be writable by it."""
DEFAULT_STATE = Path("/var/tmp/kneetune-docker-check")
IP_FORWARD = Path("/proc/sys/net/ipv4/ip_forward")
"""podman's bridge network (CNI) switches IPv4 forwarding on; the check restores it."""
PIP_KEYS = ("index-url", "extra-index-url", "find-links", "trusted-host")
END_STATES = ("succeeded", "failed", "stopped")
PODMAN_OPTS = "--storage-driver vfs --runtime runc --cgroup-manager cgroupfs --events-backend file"
RUN_OPTS = "--ulimit nofile=4096:4096 --ulimit nproc=4096:4096"
"""Without explicit limits runc fails to set them inside this kind of container."""


class CheckError(RuntimeError):
    """A step of the check failed; the message says which and why."""


T0 = time.monotonic()


def log(msg: str) -> None:
    """A progress line with the seconds since the check started."""
    print(f"docker-check [{time.monotonic() - T0:6.1f} s]: {msg}", flush=True)


def run(cmd: Sequence[str], *, capture: bool = False, **kw: Any) -> str:
    """Run a command; raise CheckError with its output when it fails."""
    r = subprocess.run(
        list(cmd),
        text=True,
        stdout=subprocess.PIPE if capture else None,
        stderr=subprocess.PIPE if capture else None,
        check=False,
        **kw,
    )
    if r.returncode != 0:
        detail = f"\n{r.stdout}\n{r.stderr}" if capture else ""
        raise CheckError(f"`{' '.join(cmd)}` exited with {r.returncode}{detail}")
    return r.stdout or ""


def wait_for(what: str, probe: Callable[[], Any], timeout_s: float, every_s: float = 0.5) -> Any:
    """Call probe until it returns a truthy value or timeout_s passes (then CheckError)."""
    end = time.monotonic() + timeout_s
    last: Any = None
    while time.monotonic() < end:
        try:
            last = probe()
        except (OSError, CheckError, ValueError) as e:  # not up yet
            last = e
        else:
            if last:
                return last
        time.sleep(every_s)
    raise CheckError(f"{what}: not reached within {timeout_s:.0f} s (last: {last!r})")


# --- 1. tools -------------------------------------------------------------------------------


def ensure_tools() -> list[str]:
    """Install the missing container tools from Debian; returns the packages installed."""
    missing = sorted({pkg for cmd, pkg in TOOLS.items() if shutil.which(cmd) is None})
    if not missing:
        return []
    if os.geteuid() != 0:
        raise CheckError(f"missing {', '.join(missing)}; run as root to install them with apt")
    log(f"installing {' '.join(missing)} from Debian")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    run(["apt-get", "update", "-qq"], env=env)
    run(
        ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *missing],
        env=env,
        capture=True,
    )
    return missing


# --- engine ---------------------------------------------------------------------------------


class Engine:
    """buildah and podman on the check's own vfs storage (kept apart from any other)."""

    def __init__(self, state: Path) -> None:
        self.state = state
        store = ["--root", str(state / "storage"), "--runroot", str(state / "run")]
        self.buildah_cmd = ["buildah", *store, "--storage-driver", "vfs"]
        # runc and cgroupfs: the host may have no systemd; events to a file, not journald
        self.podman_cmd = ["podman", *store, *PODMAN_OPTS.split()]

    def buildah(self, *args: str, capture: bool = True, **kw: Any) -> str:
        return run([*self.buildah_cmd, *args], capture=capture, **kw).strip()

    def podman(self, *args: str, capture: bool = True, **kw: Any) -> str:
        return run([*self.podman_cmd, *args], capture=capture, **kw).strip()

    def wipe(self) -> None:
        """Remove every container and image of the check's storage (a cold start)."""
        if not self.state.exists():
            return
        log(f"cold: removing {self.state}")
        for cmd in (
            [*self.podman_cmd, "rm", "--all", "--force"],
            [*self.buildah_cmd, "rm", "--all"],
        ):
            subprocess.run(cmd, capture_output=True, check=False)
        shutil.rmtree(self.state)

    def has_image(self, tag: str) -> bool:
        r = subprocess.run(
            [*self.podman_cmd, "image", "exists", tag], capture_output=True, check=False
        )
        return r.returncode == 0

    def image_size_mb(self, tag: str) -> float:
        return int(self.podman("image", "inspect", "--format", "{{.Size}}", tag)) / 1e6


# --- 2. base image --------------------------------------------------------------------------


def host_debian_mirror() -> str | None:
    """The host's Debian mirror (DEBIAN_MIRROR, else the host's apt sources), or None for
    debootstrap's own default."""
    if os.environ.get("DEBIAN_MIRROR"):
        return os.environ["DEBIAN_MIRROR"]
    sources = Path("/etc/apt/sources.list.d/debian.sources")
    if sources.exists():
        for line in sources.read_text().splitlines():
            if line.startswith("URIs:") and "security" not in line:
                return line.split()[1]
    legacy = Path("/etc/apt/sources.list")
    if legacy.exists():
        for line in legacy.read_text().splitlines():
            parts = line.split()
            if len(parts) >= 3 and parts[0] == "deb" and parts[2] == SUITE:
                return parts[1]
    return None


def host_ca_bundle() -> Path:
    """The host's CA bundle (the one pip and curl use here)."""
    names = ("PIP_CERT", "SSL_CERT_FILE", "REQUESTS_CA_BUNDLE")
    for p in [
        *(Path(os.environ[n]) for n in names if os.environ.get(n)),
        Path(CONTAINER_CA_BUNDLE),
    ]:
        if p.is_file():
            return p
    raise CheckError("no CA bundle on the host (set SSL_CERT_FILE)")


def build_base(engine: Engine) -> None:
    """debootstrap a minimal bookworm root and commit it as BASE_TAG."""
    work = Path(tempfile.mkdtemp(prefix="rootfs-", dir=engine.state))
    rootfs = work / "rootfs"
    try:
        cmd = ["debootstrap", "--variant=minbase", f"--include={','.join(BASE_PACKAGES)}"]
        cmd += [SUITE, str(rootfs)]
        mirror = host_debian_mirror()
        if mirror:
            cmd.append(mirror)
        log(f"debootstrap {SUITE} with {', '.join(BASE_PACKAGES)}")
        run(cmd, capture=True)
        log("debootstrap done; copying the host's CA bundle and committing the base")
        shutil.copyfile(host_ca_bundle(), rootfs / CONTAINER_CA_BUNDLE.lstrip("/"))
        # Cheap slimming: the .debs, apt lists and documentation are not needed to run.
        for rel in (
            "var/cache/apt/archives",
            "var/lib/apt/lists",
            "usr/share/doc",
            "usr/share/man",
        ):
            target = rootfs / rel
            for child in target.glob("*"):
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child)
                else:
                    child.unlink()
        ctr = engine.buildah("from", "scratch")
        try:
            mnt = engine.buildah("mount", ctr)
            run(["cp", "-a", f"{rootfs}/.", mnt])
            engine.buildah("umount", ctr)
            engine.buildah(
                "config",
                "--env",
                "PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                "--env",
                "LANG=C.UTF-8",
                "--cmd",
                "python3",
                ctr,
            )
            engine.buildah("commit", "--rm", ctr, BASE_TAG)
        except CheckError:
            engine.buildah("rm", ctr)
            raise
    finally:
        shutil.rmtree(work, ignore_errors=True)


# --- 3. image -------------------------------------------------------------------------------


def host_pip_config(python: str) -> dict[str, str]:
    """The host pip's index settings {key: value} (environment over config files)."""
    try:
        out = run([python, "-m", "pip", "config", "list"], capture=True)
    except (CheckError, OSError):
        return {}
    found: dict[str, dict[str, str]] = {}
    for line in out.splitlines():
        name, sep, value = line.partition("=")
        section, _, key = name.rpartition(".")
        if sep and key in PIP_KEYS:
            found.setdefault(key, {})[section] = value.strip().strip("'\"")
    order = (":env:", "install", "global")
    return {key: next(by[s] for s in (*order, *by) if s in by) for key, by in found.items() if by}


def pip_build_args(config: dict[str, str]) -> tuple[list[str], list[str]]:
    """(--build-arg ..., --volume ...) giving pip in the build the host's indexes. Local
    indexes are mounted read-only at the same path; missing local paths are dropped."""
    args = ["--build-arg", f"PIP_CERT={CONTAINER_CA_BUNDLE}"]
    mounts: list[str] = []
    for key, value in config.items():
        kept = []
        for entry in value.split():
            local = Path(entry.removeprefix("file://"))
            if local.is_absolute():
                if not local.exists():
                    continue  # pip on the host skips it too (with a warning)
                top = local.parent if local.name == "simple" else local  # ../files links
                if f"{top}:{top}:ro" not in mounts:
                    mounts.append(f"{top}:{top}:ro")
            kept.append(entry)
        if kept:
            args += ["--build-arg", f"PIP_{key.upper().replace('-', '_')}={' '.join(kept)}"]
    return args, [a for m in mounts for a in ("--volume", m)]


def build_image(engine: Engine, python: str, dockerfile: Path) -> None:
    if engine.has_image(IMAGE_TAG):
        engine.podman("rmi", "-f", IMAGE_TAG)
    args, mounts = pip_build_args(host_pip_config(python))
    log(f"building {dockerfile.name} on {BASE_TAG}")
    engine.buildah(
        "bud",
        "--isolation",
        "chroot",
        "--format",
        "docker",
        "--from",
        BASE_TAG,
        "--pull=never",
        *args,
        *mounts,
        "-f",
        str(dockerfile),
        "-t",
        IMAGE_TAG,
        str(ROOT),
        capture=False,
    )


# --- 4. run ---------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Api:
    """A tiny JSON client of the dashboard on 127.0.0.1:port."""

    def __init__(self, port: int) -> None:
        self.base = f"http://127.0.0.1:{port}"
        self.token: str | None = None

    def request(self, method: str, path: str, body: Any = None, expect: int = 200) -> bytes:
        """The response body; CheckError unless the status is `expect`."""
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                status, raw = r.status, r.read()
        except urllib.error.HTTPError as e:
            status, raw = e.code, e.read()
        if status != expect:
            raise CheckError(f"{method} {path}: HTTP {status}, wanted {expect}: {raw[:300]!r}")
        return bytes(raw)

    def call(self, method: str, path: str, body: Any = None, expect: int = 200) -> Any:
        """The JSON response (None for an empty body)."""
        raw = self.request(method, path, body, expect)
        return json.loads(raw) if raw else None

    def healthy(self) -> bool:
        body = self.call("GET", "/api/health")
        return isinstance(body, dict) and body.get("ok") is True

    def login(self, username: str, password: str) -> dict[str, Any]:
        self.token = None
        out: dict[str, Any] = self.call(
            "POST", "/api/auth/token", {"username": username, "password": password}
        )
        self.token = out["token"]
        return out


class Container:
    """One detached container of the image with its data directory mounted at /data."""

    def __init__(self, engine: Engine, name: str, data: Path, port: int) -> None:
        self.engine, self.name, self.port = engine, name, port
        engine.podman(
            "run",
            "--detach",
            "--name",
            name,
            *RUN_OPTS.split(),
            "--health-interval",
            "disable",  # no systemd timers here; the check runs the healthcheck itself
            "--publish",
            f"127.0.0.1:{port}:{INNER_PORT}",
            "--volume",
            f"{data}:/data",
            IMAGE_TAG,
        )

    def logs(self) -> str:
        """The container's output (stdout and stderr interleaved)."""
        r = subprocess.run(
            [*self.engine.podman_cmd, "logs", self.name],
            text=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            check=False,
        )
        return r.stdout

    def running(self) -> bool:
        return self.engine.podman("inspect", "--format", "{{.State.Running}}", self.name) == "true"

    def healthcheck(self) -> None:
        """Run the image's own HEALTHCHECK command once (CheckError unless healthy)."""
        self.engine.podman("healthcheck", "run", self.name)

    def check_healthcheck_follows_port(self) -> None:
        """The image's HEALTHCHECK command fails when KNEETUNE_PORT names a port the server
        does not listen on (so it probes the configured port, not a fixed one)."""
        config = self.engine.podman(
            "image", "inspect", "--format", "{{json .Config.Healthcheck}}", IMAGE_TAG
        )
        test = json.loads(config)["Test"]
        if test[0] != "CMD":
            raise CheckError(f"HEALTHCHECK is not an exec form: {test}")
        r = subprocess.run(
            [*self.engine.podman_cmd, "exec", "--env", "KNEETUNE_PORT=1", self.name, *test[1:]],
            capture_output=True,
            check=False,
        )
        if r.returncode == 0:
            raise CheckError("the HEALTHCHECK passes with KNEETUNE_PORT=1: it ignores the port")

    def remove(self) -> None:
        subprocess.run(
            [*self.engine.podman_cmd, "rm", "--force", "--time", "10", self.name],
            capture_output=True,
            check=False,
        )


def wait_healthy(c: Container, api: Api, timeout_s: float) -> float:
    """Seconds until /api/health answers; CheckError (with the logs) if the container dies."""
    t0 = time.monotonic()

    def probe() -> bool:
        if not c.running():
            raise CheckError(f"container {c.name} exited:\n{c.logs()}")
        return api.healthy()

    try:
        wait_for(f"{c.name} /api/health", probe, timeout_s, every_s=0.2)
    except CheckError as e:
        if "exited" in str(e):
            raise
        raise CheckError(f"{e}\n--- logs ---\n{c.logs()}") from None
    return time.monotonic() - t0


def sim_session(api: Api, max_updates: int, timeout_s: float) -> dict[str, Any]:
    """Create a patient and a short simulated session, start it, wait for its end."""
    patient = api.call("POST", "/api/patients", {"name": "docker-check"}, expect=201)
    spec = {
        "patient_id": patient["id"],
        "plant": {"kind": "sim", "preset": "default", "pace": None},
        "max_updates": max_updates,
        "seed": 1,
    }
    s = api.call("POST", "/api/sessions", spec, expect=201)
    if s["state"] != "created":
        raise CheckError(f"new session is {s['state']}")
    api.call("POST", f"/api/sessions/{s['id']}/start")

    def ended() -> dict[str, Any] | None:
        cur: dict[str, Any] = api.call("GET", f"/api/sessions/{s['id']}")
        return cur if cur["state"] in END_STATES else None

    done: dict[str, Any] = wait_for("the session's end", ended, timeout_s)
    return done


EXPORT_MAGIC = {"export.json": b"{", "export.zip": b"PK\x03\x04", "export.rrd": b"RRF2"}
"""How each export of a session starts (JSON object, zip archive, Rerun file)."""


def check_exports(api: Api, sid: str) -> None:
    """Each export downloads and has its format's leading bytes (the .rrd needs rerun-sdk
    without its viewer binary, which the image leaves out)."""
    for name, magic in EXPORT_MAGIC.items():
        raw = api.request("GET", f"/api/sessions/{sid}/{name}")
        if not raw.startswith(magic):
            raise CheckError(f"{name} starts with {raw[:8]!r}, not {magic!r}")


def session_facts(api: Api, sid: str) -> dict[str, Any]:
    """What must survive a restart: the session's end, its committed updates, the patients."""
    s = api.call("GET", f"/api/sessions/{sid}")
    return {
        "session": {k: s.get(k) for k in ("state", "reason", "patient_id", "ended_at")},
        "updates": api.call("GET", f"/api/sessions/{sid}/updates"),
        "patients": sorted(p["id"] for p in api.call("GET", "/api/patients")),
    }


def check_run(engine: Engine, args: argparse.Namespace, timings: dict[str, float]) -> None:
    data = Path(tempfile.mkdtemp(prefix="data-", dir=engine.state))
    os.chown(data, APP_UID, APP_UID)  # bind mounts keep the host's owner: the image runs as 10001
    name = f"kneetune-check-{os.getpid()}"
    password = secrets.token_urlsafe(18)
    c: Container | None = None
    forwarding = IP_FORWARD.read_text().strip() if IP_FORWARD.exists() else None
    try:
        port = free_port()
        t0 = time.monotonic()
        c = Container(engine, name, data, port)
        api = Api(port)
        timings["run_to_healthy_s"] = wait_healthy(c, api, args.timeout)
        timings["start_to_healthy_s"] = time.monotonic() - t0
        if "First run: created the admin account" not in c.logs():
            raise CheckError(f"no first-run admin message in the logs:\n{c.logs()}")
        c.healthcheck()
        log(f"healthy on 127.0.0.1:{port} after {timings['start_to_healthy_s']:.1f} s")
        # the first-run admin password from the logs; create-admin comes later, with the
        # server stopped (one writer per database: a second writer refuses to start)
        first = re.search(r"password: (\S+)", c.logs())
        if first is None:
            raise CheckError(f"no first-run password in the logs:\n{c.logs()}")
        who = api.login("admin", first.group(1))["user"]
        if who["username"] != "admin" or api.call("GET", "/api/auth/me")["username"] != "admin":
            raise CheckError(f"login returned {who}")
        # a short sim session
        t1 = time.monotonic()
        done = sim_session(api, args.max_updates, args.timeout)
        timings["sim_session_s"] = time.monotonic() - t1
        before = session_facts(api, done["id"])
        n = len(before["updates"])
        if done["state"] not in ("succeeded", "failed") or not 1 <= n <= args.max_updates:
            raise CheckError(f"session ended {done['state']} after {n} updates: {done}")
        log(f"session {done['id']} {done['state']} ({done.get('reason')}) after {n} updates")
        check_exports(api, done["id"])
        log("exports fine; restarting the container")
        t2 = time.monotonic()
        engine.podman("stop", "--time", "20", name)
        # create-admin (the documented way to set the admin's password) on the stopped
        # server's data, in a one-off container of the image
        engine.podman(
            "run", "--rm", *RUN_OPTS.split(), "--env", "KNEETUNE_CHECK_PASSWORD",
            "--volume", f"{data}:/data", IMAGE_TAG,
            "python", "-m", "server", "create-admin", "--password-env", "KNEETUNE_CHECK_PASSWORD",
            env={**os.environ, "KNEETUNE_CHECK_PASSWORD": password},
        )  # fmt: skip
        engine.podman("start", name)
        wait_healthy(c, api, args.timeout)
        timings["restart_to_healthy_s"] = time.monotonic() - t2
        api.login("admin", password)
        after = session_facts(api, done["id"])
        if after != before:
            raise CheckError(f"data changed over the restart:\n{before}\n->\n{after}")
        log(f"data survived the restart ({timings['restart_to_healthy_s']:.1f} s)")
        c.check_healthcheck_follows_port()
        owner = (data / "kneetune.db").stat().st_uid
        if owner != APP_UID:
            raise CheckError(f"database owned by uid {owner}, not {APP_UID}")
        log("the HEALTHCHECK follows KNEETUNE_PORT; /data is owned by the image's user")
    finally:
        if args.keep:
            log(f"kept container {name} and data {data}")
        else:
            if c is not None:
                c.remove()
            shutil.rmtree(data, ignore_errors=True)
            if forwarding == "0" and IP_FORWARD.read_text().strip() != "0":
                IP_FORWARD.write_text("0\n")  # podman's bridge turned it on; put it back


# --- main -----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--state",
        type=Path,
        default=Path(os.environ.get("KNEETUNE_CHECK_STATE", DEFAULT_STATE)),
        help=f"container storage and scratch of the check (default {DEFAULT_STATE})",
    )
    p.add_argument("--cold", action="store_true", help="wipe the storage first (no cached base)")
    p.add_argument("--rebuild-base", action="store_true", help="rebuild the base image")
    p.add_argument("--dockerfile", type=Path, default=ROOT / "Dockerfile")
    p.add_argument("--python", default=sys.executable, help="python whose pip config to pass")
    p.add_argument("--max-updates", type=int, default=2, help="updates of the sim session")
    p.add_argument("--timeout", type=float, default=180.0, help="deadline of each wait (s)")
    p.add_argument("--keep", action="store_true", help="keep the containers and data dir")
    p.add_argument("--json", type=Path, default=None, help="write timings (s) and size here")
    args = p.parse_args(argv)

    timings: dict[str, float] = {}
    try:
        t = time.monotonic()
        installed = ensure_tools()
        timings["tools_s"] = time.monotonic() - t
        engine = Engine(args.state)
        if args.cold:
            engine.wipe()
        args.state.mkdir(parents=True, exist_ok=True)
        if args.rebuild_base or not engine.has_image(BASE_TAG):
            t = time.monotonic()
            build_base(engine)
            timings["base_build_s"] = time.monotonic() - t
            log(f"base image built in {timings['base_build_s']:.0f} s")
        t = time.monotonic()
        build_image(engine, args.python, args.dockerfile)
        timings["image_build_s"] = time.monotonic() - t
        log(f"image built in {timings['image_build_s']:.0f} s")
        size_mb = engine.image_size_mb(IMAGE_TAG)
        base_mb = engine.image_size_mb(BASE_TAG)
        t = time.monotonic()
        check_run(engine, args, timings)
        timings["run_checks_s"] = time.monotonic() - t
    except CheckError as e:
        print(f"docker-check: FAILED: {e}", file=sys.stderr, flush=True)
        return 1
    timings["total_s"] = time.monotonic() - T0
    summary = {
        "timings_s": {k: round(v, 1) for k, v in timings.items()},
        "image_mb": round(size_mb, 1),
        "base_mb": round(base_mb, 1),
        "installed": installed,
    }
    log("OK " + json.dumps(summary))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
