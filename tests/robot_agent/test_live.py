"""The robot agent live over Zenoh: a robot fed by an ideal pose publisher tracks a circle."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, Publisher, Subscriber, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.messages import Ack, GroundTruth, Reference, RobotCommand, ServiceStats, Task, Telemetry
from mechalab.services.robot_agent.references import make_reference
from tests.conftest import Procs, Router

pytestmark = pytest.mark.live


def _bring_up(procs: Procs, router: Router, robots: str, link: str) -> tuple:
    procs.python("-m", "mechalab.services.robot_agent", "--robots", robots, "--link", link, env=router.env())
    procs.python("-m", "tests.helpers.ideal_camera", env=router.env())
    s = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    presence = Presence(s, keys.alive(router.fleet))
    assert presence.wait_until(lambda a: any("/robots/" in k for k in a) and any("ideal_camera" in k for k in a), 60)
    return s, LabClock()


@pytest.mark.parametrize("link", ["rs232", "cc2500"])
def test_one_robot_tracks_a_circle_from_broadcast_poses(procs: Procs, router: Router, link: str) -> None:
    s, clock = _bring_up(procs, router, "1", link)
    try:
        tel = Subscriber(s, keys.telemetry(router.fleet, 1), Telemetry, receiver="t", clock=clock, mode="latest")
        truth = Subscriber(s, keys.truth(router.fleet), GroundTruth, receiver="t", clock=clock, mode="queue")
        acks = Subscriber(s, keys.robot_ack(router.fleet, 1), Ack, receiver="t", clock=clock, mode="queue")
        cmd = Publisher(s, keys.robot_cmd(router.fleet, 1), RobotCommand, sender="console.test", clock=clock)
        params = {"radius": 0.8, "period": 20.0}
        t0 = clock.now() + 0.5
        ack = None
        deadline = time.monotonic() + 10
        while ack is None and time.monotonic() < deadline:  # (re)send until acknowledged
            cmd.put(RobotCommand(cmd_id=1, action="task", task=Task(
                mode="trajectory", controller="vfo", reference=Reference(kind="circle", params=params, t0=t0))))
            ack = acks.get(timeout=0.5)
        assert ack is not None and ack.body.ok and ack.body.robot == 1
        ref = make_reference("circle", params)
        deadline = time.monotonic() + 40
        converged_since = None
        errors: list[float] = []
        while time.monotonic() < deadline:
            env = truth.get(timeout=1.0)
            assert env is not None, "no ground truth"
            body = next(b for b in env.body.bodies if b.robot == 1)
            q = ref.evaluate(np.array([env.body.t - t0]))[0][0]
            e = math.hypot(body.x - q[0], body.y - q[1])
            if e < 0.01:
                converged_since = converged_since or time.monotonic()
                errors.append(e)
                if time.monotonic() - converged_since > 5.0:
                    break
            else:
                converged_since, errors = None, []
        assert converged_since is not None and time.monotonic() - converged_since > 5.0, "did not settle below 1 cm"
        assert float(np.sqrt(np.mean(np.square(errors)))) < 5e-3  # RMS over 5 s, from ground truth
        t = tel.latest()
        assert t is not None and t.body.state == "RUN" and t.body.link.kind == link
        assert t.body.link.rx_rejected == 0 and t.body.pose_age < 0.1
    finally:
        close_session(s)


def test_a_process_hosts_several_robots_each_with_its_own_identity_and_stats(procs: Procs, router: Router) -> None:
    s, clock = _bring_up(procs, router, "1-3", "rs232")
    try:
        presence = Presence(s, keys.alive(router.fleet, "robot_agent"))
        assert presence.wait_until(lambda a: len(a) == 3, 10)
        stats = Subscriber(s, keys.stats(router.fleet), ServiceStats, receiver="t", clock=clock,
                           mode="latest_per_key")
        deadline = time.monotonic() + 15
        host = None
        while time.monotonic() < deadline:
            stats.wait_newer(stats.version, 1.0)
            got = {(e.body.service, e.body.instance): e.body for e in stats.latest_per_key().values()}
            host = got.get(("robots", "1-3"))
            agents_up = {("robot_agent", str(i)) for i in (1, 2, 3)} <= set(got)
            if host and host.uptime_s > 3.0 and "rss_mb_per_robot" in host.info and agents_up:
                break
        assert host is not None
        assert float(host.info["rss_mb_per_robot"]) > 0
        loops = {lp.name: lp for lp in host.loops}
        # the host's own loops, reported as its stats: their nominal rates, achieved never above
        # them (a loaded machine skips slots, so the achieved rate is judged in the fleet benches)
        for name, hz in (("board", 100.0), ("control", 50.0)):
            lp = loops[name]
            assert lp.nominal_hz == hz and 0 < lp.achieved_hz <= hz * 1.02 and lp.ticks > 0, lp
        agent = got[("robot_agent", "2")]
        assert agent.info["link"] == "rs232" and agent.info["device"].startswith("/dev/pts/")
        assert agent.counters["link.rx_frames"] > 0 and agent.counters["link.rx_rejected"] == 0
    finally:
        close_session(s)
