"""The bus between separate processes through the router on loopback."""

from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, Subscriber, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.messages import Event, ServiceStats
from mechalab.protocol.node import ServiceNode
from tests.conftest import Procs, Router, start_router

pytestmark = [pytest.mark.live, pytest.mark.kernel_free]


def _exchange(procs: Procs, router: Router, kind: str, count: int, period: float, **env: str) -> dict:
    sub = procs.python("-m", "tests.helpers.bus_peer", "sub", kind, str(count), "30", env=router.env(**env),
                       stdout=subprocess.PIPE)
    pub = procs.python("-m", "tests.helpers.bus_peer", "pub", kind, str(count), str(period),
                       env=router.env(**{k: v for k, v in env.items() if k != "LAB_FAULTS"}))
    out, _ = sub.communicate(timeout=60)
    assert pub.wait(timeout=30) == 0
    return json.loads(out.decode().strip().splitlines()[-1])


@pytest.mark.parametrize("kind", ["small", "1k"])
@pytest.mark.parametrize("mode", ["peer", "client"])
def test_pub_sub_between_two_processes(procs: Procs, router: Router, kind: str, mode: str) -> None:
    res = _exchange(procs, router, kind, 300, 0.002, LAB_ZENOH_MODE=mode)
    assert res == {**res, "received": 300, "in_order": True, "intact": True}
    assert res["counters"].get("rx.small.rejected", 0) == 0


@pytest.mark.parametrize("shm", ["0", "1"])
def test_payloads_above_the_shm_threshold_arrive_intact(procs: Procs, router: Router, shm: str) -> None:
    """~10 kB pose frames (254 robots), far above Zenoh's 3 kB SHM threshold, every 2 ms."""
    res = _exchange(procs, router, "big", 400, 0.002, LAB_ZENOH_SHM=shm)
    assert res["received"] == 400 and res["intact"] and res["in_order"]


def test_fault_layer_on_the_receive_side(procs: Procs, router: Router) -> None:
    faults = "seed: 3\nrules: [{key: 'lab/*/test/*', loss: 30%}]"
    res = _exchange(procs, router, "small", 2000, 0.0005, LAB_FAULTS=faults)
    frac = res["received"] / 2000
    assert 0.65 < frac < 0.75, frac
    assert res["faults"]["rx.*.fault.loss.dropped"] == 2000 - res["received"]


def test_liveliness_appears_and_disappears_when_killed(procs: Procs, router: Router) -> None:
    session = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    try:
        presence = Presence(session, keys.alive(router.fleet))
        p = procs.python("-m", "tests.helpers.bus_peer", "token", "probe", env=router.env())
        key = keys.alive(router.fleet, "probe", "0")
        assert presence.wait_until(lambda alive: key in alive, 15.0)
        t = time.monotonic()
        p.send_signal(signal.SIGKILL)
        assert presence.wait_until(lambda alive: key not in alive, 5.0)
        gone_after = time.monotonic() - t
        assert gone_after < 2.5, gone_after  # the socket closes at once; the lease bounds it otherwise
        assert [e[2] for e in presence.events if e[1] == key] == [True, False]
    finally:
        close_session(session)


def _heartbeat(router: Router, service: str, timeout: float = 20.0, loops: bool = False) -> ServiceStats:
    session = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    try:
        sub: Subscriber[ServiceStats] = Subscriber(session, keys.stats(router.fleet, service), ServiceStats,
                                                   receiver="test", clock=LabClock(), mode="latest")
        deadline = time.monotonic() + timeout
        v = 0
        while time.monotonic() < deadline:
            v = sub.wait_newer(v, 1.0)
            env = sub.latest()
            # settled: every loop has run at least twice (a rate needs two ticks; uptime alone was
            # not enough on a slow VM, where building the localizer outlasted 2 s of it); with
            # ``loops``, a loop must exist (a heartbeat can come between going live and the first tick)
            if (env is not None and env.body.uptime_s > 2.0 and (env.body.loops or not loops)
                    and all(lp.ticks >= 2 for lp in env.body.loops)):
                return env.body
        raise AssertionError(f"no heartbeat from {service}")
    finally:
        close_session(session)


def test_heartbeat_reports_memory_and_loops(procs: Procs, router: Router) -> None:
    procs.python("-m", "mechalab.services.localizer", env=router.env())
    stats = _heartbeat(router, "localizer", timeout=60.0, loops=True)  # building it calibrates the camera
    assert stats.service == "localizer" and stats.pid > 0 and stats.rss_mb > 10
    assert stats.loops and stats.loops[0].achieved_hz > 0


def test_router_and_an_idle_service_stay_under_120_mb(procs: Procs, router: Router) -> None:
    """Measured: ~70 MB each; numpy (~20 MB), the pydantic message models (~16 MB), the interpreter
    (~13 MB) and the Zenoh library + session (~16 MB) dominate."""
    procs.python("-m", "tests.helpers.bus_peer", "idle", "skeleton", env=router.env())
    assert _heartbeat(router, "router").rss_mb < 120
    assert _heartbeat(router, "skeleton").rss_mb < 120


