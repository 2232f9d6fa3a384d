"""Access: the fleet under the router's access control (``lab up --secure``,
mechalab/protocol/secure/router.json5).  The console's identity commands the robots; a rogue process with
another valid identity (a robot's, a guest's) is refused — its e-stop and its task reach no
robot, its forged pose frames move no estimate — and a process without valid credentials cannot
even connect."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Publisher, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.messages import PoseFrame, RobotCommand, RobotPose
from mechalab.services.console.commands import Console
from mechalab.services.console.launcher import Fleet, LaunchOptions
from tests.faults.harness import report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]
IDS = [1, 2]


@pytest.fixture(scope="module")
def secure_fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    fleet = Fleet(LaunchOptions(port=0, robots="1-2", rerun="off", recordings=tmp_path_factory.mktemp("rec"),
                                echo_logs=False, fleet=f"s{os.getpid()}", only=("localizer", "robots"),
                                secure=True), out=lambda s: None)
    fleet.start()
    try:
        yield fleet
    finally:
        fleet.stop()


def _settings(fleet: Fleet, user: str | None, password: str | None = None) -> BusSettings:
    s = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",), fleet=fleet.opts.fleet)
    if user is None:
        return s
    s = s.with_identity(user)
    return s if password is None else replace(s, password=password)


def test_only_the_console_commands_and_only_the_localizer_publishes_poses(secure_fleet: Fleet) -> None:
    console = Console(_settings(secure_fleet, "console"), "console")
    rogue = Console(_settings(secure_fleet, "robot"), "rogue")  # a compromised robot computer
    guest = open_session(_settings(secure_fleet, "guest"))
    try:
        assert console.wait_for_robots(IDS, timeout=20.0) == IDS
        for r in IDS:
            assert console.telemetry_of(r, timeout=3.0) is not None
        # the rogue's e-stop and task go nowhere: no robot acks, none changes state
        res = rogue.estop(timeout=1.0)
        assert res.expected == IDS and res.missing == IDS, res
        res = rogue.send(lambda cid: RobotCommand(cmd_id=cid, action="joystick", joystick=[0.3, 0.0]), IDS,
                         retries=2, timeout=0.4)
        assert res.missing == IDS, res
        for r in IDS:
            tel = console.telemetry_of(r)
            assert tel is not None and tel.state == "IDLE", tel
        # forged pose frames (robot 1 a metre away) never reach the robots' estimators
        before = {r: console.telemetry_of(r).pose for r in IDS}  # type: ignore[union-attr]
        clock = clock_from_env()
        forge = Publisher(guest, keys.poses(secure_fleet.opts.fleet), PoseFrame, sender="localizer.0", clock=clock)
        for i in range(50):
            now = clock.now()
            forge.put(PoseFrame(frame=10_000_000 + i, capture_time=now, period=0.04, processing_time=0.0,
                                poses=[RobotPose(id=1, x=before[1][0] + 1.0, y=before[1][1], theta=0.0)]))
        # telemetry runs at 10 Hz: the next two reports would show a forged pose had one got through
        t_end = time.monotonic() + 0.3
        version = 0
        while time.monotonic() < t_end:
            tel1 = console.telemetry_of(1)
            assert tel1 is not None and abs(tel1.pose[0] - before[1][0]) < 0.01, (tel1, before[1])
            version = console.telemetry.wait_newer(version, 0.1)
        # the console's own commands still work, under the same rules
        t0 = time.monotonic()
        res = console.estop()
        estop_ms = (time.monotonic() - t0) * 1e3
        assert res.ok, res
        assert console.estop(release=True).ok
        report("access", {"rogue_estop_acked": len(IDS) - len(rogue.estop(timeout=0.3).missing),
                          "console_estop_all_acked_ms": estop_ms, "forged_frames": 50})
    finally:
        rogue.close()
        console.close()
        close_session(guest)


def test_sessions_without_valid_credentials_are_refused(secure_fleet: Fleet) -> None:
    with pytest.raises(ConfigError, match="cannot open"):
        open_session(_settings(secure_fleet, None))
    with pytest.raises(ConfigError, match="cannot open"):
        open_session(_settings(secure_fleet, "console", password="guessed"))


def test_secure_flag_and_router_config_are_wired(tmp_path: Path) -> None:
    """``LAB_SECURE=0`` drops the identity (a router without auth refuses sessions offering one);
    the router takes the shipped config only under ``LAB_SECURE=1``."""
    from mechalab.protocol.router import router_settings

    env = {"LAB_ZENOH_USER": "robot", "LAB_ZENOH_PASSWORD": "x"}
    assert BusSettings.from_env({**env, "LAB_SECURE": "1"}).user == "robot"
    assert BusSettings.from_env({**env, "LAB_SECURE": "0"}).user is None
    with pytest.raises(ConfigError, match="LAB_ZENOH_PASSWORD"):
        BusSettings.from_env({"LAB_ZENOH_USER": "robot"})
    assert router_settings({"LAB_SECURE": "1"}).config_file is not None
    assert router_settings({"LAB_SECURE": "0"}).config_file is None
    conf = router_settings({"LAB_SECURE": "1"}).to_config()
    dict_file = Path(conf.get_json("transport/auth/usrpwd/dictionary_file").strip('"'))
    assert dict_file.is_absolute() and dict_file.is_file()
