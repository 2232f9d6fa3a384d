"""``make compose-check``: ``docker compose up`` proven on a real Docker engine, on loopback only.

Not in CI (it takes minutes and needs root). What it does, and undoes:

1. Debian's ``docker.io`` (and ``docker-compose`` where the ``docker compose`` plugin is missing)
   and ``debootstrap`` installed if absent.
2. A private ``dockerd`` on its own socket, data root and exec root, no bridge, no iptables (every
   container runs with the host's network: nothing listens beyond this machine), stopped at the end.
3. The base image: pulled if the registry answers, otherwise a Debian bookworm (Python 3.11)
   built with ``debootstrap`` and ``docker import``ed; passed as ``--build-arg BASE=…``.
4. The image built (``docker/constraints.txt``: the tested environment's versions; the camera
   calibrated at build time), then the fleet brought up with ``compose.yaml`` as the check runs it
   (``host_network_file``): every service on the host's network with endpoints on 127.0.0.1, the
   recordings in a directory of the check's.
5. From the host, as the operator would: ``lab status`` (every service live), ``lab task``,
   ``lab stop`` and ``--release`` with the console's identity; an e-stop with a robot's identity
   (refused by the router's access control: no robot acks it); the recorder's database on the
   volume, with the run's pose frames. The figures printed, the last line one JSON object.
6. Everything torn down: the containers, the daemon (its data root is kept for the next run's
   image cache, under ``$LAB_DOCKER_DIR``, default /tmp/mechalab-docker).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
WORK = Path(os.environ.get("LAB_DOCKER_DIR", "/tmp/mechalab-docker"))
SOCK = WORK / "docker.sock"
BASE_PULLED = "python:3.11-slim"
BASE_BUILT = "mechalab-base:bookworm-hostca"
HOST_CA = Path("/etc/ssl/certs/ca-certificates.crt")  # what this machine trusts (its egress proxy's CA too)
PROJECT = "mechalab-check"
RIG_SERVICES = ("heli", "pkm")


def say(text: str) -> None:
    print(f"[compose-check] {text}", flush=True)


def run(*args: str, check: bool = True, env: dict[str, str] | None = None, timeout: float | None = None,
        capture: bool = False) -> subprocess.CompletedProcess[str]:
    say("$ " + " ".join(args))
    return subprocess.run(args, check=check, env=env, timeout=timeout, text=True,
                          stdout=subprocess.PIPE if capture else None, stderr=subprocess.STDOUT if capture else None)


def docker_env() -> dict[str, str]:
    return {**os.environ, "DOCKER_HOST": f"unix://{SOCK}", "DOCKER_BUILDKIT": "0"}


def compose_cmd() -> list[str]:
    """``docker compose`` (the v2 plugin) if there is one, else Debian's ``docker-compose`` (v1)."""
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    return ["docker-compose"]


# --- 1. packages ---------------------------------------------------------------------------------
def ensure_packages() -> None:
    want = [pkg for pkg, tool in (("docker.io", "dockerd"), ("debootstrap", "debootstrap")) if not shutil.which(tool)]
    if compose_cmd() == ["docker-compose"] and not shutil.which("docker-compose"):
        want.append("docker-compose")
    if want:
        run("apt-get", "update", "-q")
        run("apt-get", "install", "-y", "-q", "--no-install-recommends", *want,
            env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})


# --- 2. a private daemon -----------------------------------------------------------------------------
@contextmanager
def private_dockerd() -> Iterator[None]:
    WORK.mkdir(parents=True, exist_ok=True)
    log = (WORK / "dockerd.log").open("w")
    proc = subprocess.Popen(["dockerd", "--host", f"unix://{SOCK}", "--data-root", str(WORK / "data"),
                             "--exec-root", str(WORK / "exec"), "--pidfile", str(WORK / "dockerd.pid"),
                             "--bridge=none", "--iptables=false", "--ip6tables=false", "--ip-masq=false"],
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 60.0
        while subprocess.run(["docker", "version"], env=docker_env(), capture_output=True).returncode != 0:
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"dockerd did not come up (see {WORK / 'dockerd.log'})")
            time.sleep(0.5)  # polling the daemon's socket until it answers, under the deadline above
        say(f"dockerd up on {SOCK}")
        yield
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
        say("dockerd stopped")


