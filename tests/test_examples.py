"""The examples a user copies keep working: ``examples/raw_client.py`` decodes the lab's poses with
plain Zenoh and msgpack, so the wire contract the README states is guarded by a test; the client
examples (a script, a notebook) drive a live fleet through ``mechalab.connect``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import threading
import time
from pathlib import Path

import pytest

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Publisher, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.messages import PoseFrame, RobotPose
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.localizer.node import POSE_CACHE
from tests.conftest import Procs, Router

REPO = Path(__file__).resolve().parents[1]
FRAMES = 5


def _frame(k: int) -> PoseFrame:
    poses = [RobotPose(id=i, x=0.1 * i + 0.001 * k, y=-0.2 * i, theta=math.remainder(0.3 * i + 0.01 * k, 2 * math.pi))
             for i in range(1, 5)]
    return PoseFrame(frame=k, capture_time=0.04 * k, period=0.04, processing_time=0.01, poses=poses)


@pytest.mark.live
@pytest.mark.timeout(120)
def test_the_raw_client_decodes_the_localizers_pose_frames_and_skips_corrupt_ones(procs: Procs, router: Router
                                                                                  ) -> None:
    """The localizer's publisher as it is configured (advanced, with its cache) sends frames at
    50 Hz, a corrupted copy (one payload bit flipped: the CRC fails) before each; the raw client
    prints FRAMES frames, each equal to one sent, consecutive, none of the corrupted ones."""
    client = procs.python(str(REPO / "examples" / "raw_client.py"), "--router", router.endpoint, "--fleet",
                          router.fleet, "--frames", str(FRAMES), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    session = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    sent: dict[int, PoseFrame] = {}
    stop = threading.Event()
    try:
        pub = Publisher(session, keys.poses(router.fleet), PoseFrame, sender="localizer", clock=LabClock(),
                        cache=POSE_CACHE)
        raw_pub = session.declare_publisher(keys.poses(router.fleet))

        def publish() -> None:
            k = 0
            while not stop.wait(0.02):  # 50 Hz until the client has what it asked for
                msg = _frame(k)
                good = bytearray(_encoded(msg))
                good[len(good) // 2] ^= 0x10  # one bit of the body: decodes, but the CRC fails
                raw_pub.put(bytes(good))
                sent[k] = msg
                pub.put(msg)
                k += 1

        t = threading.Thread(target=publish, daemon=True)
        t.start()
        out, err = client.communicate(timeout=60)
        stop.set()
        t.join()
    finally:
        stop.set()
        close_session(session)
    assert client.returncode == 0, err.decode()[-2000:]
    lines = [json.loads(ln) for ln in out.decode().splitlines() if ln.strip()]
    assert len(lines) == FRAMES, lines
    numbers = [ln["frame"] for ln in lines]
    assert numbers == list(range(numbers[0], numbers[0] + FRAMES)), numbers  # consecutive: nothing lost or doubled
    for ln in lines:
        msg = sent[ln["frame"]]
        assert ln["t"] == msg.capture_time
        assert ln["poses"] == [[p.id, round(p.x, 4), round(p.y, 4), round(p.theta, 4)] for p in msg.poses]


def _encoded(msg: PoseFrame) -> bytes:
    from mechalab.protocol.codec import encode

    return encode(msg, sender="localizer", seq=0, stamp=time.time())


@pytest.mark.live
@pytest.mark.timeout(180)
def test_the_client_examples_drive_a_live_fleet(procs: Procs, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                                ) -> None:
    """``examples/formation_script.py`` (task, poses, e-stop) and ``examples/poses_notebook.py``
    (poses into an array, a plot) against two robots seen by the ideal camera."""
    monkeypatch.setenv("LAB_CAMERA", "ideal")  # what the camera renders is not what this tests
    fleet = Fleet(LaunchOptions(port=0, robots="1-2", rerun="off", recordings=tmp_path, echo_logs=False,
                                fleet=f"x{os.getpid()}", only=("localizer", "robots")), out=lambda s: None)
    fleet.start()
    try:
        router = ["--router", f"tcp/127.0.0.1:{fleet.port}", "--fleet", fleet.opts.fleet]
        script = procs.python(str(REPO / "examples" / "formation_script.py"), *router, "--for", "4",
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = script.communicate(timeout=120)
        assert script.returncode == 0, err.decode()[-3000:]
        figures = json.loads(out.decode().splitlines()[-1])
        assert figures["robots"] == [1, 2] and figures["frames"] >= 0.9 * 4 * 25, figures
        assert all(p > 0.01 for p in figures["path_length_m"]), figures  # the formation moved them
        assert figures["estop_ms"] >= 0.0
        png = tmp_path / "poses.png"
        note = procs.python(str(REPO / "examples" / "poses_notebook.py"), *router, "--for", "2", "--out", str(png),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = note.communicate(timeout=120)
        assert note.returncode == 0, err.decode()[-3000:]
        assert "poses of robots [1, 2]" in out.decode() and png.stat().st_size > 1000, out.decode()
    finally:
        fleet.stop()
