"""``lab up``: start, liveliness, crash reports, and stop within 5 s without orphans."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mechalab.services.console.launcher import Fleet, LaunchError, LaunchOptions

pytestmark = pytest.mark.live


def _pgids_alive(pgids: set[int]) -> list[int]:
    """PIDs of live (non-zombie) processes in any of these process groups."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        state, pgrp = fields[0], int(fields[2])
        if pgrp in pgids and state != "Z":
            out.append(int(d.name))
    return out


def _opts(tmp_path: Path, **kw) -> LaunchOptions:  # noqa: ANN003
    base = dict(port=0, robots=2, rerun="off", recordings=tmp_path, echo_logs=False, fleet=f"l{os.getpid()}")
    base.update(kw)
    return LaunchOptions(**base)


def test_start_live_stop_leaves_no_process(tmp_path: Path) -> None:
    lines: list[str] = []
    fleet = Fleet(_opts(tmp_path, profiles=("rigs",)), out=lines.append)  # the whole lab
    try:
        fleet.start()
        pids = fleet.pids()
        assert set(pids) == {"router", "localizer", "robots", "recorder", "heli", "pkm"}  # --rerun off: no writer
        live = {k.split("/")[3] for k in fleet.presence.alive()}
        assert {"router", "localizer", "robots", "heli", "pkm", "robot_agent"} <= live
    finally:
        t = time.monotonic()
        codes = fleet.stop()
        took = time.monotonic() - t
    assert took < 5.0, took
    assert all(c == 0 for c in codes.values()), codes
    assert _pgids_alive(set(pids.values())) == []
    assert (tmp_path / fleet.run_id / "logs" / "router.log").read_text()


def test_a_crashed_service_is_reported_with_status_and_last_lines(tmp_path: Path) -> None:
    lines: list[str] = []
    fleet = Fleet(_opts(tmp_path, only=("heli",)), out=lines.append)
    try:
        fleet.start()
        os.kill(fleet.pids()["heli"], signal.SIGKILL)
        fleet.children["heli"].proc.wait(timeout=5)
        reports = fleet.check()
        assert len(reports) == 1
        assert "heli" in reports[0] and "killed by SIGKILL" in reports[0]
        assert "heli up" in reports[0]  # its last log lines
        assert fleet.crashed == {"heli": -signal.SIGKILL}
    finally:
        fleet.stop()


def test_a_restart_waits_for_the_killed_process_token_to_go_before_it_waits_for_the_new_one(tmp_path: Path) -> None:
    """A kill -9 leaves the old process's liveliness token up until the router notices (the 1 s
    lease): a restart right after it must not take that token for the new process being live
    (the recorder's fault test once measured its outage from such a "live")."""
    fleet = Fleet(_opts(tmp_path, only=("heli",)), out=lambda s: None)
    try:
        fleet.start()
        assert fleet.presence is not None
        old = fleet.pids()["heli"]
        fleet.kill("heli", signal.SIGKILL)
        fleet.restart("heli")
        returned = time.monotonic()
        assert fleet.pids()["heli"] != old
        heli = [(t, up) for t, key, up in fleet.presence.events if "/heli/" in key]
        downs = [t for t, up in heli if not up]
        assert downs, heli  # the old token went
        assert any(up and downs[0] < t <= returned for t, up in heli), heli  # then the new one came, before the return
    finally:
        fleet.stop()


def test_a_service_that_fails_at_start_is_a_launch_error(tmp_path: Path) -> None:
    compose = tmp_path / "compose.yaml"
    compose.write_text(
        "services:\n"
        "  router:\n    command: [python, -m, mechalab.protocol.router]\n"
        "    environment: {LAB_ROUTER_LISTEN: '${LAB_ROUTER_LISTEN}'}\n"
        "  broken:\n    command: [python, -c, \"print('cannot find the camera'); raise SystemExit(3)\"]\n"
        "    depends_on: [router]\n"
    )
    fleet = Fleet(_opts(tmp_path, compose_file=compose, ready_timeout=20), out=lambda s: None)
    with pytest.raises(LaunchError) as ei:
        fleet.start()
    assert "broken" in str(ei.value) and "exit status 3" in str(ei.value)
    assert "cannot find the camera" in str(ei.value)
    assert _pgids_alive(set(fleet.pids().values())) == []


_WEDGED = """
import threading
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals
setup_logging("wedged")
stop = stop_on_signals(StopEvent(), "wedged")
node = ServiceNode("wedged", stop_event=stop)
def stuck_in_a_call_that_never_returns():
    threading.Event().wait()
threading.Thread(target=stuck_in_a_call_that_never_returns).start()  # not a daemon: exit waits for it
stop.wait()
node.close()
"""