# --- 3. the base image ------------------------------------------------------------------------------
def base_image() -> str:
    env = docker_env()
    if run("docker", "image", "inspect", BASE_BUILT, check=False, env=env, capture=True).returncode == 0:
        return BASE_BUILT
    try:
        if run("docker", "pull", BASE_PULLED, check=False, env=env, timeout=60, capture=True).returncode == 0:
            return BASE_PULLED
    except subprocess.TimeoutExpired:
        pass
    say("no registry: building a Debian bookworm base with debootstrap")
    rootfs = WORK / "rootfs"
    if rootfs.exists():
        shutil.rmtree(rootfs)
    run("debootstrap", "--variant=minbase", "--include=python3,python3-venv,python3-pip,ca-certificates",
        "bookworm", str(rootfs), "http://deb.debian.org/debian")
    if HOST_CA.is_file():  # the image reaches PyPI the way this machine does: trusting what it trusts
        shutil.copy(HOST_CA, rootfs / "etc/ssl/certs/ca-certificates.crt")
    tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
    subprocess.run(["docker", "import", "-", BASE_BUILT], stdin=tar.stdout, env=env, check=True)
    tar.wait()
    shutil.rmtree(rootfs)
    return BASE_BUILT


# --- 4. build and up ---------------------------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def host_network_file(port: int, recordings: Path) -> Path:
    """``compose.yaml`` as the check runs it: every service on the host's network (no published
    ports: Docker refuses them with host networking, and Compose merges an override's ports
    instead of dropping them), endpoints on loopback, the recordings in the check's directory.
    Everything else — images, commands, environment, profiles, dependencies — is the file's."""
    spec = yaml.safe_load((ROOT / "compose.yaml").read_text())
    for name, svc in spec["services"].items():
        svc.pop("ports", None)
        svc.pop("build", None)
        svc["network_mode"] = "host"
        env = dict(svc.get("environment") or {})
        env.update({"LAB_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}", "LAB_ZENOH_LISTEN": "tcp/127.0.0.1:0"})
        if name == "router":
            env["LAB_ROUTER_LISTEN"] = f"tcp/127.0.0.1:{port}"
        svc["environment"] = env
        svc["volumes"] = [f"{recordings}:/data/recordings", f"{ROOT / 'scenarios'}:/app/scenarios:ro"]
    spec = {k: v for k, v in spec.items() if not k.startswith("x-")}  # the anchors, resolved above
    path = WORK / "compose.check.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def host_lab(port: int, *args: str, identity: str = "console") -> subprocess.CompletedProcess[str]:
    from mechalab.protocol.bus import credentials

    user, password = credentials(identity)
    env = {**os.environ, "LAB_SECURE": "1", "LAB_ZENOH_USER": user, "LAB_ZENOH_PASSWORD": password,
           "COLUMNS": "120"}
    return run(sys.executable, "-m", "mechalab.services.console.cli", *args, "--router", f"tcp/127.0.0.1:{port}",
               check=False,
               env=env, capture=True, timeout=120)


