"""The pkm service live: router + pkm as processes; ``lab pkm`` commands it (acks), its state
stream shows the carried ball tracked to millimetres and served balls hit, its events report each
hit, and its Rerun recording holds the rig's entities (3-D scene, camera frame, errors)."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.messages import Event, PkmState
from mechalab.services.console.cli import app
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.pkm.node import TICK_HZ
from tests.helpers.stall import rig_lag, stall
from tests.helpers.stats import heartbeat

pytestmark = [pytest.mark.live, pytest.mark.timeout(150)]
runner = CliRunner()


def _wait(states: Subscriber[PkmState], pred: Callable[[PkmState], bool], timeout: float) -> PkmState | None:
    t0, version, last = time.monotonic(), 0, None
    while time.monotonic() - t0 < timeout:
        for env in states.drain():
            last = env.body
            if pred(last):
                return last
        version = states.wait_newer(version, 0.2)
    return last


def test_pkm_service_tracks_and_hits(tmp_path: Path) -> None:
    fleet = Fleet(LaunchOptions(port=0, robots="1", rerun="save", recordings=tmp_path, echo_logs=False,
                                fleet=f"p{os.getpid()}", only=("pkm",)), out=lambda s: None)
    fleet.start()
    session = None
    try:
        ep = f"tcp/127.0.0.1:{fleet.port}"
        name = fleet.opts.fleet
        session = open_session(BusSettings(mode="client", connect=(ep,), fleet=name))
        clock = clock_from_env()
        states = Subscriber(session, keys.rig_state(name, "pkm"), PkmState, receiver="t", clock=clock,
                            mode="queue", order="all")
        events = Subscriber(session, keys.events(name), Event, receiver="t", clock=clock, mode="queue", order="all")

        def lab(*args: str) -> str:
            res = runner.invoke(app, ["pkm", *args, "--router", ep, "--fleet", name])
            assert res.exit_code == 0, res.output
            return res.output

        assert "pkm: serve ok" in lab("serve", "--path", "--speed", "0.5")
        out = lab("track", "--target", "0", "0", "0.35")
        assert "pkm: track ok" in out and "served" in out
        st = _wait(states, lambda s: s.mode == "track" and s.ball is not None and s.t > 2.0
                   and max(abs(e) for e in s.error) < 0.01, 20.0)
        assert st is not None and st.ball is not None and max(abs(e) for e in st.error) < 0.01, st
        assert abs(st.ball[2] - 0.35) < 0.01
        assert "pkm: hit ok" in lab("hit")
        assert "pkm: serve ok" in lab("serve", "--count", "3", "--interval", "2.2")
        st = _wait(states, lambda s: s.hits + s.misses >= 3, 30.0)
        assert st is not None and st.hits >= 2, st
        assert abs(st.joint_hz - 2000.0) < 1.0 and abs(st.visual_hz - 120.0) < 1.0, st
        texts = [e.body.text for e in events.drain()]
        assert sum("hit, paddle velocity" in t for t in texts) >= 2, texts
        assert "pkm: stop ok" in lab("stop")
        bad = runner.invoke(app, ["pkm", "dance", "--router", ep, "--fleet", name])
        assert bad.exit_code != 0 and "'dance' is not one of 'serve'" in " ".join(bad.output.split())
        refused = runner.invoke(app, ["pkm", "track", "--n", "0.5", "--router", ep, "--fleet", name])
        assert refused.exit_code == 2 and "n = 0.5 outside [1, 100] periods" in refused.output
        refused = runner.invoke(app, ["pkm", "track", "--target", "0", "0", "1.2", "--router", ep, "--fleet", name])
        assert refused.exit_code == 2 and "outside the camera's working range" in refused.output
        # the rig refuses what gets past a console (a refused ack)
        from mechalab.protocol.bus import Publisher
        from mechalab.protocol.messages import Ack, PkmCommand

        acks = Subscriber(session, keys.rig_ack(name, "pkm"), Ack, receiver="t", clock=clock, mode="queue",
                          order="all")
        pub = Publisher(session, keys.rig_cmd(name, "pkm"), PkmCommand, sender="t", clock=clock)
        got = None
        for _ in range(3):  # the first put can precede the route: resend, the rig dedupes
            pub.put(PkmCommand(cmd_id=907, action="track", target=[0.3, 0.0, 0.35]))
            deadline = time.monotonic() + 1.0
            while got is None and (left := deadline - time.monotonic()) > 0:
                env = acks.get(left)
                if env is not None and env.body.cmd_id == 907:
                    got = env.body
            if got is not None:
                break
        assert got is not None and not got.ok and "outside the frame" in got.reason, got
        # the machine stalls the service five times for 100 ms: the rig's clock keeps lab time
        before = rig_lag(states, lambda e: e.body.t)
        stall(fleet.children["pkm"].proc.pid, 5, 0.1, 0.3)
        after = rig_lag(states, lambda e: e.body.t)
        assert abs(after - before) < 2 / TICK_HZ, (before, after)  # within two ticks of it
        # and its heartbeat says so: nothing written off, the tick loop's slots counted
        now = states.get(2.0)  # the fleet's lab time (its epoch is the run's, not this process's)
        assert now is not None
        hb = heartbeat(session, name, "pkm", clock, now.stamp)
        assert hb.counters.get("clock.lost_periods") == 0 and hb.counters["cmd.executed"] > 0, hb.counters
        assert {lp.name for lp in hb.loops} == {"tick"}, hb.loops
    finally:
        if session is not None:
            close_session(session)
        fleet.stop()
    rrd = list(tmp_path.rglob("pkm*.rrd"))
    assert rrd, list(tmp_path.rglob("*"))
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(rrd[0]).stream()}
    assert {"/pkm/world/legs", "/pkm/world/paddle", "/pkm/world/ball", "/pkm/camera/image", "/pkm/camera/ball",
            "/pkm/error/x", "/pkm/condition"} <= paths, paths
