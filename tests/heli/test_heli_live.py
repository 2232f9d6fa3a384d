"""The heli service live: router + heli as processes; ``lab heli`` commands it (acks), its state
stream follows a commanded step, and its Rerun recording holds the rig's entities."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from protocol import keys
from protocol.bus import BusSettings, Subscriber, close_session, open_session
from protocol.clock import clock_from_env
from protocol.messages import HeliState
from services.console.cli import app
from services.console.launcher import Fleet, LaunchOptions

pytestmark = [pytest.mark.live, pytest.mark.timeout(120)]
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
        states = Subscriber(session, keys.rig_state(name, "heli"), HeliState, receiver="t", clock=clock_from_env(),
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
        assert bad.exit_code != 0 and "one of reference" in bad.output
        bad = runner.invoke(app, ["heli", "adapt", "--method", "magic", "--router", ep, "--fleet", name])
        assert bad.exit_code != 0 and "bad heli command" in bad.output
    finally:
        if session is not None:
            close_session(session)
        fleet.stop()
    rrd = list(tmp_path.rglob("heli*.rrd"))
    assert rrd, list(tmp_path.rglob("*"))
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(rrd[0]).stream()}
    assert {"/heli/angles/elevation", "/heli/error", "/heli/voltage", "/heli/params"} <= paths, paths