def test_a_service_that_does_not_stop_on_sigterm_leaves_its_stacks_in_its_log_and_is_killed(tmp_path: Path) -> None:
    """A hung shutdown must say where it hung: before the SIGKILL the launcher has the service
    print every thread's stack (faulthandler, set up by ``setup_logging``) into its log."""
    compose = tmp_path / "compose.yaml"
    env = ("    environment: {LAB_FLEET: '${LAB_FLEET}', LAB_ZENOH_MODE: client, "
           "LAB_ZENOH_CONNECT: '${LAB_ZENOH_CONNECT}', LAB_ZENOH_LISTEN: '${LAB_ZENOH_LISTEN}', LAB_SECURE: '0'}\n")
    compose.write_text(
        "services:\n"
        "  router:\n    command: [python, -m, mechalab.protocol.router]\n"
        "    environment: {LAB_ROUTER_LISTEN: '${LAB_ROUTER_LISTEN}'}\n"
        f"  wedged:\n    command: [python, -c, {json.dumps(_WEDGED)}]\n" + env +
        "    depends_on: [router]\n"
    )
    lines: list[str] = []
    fleet = Fleet(_opts(tmp_path, compose_file=compose, stop_timeout=3.0), out=lines.append)
    try:
        fleet.start()
        pids = fleet.pids()
    finally:
        codes = fleet.stop()
    assert codes == {"router": 0, "wedged": -signal.SIGKILL}, codes
    log = (tmp_path / fleet.run_id / "logs" / "wedged.log").read_text()
    assert "SIGTERM received" in log
    assert "in stuck_in_a_call_that_never_returns" in log, log[-2000:]
    assert any("wedged did not stop on SIGTERM (its threads' stacks are in" in line for line in lines), lines
    assert _pgids_alive(set(pids.values())) == []


_STOPPING = """
import os, sys
from pathlib import Path
from mechalab.protocol.node import ServiceNode, StopEvent, setup_logging, stop_on_signals
name, other = sys.argv[1], Path(sys.argv[2])
setup_logging(name)
stop = stop_on_signals(StopEvent(), name)
Path(sys.argv[3]).write_text(str(os.getpid()))  # before it is live: the launcher's start waits for that
node = ServiceNode(name, stop_event=stop)
stop.wait()
pid = int(other.read_text())
print(f"{name} stopping; {other.stem} still running: {Path(f'/proc/{pid}').exists()}", flush=True)
node.close()
"""


def test_a_service_stops_after_the_services_that_depend_on_it(tmp_path: Path) -> None:
    """As ``docker compose stop``: the dependents first (a service logging to the Rerun writer
    sends its last batch), then what they depend on, the router last. The dependency sees its
    dependent gone (reaped) when its own SIGTERM comes; the dependent saw it running."""
    compose = tmp_path / "compose.yaml"
    env = ("    environment: {LAB_FLEET: '${LAB_FLEET}', LAB_ZENOH_MODE: client, "
           "LAB_ZENOH_CONNECT: '${LAB_ZENOH_CONNECT}', LAB_ZENOH_LISTEN: '${LAB_ZENOH_LISTEN}', LAB_SECURE: '0'}\n")
    sink, source = tmp_path / "sink.pid", tmp_path / "source.pid"
    compose.write_text(
        "services:\n"
        "  router:\n    command: [python, -m, mechalab.protocol.router]\n"
        "    environment: {LAB_ROUTER_LISTEN: '${LAB_ROUTER_LISTEN}'}\n"
        f"  source:\n    command: [python, -c, {json.dumps(_STOPPING)}, source, '{sink}', '{source}']\n" + env +
        "    depends_on: [router, sink]\n"
        f"  sink:\n    command: [python, -c, {json.dumps(_STOPPING)}, sink, '{source}', '{sink}']\n" + env +
        "    depends_on: [router]\n"
    )
    fleet = Fleet(_opts(tmp_path, compose_file=compose), out=lambda s: None)
    try:
        fleet.start()
        assert [w and [c.name for c in w] for w in fleet._stop_waves()] == [["source"], ["sink"], ["router"]]
    finally:
        codes = fleet.stop()
    assert codes == {"router": 0, "sink": 0, "source": 0}, codes
    logs = tmp_path / fleet.run_id / "logs"
    assert "source stopping; sink still running: True" in (logs / "source.log").read_text()
    assert "sink stopping; source still running: False" in (logs / "sink.log").read_text()


