"""Bad input.  Hypothesis-made malformed messages (random bytes, msgpack of the wrong shape,
envelopes with a wrong tag, version or body) are published on every key the live services
subscribe to; each one is counted as a rejection by every subscriber it reaches, no service
crashes, and nothing changes state: the robots stay IDLE where they were.  Malformed scenario
files each give a ScenarioError that says what is wrong.  (Malformed CLI arguments:
tests/console/test_cli.py.)"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.codec import seal
from mechalab.protocol.scenario import ScenarioError, load_scenario, parse_scenario
from mechalab.services.console.launcher import Fleet, LaunchOptions
from mechalab.services.console.status import StatusMonitor
from tests.faults.harness import report

IDS = [1, 2, 3]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(), st.text(max_size=12),
                    st.binary(max_size=12))
garbage = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=6),
                                                         st.dictionaries(st.text(max_size=8), inner, max_size=6)),
                       max_leaves=20)
TAGS = ["PoseFrame", "RobotCommand", "GroundTruth", "Telemetry", "Ack", "Event", "ServiceStats", "HeliState",
        "RadioFrame", "Nope"]
envelopes = st.tuples(st.sampled_from(TAGS), st.integers(-1, 3), st.text(max_size=10), st.integers(-1, 2**40),
                      st.integers(-1, 2**40), st.floats(), garbage).map(lambda t: seal(msgpack.packb(list(t))))
# random bytes fail the checksum; sealed garbage and envelopes reach the parser behind it
malformed = st.one_of(st.binary(max_size=400), garbage.map(lambda g: seal(msgpack.packb(g))), envelopes)


class Live:
    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.name = fleet.opts.fleet
        s = BusSettings(mode="client", connect=(f"tcp/127.0.0.1:{fleet.port}",), fleet=self.name)
        self.session = open_session(s)
        self.monitor = StatusMonitor(self.session, self.name, clock_from_env())
        self.keys = [keys.poses(self.name), keys.robot_cmd(self.name, 1), keys.robot_cmd(self.name, "all"),
                     keys.truth(self.name, "rogue"), keys.telemetry(self.name, 2), keys.robot_ack(self.name, 3),
                     keys.events(self.name, "rogue", "0"), keys.stats(self.name, "rogue", "0"),
                     keys.rig_state(self.name, "heli"), keys.rig_cmd(self.name, "heli"),
                     keys.rig_cmd(self.name, "pkm"), keys.radio(self.name, 1, 1)]
        # BLOCK: the rogue's messages are never dropped for congestion on the way (the count below is exact)
        self.pubs = {k: self.session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK)
                     for k in self.keys}
        self.sent = 0

    def counters(self, min_stamp: float = -1.0) -> dict[str, dict[str, int]]:
        return {f"{e.body.service}.{e.body.instance}": dict(e.body.counters)
                for e in self.monitor.stats.latest_per_key().values() if e.stamp > min_stamp}

    def close(self) -> None:
        for p in self.pubs.values():
            p.undeclare()
        close_session(self.session)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    rec = tmp_path_factory.mktemp("recordings")
    fleet = Fleet(LaunchOptions(port=0, robots="1-3", rerun="off", recordings=rec, echo_logs=False,
                                fleet=f"b{os.getpid()}"), out=lambda s: None)
    fleet.start()
    lv = Live(fleet)
    try:
        yield lv
    finally:
        lv.close()
        fleet.stop()


def rejected(c: dict[str, dict[str, int]], who: str, sub: str) -> int:
    return c.get(who, {}).get(f"rx.{sub}.rejected", 0)


# (service instance, subscriber name, how many of the keys above reach it)
WATCHED = [("robot_agent.1", "poses", 1), ("robot_agent.1", "cmd", 1), ("robot_agent.1", "cmd_all", 1),
           ("robot_agent.2", "cmd_all", 1), ("localizer.0", "truth", 1), ("recorder.0", "rec_poses", 1),
           ("recorder.0", "rec_cmds", 2), ("recorder.0", "rec_truth", 1), ("recorder.0", "rec_tel", 1),
           ("recorder.0", "rec_acks", 1), ("recorder.0", "rec_events", 1), ("recorder.0", "rec_stats", 1),
           ("recorder.0", "rec_rigs", 1)]


@pytest.mark.live
@pytest.mark.timeout(300)
def test_malformed_messages_on_every_subscribed_key_are_counted_and_change_nothing(live: Live) -> None:
    assert live.monitor.presence.wait_until(lambda a: all(keys.alive(live.name, "robot_agent", str(i)) in a
                                                          for i in IDS), 20.0)
    t0 = live.monitor.clock.now()
    deadline = time.monotonic() + 10
    before = live.counters(t0)
    version = 0
    while len(before) < 6 and time.monotonic() < deadline:  # a fresh heartbeat of every service
        version = live.monitor.stats.wait_newer(version, 0.5)
        before = live.counters(t0)
    tel0 = {r: live.monitor.tel.latest_per_key()[keys.telemetry(live.name, r)].body for r in IDS}
    assert all(t.state == "IDLE" for t in tel0.values()), tel0

    @settings(max_examples=150, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(payload=malformed)
    def publish(payload: bytes) -> None:
        for p in live.pubs.values():
            p.put(payload)
        live.sent += 1
        if live.sent % 25 == 0:  # paced: the subscribers' queues are never the reason one is missed
            list(live.session.liveliness().get(keys.alive(live.name), timeout=1.0))

    publish()
    n = live.sent
    assert n >= 100

    def caught_up(c: dict[str, dict[str, int]]) -> bool:
        return all(rejected(c, who, sub) - rejected(before, who, sub) >= n * reach for who, sub, reach in WATCHED)

    deadline = time.monotonic() + 15
    after = live.counters()
    while not caught_up(after) and time.monotonic() < deadline:
        version = live.monitor.stats.wait_newer(version, 0.5)
        after = live.counters()
    deltas = {f"{who}:{sub}": rejected(after, who, sub) - rejected(before, who, sub) for who, sub, _ in WATCHED}
    assert deltas == {f"{who}:{sub}": n * reach for who, sub, reach in WATCHED}, n
    assert live.fleet.crashed == {}, live.fleet.crashed
    assert all(c.proc.poll() is None for c in live.fleet.children.values())
    # nothing changed state: every robot still IDLE, where it was
    for r in IDS:
        t1 = live.monitor.tel.latest_per_key()[keys.telemetry(live.name, r)].body
        assert t1.state == "IDLE", t1
        assert abs(t1.pose[0] - tel0[r].pose[0]) < 1e-3 and abs(t1.pose[1] - tel0[r].pose[1]) < 1e-3
    accepted = {who: c.get("cmd.executed", 0) for who, c in after.items() if who.startswith("robot_agent.")}
    assert all(v == before.get(who, {}).get("cmd.executed", 0) for who, v in accepted.items()), accepted
    report("bad_input", {"messages_per_key": n, "keys": len(live.keys), "rejections": deltas})


scenario_values = st.recursive(st.one_of(st.none(), st.booleans(), st.integers(-10, 10), st.floats(-10, 10),
                                         st.text(max_size=8)),
                               lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.sampled_from(
                                                           ["id", "pose", "controller", "gains", "kind", "radius",
                                                            "period", "robots", "reference", "duration", "name",
                                                            "obstacles", "faults", "x"]), inner, max_size=5)),
                               max_leaves=15)


@settings(max_examples=300, deadline=None)
@given(data=st.dictionaries(st.sampled_from(["name", "duration", "robots", "reference", "obstacles", "limits",
                                            "seed", "faults", "arena", "camera", "link", "bogus"]),
                            scenario_values, max_size=8))
def test_malformed_scenarios_raise_a_scenario_error_naming_where(data: dict[str, Any]) -> None:
    try:
        parse_scenario(data)
    except ScenarioError as exc:
        assert str(exc).strip() and "scenario" in str(exc)


def test_malformed_scenario_files_raise_a_scenario_error(tmp_path: Path) -> None:
    cases = {"tabs.yaml": "name:\n\t- x", "list.yaml": "- 1\n- 2", "binary.yaml": "\x00\x01\x02",
             "empty.yaml": "", "deep.yaml": "a: " + "[" * 200 + "]" * 200}
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        with pytest.raises(ScenarioError):
            load_scenario(p)
    with pytest.raises(ScenarioError, match="no such"):
        load_scenario(tmp_path / "missing.yaml")
