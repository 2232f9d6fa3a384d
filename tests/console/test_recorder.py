"""The recorder: a 16-robot fleet's traffic at twice its full rate, every message a row (counted);
a failed transaction loses nothing; a restart into the same run records its gap."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from mechalab.protocol import keys
from mechalab.protocol.bus import MISS_HEARTBEAT_S, BusSettings, Presence, Publisher, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.messages import (
    Ack,
    Body,
    Event,
    GroundTruth,
    LinkStats,
    PoseFrame,
    RobotCommand,
    RobotPose,
    Telemetry,
)
from mechalab.protocol.node import ServiceNode
from mechalab.services.console import db
from mechalab.services.console.recorder import FLUSH_S, Recorder
from tests.conftest import Procs, Router, start_router

pytestmark = pytest.mark.live

N = 16


def _telemetry(rid: int, t: float) -> Telemetry:
    return Telemetry(robot=rid, state="RUN", mode="formation", controller="vfo_apf", pose=[0.1 * rid, t % 1, 0.3],
                     pose_age=0.02, reference=[0.1 * rid, 0.0, 0.3], error_position=0.002, error_heading=0.01,
                     u=[0.2, 0.1], wheel_speed=[5.0, 5.1], torque=[0.01, 0.01], battery=12.4, ir_min=0.2,
                     link=LinkStats(kind="rs232", tx_frames=int(t * 100), rx_frames=int(t * 100)))


def count(engine, table: str) -> int:  # noqa: ANN001
    with engine.connect() as conn:
        return int(conn.execute(select(func.count()).select_from(db.TABLES[table])).scalar() or 0)


@pytest.mark.timeout(120)
def test_recorder_keeps_up_with_16_robots_at_twice_full_rate(procs: Procs, router: Router, tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'lab.db'}"
    rec = procs.python("-m", "mechalab.services.console.recorder", env=router.env(LAB_DB=url, LAB_RUN_ID="r16"),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    session = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    clock = LabClock()
    try:
        presence = Presence(session, keys.alive(router.fleet, "recorder"))
        assert presence.wait_until(bool, 20.0), "recorder not live"
        fl = router.fleet
        kw = {"sender": "load", "clock": clock, "block": True}  # the test counts what it sent: no transport drop
        frames = Publisher(session, keys.poses(fl), PoseFrame, **kw)
        truth = Publisher(session, keys.truth(fl, "1-16"), GroundTruth, **kw)
        tel = [Publisher(session, keys.telemetry(fl, r), Telemetry, sender=f"robot_agent.{r}", clock=clock,
                         block=True) for r in range(1, N + 1)]
        acks = Publisher(session, keys.robot_ack(fl, 1), Ack, **kw)
        cmds = Publisher(session, keys.robot_cmd(fl, "all"), RobotCommand, **kw)
        events = Publisher(session, keys.events(fl, "load", "0"), Event, **kw)
        sent = {"frames": 0, "truth": 0, "tel": 0, "acks": 0, "cmds": 0, "events": 0}
        # 16 robots at full rate: 25 Hz frames, 50 Hz truth, 10 Hz telemetry each; here twice that
        tick_hz, seconds = 100, 4.0
        t_start = time.monotonic()
        for k in range(int(tick_hz * seconds)):
            t = clock.now()
            if k % 2 == 0:
                frames.put(PoseFrame(frame=sent["frames"], capture_time=t, period=0.02, processing_time=0.005,
                                     poses=[RobotPose(id=r, x=0.1 * r, y=0.0, theta=0.0) for r in range(1, N + 1)]))
                sent["frames"] += 1
            truth.put(GroundTruth(t=t, bodies=[Body(robot=r, x=0.1 * r, y=0.0, theta=0.0, v=0.2, omega=0.0)
                                               for r in range(1, N + 1)]))
            sent["truth"] += 1
            if k % 5 == 0:
                for p in tel:
                    p.put(_telemetry(int(p.key.split("/")[-2]), t))
                    sent["tel"] += 1
            if k % 50 == 0:
                cmds.put(RobotCommand(cmd_id=k + 1, action="estop"))
                acks.put(Ack(cmd_id=k + 1, robot=1, ok=True, state="ESTOP"))
                events.put(Event(level="info", text=f"tick {k}"))
                sent["cmds"] += 1
                sent["acks"] += 1
                sent["events"] += 1
            # pace the load like the fleet does: by the clock (a rate, not synchronisation)
            time.sleep(max(0.0, t_start + (k + 1) / tick_hz - time.monotonic()))
        rate = sent["frames"] / (time.monotonic() - t_start)
    finally:
        close_session(session, timeout=1.0)
    os.kill(rec.pid, signal.SIGTERM)  # the recorder writes what it has queued, then exits
    out, _ = rec.communicate(timeout=20)
    assert rec.returncode == 0, out.decode()[-2000:]
    assert rate > 45, rate  # the load really was twice the fleet's 25 Hz
    engine = db.connect(url, create=False)
    assert count(engine, "pose_frames") == sent["frames"]
    assert count(engine, "poses") == N * sent["frames"]
    assert count(engine, "truth") == N * sent["truth"]
    assert count(engine, "telemetry") == sent["tel"]
    assert count(engine, "commands") == sent["cmds"]
    assert count(engine, "acks") == sent["acks"]
    assert count(engine, "events") == sent["events"]
    with engine.connect() as conn:
        fr = [r[0] for r in conn.execute(select(db.pose_frames.c.frame).order_by(db.pose_frames.c.frame))]
    assert fr == list(range(sent["frames"]))


def test_a_failed_transaction_loses_nothing_and_a_restart_records_the_gap(router: Router, tmp_path: Path,
                                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    url = f"sqlite:///{tmp_path / 'lab.db'}"
    engine = db.connect(url)
    settings = BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet)
    clock = LabClock()
    # the frames' capture times: on the lab clock, an hour ahead of it. The recorder stores the
    # router's heartbeats too (~1 Hz, stamped on the lab clock), and a gap starts at the newest row
    # of any table: frames stamped 100 s into lab time once had a heartbeat stored after them, the
    # gap then began after every later frame and none was written (a fresh clone's run)
    t0 = clock.now() + 3600.0
    pub_node = ServiceNode("localizer", settings=settings, clock=clock, heartbeat=False)
    node = ServiceNode("recorder", settings=settings, clock=clock, heartbeat=False, announce=False)
    # the recorder's token as the publisher's session sees it: its session declared its
    # subscriptions before the token, so once the token reached this session through the router,
    # the router routes this session's frames to them (published earlier, they may go nowhere:
    # once, the restarted recorder's 5 frames never came and the gap ended at another row's time)
    recorder_seen = Presence(pub_node.session, keys.alive(router.fleet, "recorder"))

    def recording(on: ServiceNode) -> Recorder:  # a recorder into run "rg" on node ``on``, seen live
        r = Recorder(on, engine, "rg")
        on.announce()
        assert recorder_seen.wait_until(bool, 10.0)
        return r

    try:
        rec = recording(node)
        pub = pub_node.publisher(keys.poses(router.fleet), PoseFrame, block=True)

        def restart() -> None:  # the recorder stopped and seen gone, then a new one into the same run
            nonlocal node, rec
            node.close()
            assert recorder_seen.wait_until(lambda alive: not alive, 10.0)
            node = ServiceNode("recorder", settings=settings, clock=clock, heartbeat=False, announce=False)
            rec = recording(node)

        def gaps() -> list[Any]:
            with engine.connect() as conn:
                return conn.execute(select(db.gaps.c.start, db.gaps.c.end).order_by(db.gaps.c.start)).all()

        def at(k: int) -> object:  # frame k's capture time, as stored (approx's default rel=1e-6 of
            return pytest.approx(t0 + 0.04 * k, abs=1e-9)  # an epoch-sized t0 would be half an hour)

        def publish(first: int, n: int) -> None:
            for k in range(first, first + n):
                pub.put(PoseFrame(frame=k, capture_time=t0 + 0.04 * k, period=0.04, processing_time=0.004,
                                  poses=[RobotPose(id=1, x=0.0, y=0.0, theta=0.0)]))

        def wait_queued(n: int, table: str = "pose_frames", timeout: float = 5.0) -> None:
            sub = rec.subs[table]
            deadline = time.monotonic() + timeout
            while len(sub._queue) < n and time.monotonic() < deadline:
                sub.wait_newer(sub.version, 0.2)
            assert len(sub._queue) >= n, f"{len(sub._queue)} of {n} {table} reached the recorder"

        publish(0, 20)
        wait_queued(20)
        wait_queued(1, "service_stats", 10 * ServiceNode.HEARTBEAT_S)  # a router heartbeat: the case that once failed
        real_begin = engine.begin
        calls = {"n": 0}

        def failing_begin():  # noqa: ANN202
            calls["n"] += 1
            raise RuntimeError("database is locked")

        monkeypatch.setattr(engine, "begin", failing_begin)
        with pytest.raises(RuntimeError):
            rec.flush()
        monkeypatch.setattr(engine, "begin", real_begin)
        assert calls["n"] == 1 and count(engine, "pose_frames") == 0
        # what the failed transaction held, all of it, once: 20 frames and their 20 poses (the
        # count per table: the router's heartbeats are rows of their own)
        written = rec.flush()
        assert rec.rows["pose_frames"] == 20 and rec.rows["poses"] == 20, (written, dict(rec.rows))
        assert written == sum(rec.rows.values()), (written, dict(rec.rows))
        assert count(engine, "pose_frames") == 20

        restart()  # a new recorder into the same run: the time between is a gap
        # the localizer's cache sends a restarted recorder recent frames its predecessor stored
        # (seen in a fresh clone: every frame of a kill-and-restart run stored twice): skipped
        publish(15, 5)
        publish(100, 5)
        wait_queued(10)
        rec.flush()
        # 0.16 s of recording since the restart: frames the cache may still send would fall in it
        assert gaps() == []  # not yet written
        rec.flush(final=True)  # the last flush writes it (a running recorder: GAP_SETTLE_S after resuming)
        assert gaps() == [(at(19), at(100))]
        assert count(engine, "pose_frames") == 25 and count(engine, "poses") == 25 and rec.skipped_frames == 5
        # frames the localizer's cache answers after the gap was written (a loaded machine's late
        # query: seen once in a fresh clone, 148 rows inside a gap): the gap now ends at the first
        publish(50, 5)
        wait_queued(5)
        rec.flush()
        assert gaps() == [(at(19), at(50))]
        assert count(engine, "pose_frames") == 30

        # a third recorder, handed frames its predecessor was down for (it went live after they were
        # captured and was killed before the cache answered it: a fresh clone's run, 144 rows inside
        # a gap): the predecessor's gap ends at the first of them, and this one's own gap is written
        restart()
        publish(30, 5)
        publish(120, 5)
        wait_queued(10)
        rec.flush(final=True)
        assert gaps() == [(at(19), at(30)), (at(104), at(120))]
        assert count(engine, "pose_frames") == 40 and rec.skipped_frames == 0
        assert count(engine, "runs") == 1
    finally:
        recorder_seen.undeclare()
        node.close()
        pub_node.close()


@pytest.mark.timeout(120)
@pytest.mark.parametrize("cache", [0, 2000], ids=["plain", "cached"])
def test_frames_the_router_drops_for_a_stalled_recorder_come_back_from_the_publishers_cache(
        procs: Procs, tmp_path: Path, cache: int) -> None:
    """The recorder's process stopped (SIGSTOP: a GC pause or a descheduled process, made long)
    while the localizer publishes: the router's queue to it fills and droppable frames are dropped
    (``plain``: the loss this guards against, shown to happen). With the localizer's cache
    (``cached``: its pose publisher) the recorder asks for what it missed and the database holds
    every frame."""
    url = f"sqlite:///{tmp_path / 'lab.db'}"
    # stopped, not gone: a stall past the lease ends the recorder's session (on SIGCONT its Zenoh
    # finds the router silent for longer than the router's lease and closes, before it reads what
    # waits in the socket), and it rejoins: the restart tests' case, where a publisher without a
    # cache (the marker) is lost. Putting the 1000 frames took 1.3-2.2 s beside six busy loops,
    # past the fleet's 1 s lease (the token went and came back at once). So the router's lease here
    # is 10 s, and the test asserts the stall stayed under it.
    lease_ms = 10_000
    router = start_router(procs, LAB_ZENOH_LEASE_MS=str(lease_ms))
    rec = procs.python("-m", "mechalab.services.console.recorder",
                       env=router.env(LAB_DB=url, LAB_RUN_ID="rs", LAB_ZENOH_LEASE_MS=str(lease_ms)),
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    session = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    clock = LabClock()
    n_stalled = 1000  # frames of ~12 kB while stopped: ~12 MB, past the socket buffers and queues
    try:
        presence = Presence(session, keys.alive(router.fleet, "recorder"))
        assert presence.wait_until(bool, 20.0), "recorder not live"
        pub = Publisher(session, keys.poses(router.fleet), PoseFrame, sender="localizer.0", clock=clock, cache=cache)
        marker = Publisher(session, keys.events(router.fleet, "test", "0"), Event, sender="test.0", clock=clock,
                           block=True)
        poses = [RobotPose(id=r, x=0.01 * r, y=-0.01 * r, theta=0.001 * r) for r in range(1, 255)]

        def frame(k: int) -> PoseFrame:
            return PoseFrame(frame=k, capture_time=100.0 + 0.04 * k, period=0.04, processing_time=0.004, poses=poses)

        def rows(table: str) -> int:
            if not (tmp_path / "lab.db").exists():
                return 0
            engine = db.connect(url, create=False)
            try:
                return count(engine, table)
            finally:
                engine.dispose()  # a poll leaves no connection open on the recorder's file

        def wait_rows(table: str, n: int, idle_s: float) -> int:
            """Rows of ``table`` (pose frames or events) once there are ``n``, or once the recorder
            stored nothing in either for ``idle_s``: a deadline on its progress, not on its total,
            which is the recorder's Python working through 1000 frames of 254 robots (~6 s idle,
            75 s with its scheduling group at niceness 15 beside two busy loops)."""
            last: dict[str, int] = {}
            since = time.monotonic()
            while (now := {t: rows(t) for t in ("pose_frames", "events")})[table] < n:
                if now != last:
                    last, since = now, time.monotonic()
                elif time.monotonic() - since > idle_s:
                    break
                time.sleep(FLUSH_S)  # polling a condition at the recorder's commit period, under a deadline
            return now[table]

        pub.put(frame(0))
        assert wait_rows("pose_frames", 1, 10.0) == 1  # the route to the recorder is up
        os.kill(rec.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        try:
            for k in range(1, n_stalled + 1):
                pub.put(frame(k))
        finally:
            os.kill(rec.pid, signal.SIGCONT)
            stalled = time.monotonic() - t_stop
        marker.put(Event(level="info", text="after the stall"))  # blocking: it gets through
        # the marker comes behind the recorder's backlog; recovered frames come after it (asked for
        # once the gap is seen, answered behind the backlog): 40 of the publisher's heartbeats
        # (MISS_HEARTBEAT_S) with no row stored, and the count is final
        idle_s = 40 * MISS_HEARTBEAT_S
        marked = wait_rows("events", 1, idle_s)
        if marked:
            wait_rows("pose_frames", n_stalled + 1, idle_s if cache else 0.0)
        seen = [(round(t, 2), alive) for t, _k, alive in presence.events]
    finally:
        close_session(session, timeout=1.0)
    os.kill(rec.pid, signal.SIGTERM)
    out, _ = rec.communicate(timeout=20)
    log = out.decode()
    assert rec.returncode == 0, log[-2000:]
    assert stalled < lease_ms / 1000, f"the stall ({stalled:.2f} s) outlasted the recorder's lease"
    assert marked, (f"the recorder stored nothing for {idle_s} s (stopped {stalled:.2f} s; "
                    f"its token {seen}): {log[-3000:]}")
    got = rows("pose_frames")
    print(f"[stalled recorder, {'cached' if cache else 'plain'}] {got} of {n_stalled + 1} frames recorded")
    if cache:
        said = [ln for ln in log.splitlines() if "lost" in ln or "unrecovered" in ln]
        assert got == n_stalled + 1, f"{n_stalled + 1 - got} frames lost with the publisher's cache: {said}"
    else:
        assert got < n_stalled + 1, "the stall dropped nothing: the test no longer provokes the loss"
