"""The heli service live: router + heli as processes; ``lab heli`` commands it (acks), its state
stream follows a commanded step, and its Rerun recording holds the rig's entities."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Subscriber, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.messages import HeliState
from mechalab.services.console.cli import app
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.heli.node import TICK_HZ
from tests.helpers.stall import rig_lag, stall
from tests.helpers.stats import heartbeat

pytestmark = [pytest.mark.live, pytest.mark.kernel_free, pytest.mark.timeout(120)]
runner = CliRunner()


def test_heli_service_takes_commands_and_tracks_a_step(tmp_path: Path) -> None:
    fleet = Fleet(LaunchOptions(port=0, robots="1", rerun="save", recordings=tmp_path, echo_logs=False,
                                fleet=f"h{os.getpid()}", only=("heli",)), out=lambda s: None)
    fleet.start()
    session = None
    try:
        ep = f"tcp/127.0.0.1:{fleet.port}"
        name = fleet.opts.fleet
        session = open_session(BusSettings(mode="client", connect=(ep,), fleet=name))
        clock = clock_from_env()
        states = Subscriber(session, keys.rig_state(name, "heli"), HeliState, receiver="t", clock=clock,
                            mode="queue", order="all")

        def lab(*args: str) -> str:
            res = runner.invoke(app, ["heli", *args, "--router", ep, "--fleet", name])
            assert res.exit_code == 0, res.output
            return res.output

        assert "heli: reference ok" in lab("reference", "--kind", "step", "--elevation", "0.1", "--travel", "0.5")
        t0 = time.monotonic()
        last = None
        version = 0
        while time.monotonic() - t0 < 25.0:
            for env in states.drain():
                last = env.body
            if last is not None and abs(last.angles[0] - 0.1) < 0.01 and abs(last.angles[2] - 0.5) < 0.02:
                break
            version = states.wait_newer(version, 0.2)
        assert last is not None and abs(last.angles[0] - 0.1) < 0.01 and abs(last.angles[2] - 0.5) < 0.02, last
        assert "heli: adapt ok" in lab("adapt", "--method", "integral")
        assert "heli: gust ok" in lab("gust", "--torque", "0.1")
        bad = runner.invoke(app, ["heli", "spin", "--router", ep, "--fleet", name])
        assert bad.exit_code != 0 and "'spin' is not one of 'reference'" in " ".join(bad.output.split())
        bad = runner.invoke(app, ["heli", "adapt", "--method", "magic", "--router", ep, "--fleet", name])
        assert bad.exit_code != 0 and "'magic' is not one of 'off'" in " ".join(bad.output.split())
        # out of the rig's range: refused by the console before sending (exit 2) ...
        bad = runner.invoke(app, ["heli", "reference", "--kind", "setpoint", "--elevation", "3", "--router", ep,
                                  "--fleet", name])
        assert bad.exit_code == 2 and "outside the rig's range" in bad.output, bad.output
        # ... and by the rig if such a command gets through (a refused ack; the reference kept)
        from mechalab.protocol.bus import Publisher
        from mechalab.protocol.messages import Ack, HeliCommand, HeliReference

        acks = Subscriber(session, keys.rig_ack(name, "heli"), Ack, receiver="t", clock=clock_from_env(),
                          mode="queue", order="all")
        pub = Publisher(session, keys.rig_cmd(name, "heli"), HeliCommand, sender="t", clock=clock_from_env())
        got = None
        for _ in range(3):  # a publisher's first put can precede the route: resend, the rig dedupes
            pub.put(HeliCommand(cmd_id=901, action="reference", reference=HeliReference(kind="setpoint",
                                                                                         elevation=3.0)))
            deadline = time.monotonic() + 1.0
            while got is None and (left := deadline - time.monotonic()) > 0:
                env = acks.get(left)
                if env is not None and env.body.cmd_id == 901:
                    got = env.body
            if got is not None:
                break
        assert got is not None and not got.ok and "outside the rig's range" in got.reason, got
        for env in states.drain():
            last = env.body
        assert last.reference[0] == pytest.approx(0.1, abs=0.01)  # still following the accepted step
        # the machine stalls the service five times for 100 ms: the late ticks simulate the slots
        # they stand for, so the rig's clock keeps lab time (it lost 80 ms a stall before)
        before = rig_lag(states, lambda e: e.body.t)
        stall(fleet.children["heli"].proc.pid, 5, 0.1, 0.3)
        after = rig_lag(states, lambda e: e.body.t)
        assert abs(after - before) < 2 / TICK_HZ, (before, after)  # within two ticks of it
        # and its heartbeat says so: nothing written off, the tick loop's slots counted
        now = states.get(2.0)  # the fleet's lab time (its epoch is the run's, not this process's)
        assert now is not None
        hb = heartbeat(session, name, "heli", clock, now.stamp)
        assert hb.counters.get("clock.lost_periods") == 0 and hb.counters["cmd.executed"] > 0, hb.counters
        assert {lp.name for lp in hb.loops} == {"tick"}, hb.loops
    finally:
        if session is not None:
            close_session(session)
        fleet.stop()
    rrd = list(tmp_path.rglob("heli*.rrd"))
    assert rrd, list(tmp_path.rglob("*"))
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(rrd[0]).stream()}
    assert {"/heli/angles/elevation", "/heli/error", "/heli/voltage", "/heli/params"} <= paths, paths