def test_close_is_bounded_when_the_router_is_gone(procs: Procs) -> None:
    r = start_router(procs)
    session = open_session(BusSettings(mode="peer", connect=(r.endpoint,), fleet=r.fleet))
    r.proc.send_signal(signal.SIGKILL)
    r.proc.wait()
    t = time.monotonic()
    close_session(session, timeout=3.0)
    assert time.monotonic() - t < 3.5


def test_router_port_in_use_is_a_clear_error(procs: Procs, router: Router) -> None:
    p = procs.python("-m", "mechalab.protocol.router", env={"LAB_ROUTER_LISTEN": router.endpoint},
                     stderr=subprocess.PIPE, stdout=subprocess.DEVNULL)
    _, err = p.communicate(timeout=20)
    assert p.returncode == 2
    assert b"cannot open a Zenoh router session" in err


def _matched(node: ServiceNode, sub: Subscriber[Event], timeout: float) -> bool:
    """Probe events until one arrives. Seeing the node's token is not its publisher knowing of the
    subscriber: a client's declared publisher filters on its own side until the router's
    declaration of a matching subscriber reaches it, and drops what it puts before: a burst put
    right after subscribing lost its first 16-437 of 2000 on an idle machine (5 of 5 trials). The
    same race, with a narrower window, fits the 2779 and 2588 of 3000 this test once counted in two
    suite runs (it counted then; it names what it lost now)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        node.event("debug", "probe")
        if sub.get(0.05) is not None:  # a poll period: the condition is an arrival, not the time
            sub.drain()
            return True
    return False


def test_events_survive_a_stalled_router(router: Router) -> None:
    """A burst of a service's events while the router is stopped 0.3 s: every one arrives (with
    Zenoh's default congestion control, dropping, 180–670 of the 3000 were lost this way)."""
    settings = BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet)
    node = ServiceNode("probe", settings=settings, heartbeat=False)
    session = open_session(settings)
    try:
        sub = Subscriber(session, keys.events(router.fleet), Event, receiver="t", clock=LabClock(), mode="queue",
                         order="all", maxlen=10_000)
        assert Presence(session, keys.alive(router.fleet, "probe")).wait_until(bool, 10.0)
        assert _matched(node, sub, 10.0), "the node's events never reached the subscriber"
        n, got = 3000, set()
        for k in range(n):
            if k == 500:
                router.proc.send_signal(signal.SIGSTOP)
                stopped = time.monotonic()
            if k == 2500:  # the stall lasts 0.3 s at least (the fault, not a wait for anything)
                time.sleep(max(0.0, 0.3 - (time.monotonic() - stopped)))
                router.proc.send_signal(signal.SIGCONT)
                stalled = time.monotonic() - stopped
            node.event("info", f"e{k}")
        deadline = time.monotonic() + 10.0
        while len(got) < n and (left := deadline - time.monotonic()) > 0:
            env = sub.get(left)
            if env is not None and env.body.text.startswith("e"):  # not a late probe of _matched
                got.add(int(env.body.text[1:]))
        # past the lease (1 s) the client drops the router's link with what it queued: a lost
        # router, not a stalled one (a 1.3 s stall lost ~2500 of the 3000) -- said apart here
        assert stalled < settings.lease_ms / 1000, f"the stall ({stalled:.2f} s) outlasted the lease"
        lost = sorted(set(range(n)) - got)
        assert not lost, (f"{n - len(lost)} of {n} events arrived (the router stopped {stalled:.2f} s); "
                          f"lost e{lost[0]}..e{lost[-1]}")
    finally:
        router.proc.send_signal(signal.SIGCONT)
        close_session(session)
        node.close()


def test_a_counter_that_is_not_an_integer_is_left_out_of_the_heartbeat_not_the_heartbeat(
        router: Router, caplog: pytest.LogCaptureFixture) -> None:
    """A service's stats hook that returns a float (the rigs' ``clock.lost_s`` once did) cost the
    service every heartbeat: ``lab status`` and the benches lost it. The node leaves the value out
    and says so, once."""
    import numpy as np

    settings = BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet)
    node = ServiceNode("probe", settings=settings, heartbeat=False)
    try:
        node.add_stats_hook(lambda: {"good": 3, "numpy": np.int64(4), "flag": True, "bad": 0.5})
        with caplog.at_level("WARNING", logger="mechalab.node"):
            first, second = node.stats(), node.stats()
        for st in (first, second):
            assert st.counters["good"] == 3 and st.counters["numpy"] == 4 and st.counters["flag"] == 1
            assert "bad" not in st.counters
        assert sum("'bad' = 0.5 is not an integer" in r.getMessage() for r in caplog.records) == 1
    finally:
        node.close()