def checks(port: int, recordings: Path, rigs: bool) -> dict[str, object]:
    import mechalab
    from mechalab.protocol.bus import BusSettings

    fig: dict[str, object] = {}
    settings = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{port}",), fleet="lab")
    t0 = time.monotonic()
    deadline = t0 + 120.0
    while True:  # the router's container takes a moment to listen: ask again until the deadline
        try:
            lab = mechalab.connect(settings=settings.with_identity("console"))
            break
        except mechalab.ConfigError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)
    fig["router_answers_s"] = round(time.monotonic() - t0, 1)
    with lab:
        ids = lab.wait_for(robots=[1, 2, 3, 4], timeout=120.0)
        frame = lab.poses(robots=ids, timeout=120.0)
        fig["first_frame_with_every_robot_s"] = round(time.monotonic() - t0, 1)
        fig["robots"] = ids
        say(f"camera sees robots {sorted(p.id for p in frame.poses)} (frame {frame.frame})")
    st = host_lab(port, "status")
    print(st.stdout)
    services = {"router", "localizer", "robots", "recorder", *(RIG_SERVICES if rigs else ())}
    fig["status_exit"] = st.returncode
    fig["services_in_status"] = sorted(s for s in services if s in st.stdout)
    task = host_lab(port, "task", "formation", "--kind", "circle", "-p", "radius=0.6", "-p", "period=40")
    print(task.stdout)
    fig["task_exit"] = task.returncode
    stop = host_lab(port, "stop")
    print(stop.stdout)
    fig["estop_exit"] = stop.returncode
    fig["estop_line"] = next((ln for ln in stop.stdout.splitlines() if "acked within" in ln), "")
    with mechalab.connect(settings=settings.with_identity("robot")) as rogue:  # a compromised robot computer
        try:
            rogue.estop(timeout=1.0)
            fig["robot_identity_estop"] = "acked (access control NOT applied)"
        except mechalab.LabError as exc:
            fig["robot_identity_estop"] = f"refused: {exc}"
    release = host_lab(port, "stop", "--release")
    fig["release_exit"] = release.returncode
    db = recordings / "compose" / "lab.db"
    deadline = time.monotonic() + 30.0
    frames = 0
    while time.monotonic() < deadline:  # the recorder flushes every second: wait for its rows
        if db.is_file():
            with sqlite3.connect(db) as conn:
                frames = conn.execute("select count(*) from pose_frames").fetchone()[0]
            if frames:
                break
        time.sleep(0.5)
    fig["db_on_volume"] = str(db) if db.is_file() else None
    fig["db_pose_frames"] = frames
    return fig


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", action="store_true", help="also the rigs (the compose profile 'rigs')")
    ap.add_argument("--no-cache", action="store_true", help="build the image from scratch (the base is kept)")
    a = ap.parse_args()
    if os.geteuid() != 0:
        raise SystemExit("compose-check needs root (apt, dockerd)")
    ensure_packages()
    compose = compose_cmd()
    fig: dict[str, object] = {"compose": " ".join(compose)}
    with private_dockerd():
        env = docker_env()
        base = base_image()
        fig["base_image"] = base
        t0 = time.monotonic()
        cert = ["--build-arg", f"PIP_CERT={HOST_CA}"] if base == BASE_BUILT and HOST_CA.is_file() else []
        run("docker", "build", "--network", "host", *(["--no-cache"] if a.no_cache else []), "--build-arg",
            f"BASE={base}", *cert, "-t", "mechalab:latest", str(ROOT), env=env)
        fig["build_s"] = round(time.monotonic() - t0, 1)
        size = run("docker", "image", "inspect", "mechalab:latest", "--format", "{{.Size}}", env=env, capture=True)
        fig["image_mb"] = round(int(size.stdout.strip()) / 1e6)
        port = free_port()
        recordings = WORK / "recordings"
        if recordings.exists():
            shutil.rmtree(recordings)
        recordings.mkdir(parents=True)
        files = ["-f", str(host_network_file(port, recordings))]
        profile = ["--profile", "rigs"] if a.rigs else []
        up = [*compose, "-p", PROJECT, *files, *profile]
        try:
            t1 = time.monotonic()
            run(*up, "up", "-d", "--no-build", env=env)
            fig.update(checks(port, recordings, a.rigs))
            fig["up_to_checked_s"] = round(time.monotonic() - t1, 1)
            ps = run(*up, "ps", env=env, capture=True)
            print(ps.stdout)
        finally:
            logs = run(*up, "logs", "--no-color", "--tail", "40", env=env, capture=True, check=False)
            (WORK / "compose.log").write_text(logs.stdout or "")
            run(*up, "down", "--timeout", "10", env=env, check=False)
    ok = (fig.get("status_exit") == 0 and fig.get("task_exit") == 0 and fig.get("estop_exit") == 0
          and fig.get("release_exit") == 0 and str(fig.get("robot_identity_estop", "")).startswith("refused")
          and int(fig.get("db_pose_frames") or 0) > 0)
    fig["ok"] = ok
    for k, v in fig.items():
        say(f"{k}: {v}")
    print(json.dumps(fig))
    if not ok:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