def test_lab_up_stops_everything_on_ctrl_c(tmp_path: Path) -> None:
    p = subprocess.Popen(
        [sys.executable, "-m", "mechalab.services.console.cli", "up", "--port", "0", "--robots", "2", "--rerun", "off",
         "--quiet", "--fleet", f"c{os.getpid()}", "--profile", "rigs"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )
    pids: list[int] = []
    try:
        assert p.stdout is not None
        for line in p.stdout:
            m = re.search(r"started \S+ \(pid (\d+)\)", line)
            if m:
                pids.append(int(m.group(1)))
            if "services live" in line:
                break
        assert len(pids) == 6  # router, localizer, robots, recorder, heli, pkm
        t = time.monotonic()
        p.send_signal(signal.SIGINT)
        rest, _ = p.communicate(timeout=10)
        assert time.monotonic() - t < 5.0
        assert "stopped:" in rest
        assert p.returncode == 0
        assert _pgids_alive(set(pids)) == []
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
        for pid in pids:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)


def test_a_missing_calibration_is_computed_before_the_services_and_the_lab_clock_start(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No calibration cached: ``lab up`` calibrates first (in its own process), then recomputes
    the fleet's variables, so the lab clock's epoch is after the calibration; with one cached it
    does nothing. (The calibration itself is stubbed here: only the order is under test.)"""
    import mechalab.services.localizer.calibration as cal

    calls: list[float] = []

    def fake(path: Path, *a: object, **kw: object) -> None:
        calls.append(time.time())
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text("{}")

    monkeypatch.setattr(cal, "load_or_calibrate", fake)
    fleet = Fleet(_opts(tmp_path, extra_env={"LAB_CALIBRATION_DIR": str(tmp_path / "cal"), "LAB_CAMERA": "rendered"}),
                  out=lambda s: None)
    fleet._vars = fleet.variables()
    specs = fleet.specs()
    assert fleet._ensure_calibration(specs) and len(calls) == 1
    assert cal.calibration_path(fleet._vars).is_file()
    assert float(fleet.variables()["LAB_EPOCH"]) >= calls[0]  # what start() recomputes after it
    assert not fleet._ensure_calibration(specs) and len(calls) == 1  # cached: nothing to do
    ideal = Fleet(_opts(tmp_path, extra_env={"LAB_CALIBRATION_DIR": str(tmp_path / "none"), "LAB_CAMERA": "ideal"}),
                  out=lambda s: None)
    ideal._vars = ideal.variables()
    assert not ideal._ensure_calibration(ideal.specs()) and len(calls) == 1


def test_the_kernel_stamp_follows_the_sources_numba_caches_by(tmp_path: Path) -> None:
    """``lab up`` compiles a service's kernels before the fleet starts only when this stamp moved:
    a changed, added or removed source moves it, nothing else does."""
    from mechalab.services.console.kernels import kernel_stamp

    pkg = tmp_path / "svc"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    first = kernel_stamp("svc", tmp_path)
    assert kernel_stamp("svc", tmp_path) == first
    (pkg / "notes.txt").write_text("not a source")
    assert kernel_stamp("svc", tmp_path) == first
    (pkg / "a.py").write_text("x = 22\n")  # another size
    changed = kernel_stamp("svc", tmp_path)
    assert changed != first
    (pkg / "b.py").write_text("")
    assert kernel_stamp("svc", tmp_path) != changed


def test_a_warm_up_waits_for_the_one_holding_its_package_lock(tmp_path: Path) -> None:
    """Two compilers of one package's kernels never run at once: a second taker of the lock (another
    ``lab up``, a test's fleet beside the suite's warm-up) waits until the first lets it go."""
    import fcntl
    import subprocess
    import sys

    (tmp_path / "svc").mkdir()  # a package's folder (its __pycache__ the lock makes)
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from pathlib import Path; "
         "from mechalab.services.console.kernels import kernel_lock\n"
         "with kernel_lock('svc', services=Path(sys.argv[1])):\n"
         "    print('held', flush=True); sys.stdin.readline()", str(tmp_path)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout is not None and holder.stdin is not None
        assert holder.stdout.readline().strip() == "held"
        with (tmp_path / "svc" / "__pycache__" / "kernels.lock").open("a") as f:
            with pytest.raises(BlockingIOError):
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            holder.stdin.write("\n")
            holder.stdin.flush()
            assert holder.wait(timeout=10) == 0
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free now: taken at once
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
