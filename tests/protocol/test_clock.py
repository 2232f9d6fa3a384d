"""Lab clock and fixed-rate loops: no drift, missed deadlines counted, time scale applied."""

from __future__ import annotations

import itertools
import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mechalab.protocol.clock import CatchUp, LabClock, RateLoop, RateMeter, VirtualClock, clock_from_env
from mechalab.protocol.errors import ConfigError


@pytest.mark.realtime
def test_lab_clock_scales_and_is_monotonic() -> None:
    c1, c4 = LabClock(1.0, epoch=time.time()), LabClock(4.0, epoch=time.time())
    a1, a4 = c1.now(), c4.now()
    time.sleep(0.2)
    d1, d4 = c1.now() - a1, c4.now() - a4
    assert d1 == pytest.approx(0.2, abs=0.05)
    assert d4 == pytest.approx(4 * d1, rel=0.1)
    samples = [c1.now() for _ in range(10_000)]
    assert all(b >= a for a, b in itertools.pairwise(samples))


@pytest.mark.realtime
def test_two_clocks_with_the_same_epoch_agree() -> None:
    epoch = time.time() - 10.0
    a, b = LabClock(2.0, epoch), LabClock(2.0, epoch)
    assert abs(a.now() - b.now()) < 0.01
    assert a.now() == pytest.approx(20.0, abs=0.1)


def test_clock_from_env_errors() -> None:
    assert clock_from_env({"LAB_TIME_SCALE": "2"}).time_scale == 2.0
    with pytest.raises(ConfigError, match="LAB_TIME_SCALE"):
        clock_from_env({"LAB_TIME_SCALE": "fast"})
    with pytest.raises(ConfigError, match="time_scale"):
        clock_from_env({"LAB_TIME_SCALE": "0"})


@pytest.mark.realtime
def test_rate_loop_keeps_its_period_without_drift() -> None:
    stop = threading.Event()
    loop = RateLoop("t", 200.0, LabClock(), stop)
    due_times = []
    t_start = time.monotonic()
    for k, due in loop:
        due_times.append((k, due))
        if k >= 199:
            stop.set()
    elapsed = time.monotonic() - t_start
    ks = [k for k, _ in due_times]
    t0 = due_times[0][1]
    # the schedule is the grid t0 + k*T exactly: no accumulated drift
    assert all(due == pytest.approx(t0 + k / 200.0, abs=1e-6) for k, due in due_times)
    assert elapsed == pytest.approx(199 / 200.0, abs=0.05)
    rep = loop.report()
    assert rep.achieved_hz == pytest.approx(200.0, rel=0.05) or rep.missed > 0
    assert rep.ticks == len(ks)
    assert rep.jitter_ms < 5.0


@pytest.mark.realtime
def test_rate_loop_counts_missed_deadlines_and_realigns() -> None:
    stop = threading.Event()
    loop = RateLoop("t", 100.0, LabClock(), stop)
    seen, slots = [], []
    for k, due in loop:
        seen.append((k, due))
        slots.append(loop.slots)
        if k == 5:
            time.sleep(0.055)  # a body that overruns by ~5 periods
        if len(seen) >= 12:
            stop.set()
    ks = [k for k, _ in seen]
    assert loop.report().missed >= 4
    # the stall is in the report: tick 6 was due 10 ms after tick 5 and began >= 55 ms after it
    assert loop.report().late_max_ms >= 45.0
    assert ks[6] - ks[5] >= 5  # skipped ticks, no burst of catch-up ticks
    # each tick says how many slots it stands for: what a plant or a law's clock must advance by
    assert slots[0] == 1 and slots[1:] == [b - a for a, b in itertools.pairwise(ks)]
    gaps = [b - a for (_, a), (_, b) in itertools.pairwise(seen[6:])]
    assert all(g == pytest.approx(0.01, abs=1e-6) for g in gaps)


@pytest.mark.realtime
def test_rate_loop_on_scaled_time() -> None:
    stop = threading.Event()
    loop = RateLoop("t", 100.0, LabClock(5.0), stop)  # 100 Hz lab time = 500 Hz wall
    t = time.monotonic()
    for k, _ in loop:
        if k >= 99:
            stop.set()
    assert time.monotonic() - t == pytest.approx(0.2, abs=0.05)


@pytest.mark.realtime
def test_rate_loop_stops_promptly() -> None:
    stop = threading.Event()
    loop = RateLoop("slow", 0.5, LabClock(), stop)  # 2 s period
    timer = threading.Timer(0.1, stop.set)
    timer.start()
    t = time.monotonic()
    ticks = list(loop)
    assert time.monotonic() - t < 0.5
    assert len(ticks) == 1


def test_rate_meter_for_event_driven_loops() -> None:
    m = RateMeter("poses", 25.0)
    for i in range(50):
        m.tick(i * 0.04 + (0.002 if i % 2 else 0.0))
    rep = m.report()
    assert rep.achieved_hz == pytest.approx(25.0, rel=0.01)
    assert rep.jitter_ms == pytest.approx(2.0, rel=0.1)


def test_virtual_clock() -> None:
    c = VirtualClock()
    assert c.advance(0.5) == 0.5
    with pytest.raises(ValueError):
        c.advance(-1)


@given(st.lists(st.integers(1, 60), min_size=1, max_size=80), st.integers(2, 12), st.integers(12, 120))
def test_a_rig_catching_up_steps_every_slot_it_owes_unless_written_off(slots: list[int], per_tick: int,
                                                                       give_up: int) -> None:
    """Every slot is stepped, still owed or written off; no tick steps more than ``per_tick``; ticks
    that come on time pay the debt off; nothing is written off while the debt stays in bounds."""
    c = CatchUp(per_tick, give_up)
    steps = [c.owe(s) for s in slots]
    assert sum(steps) + c.debt + c.lost == sum(slots)
    assert all(1 <= n <= per_tick for n in steps) and 0 <= c.debt <= give_up
    owed, lost = 0, 0  # the same bookkeeping, by hand: the debt is only written off past give_up
    for s in slots:
        owed += s
        lost += max(owed - give_up, 0)
        owed = min(owed, give_up) - min(min(owed, give_up), per_tick)
    assert (c.debt, c.lost) == (owed, lost)
    on_time = [c.owe(1) for _ in range(give_up)]  # one slot a tick: the debt shrinks by per_tick - 1
    assert c.debt == 0 and c.lost == lost and sum(on_time) == give_up + owed
