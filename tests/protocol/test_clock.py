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
    """Each reading of one clock is bracketed by readings of the other, so the bounds hold however
    late the test is scheduled: a loaded machine widens the brackets, never breaks them."""
    epoch = time.time()
    c1, c4 = LabClock(1.0, epoch), LabClock(4.0, epoch)
    m0 = time.monotonic()
    x4, a1, y4 = c4.now(), c1.now(), c4.now()
    time.sleep(0.2)
    z4, b1, w4 = c4.now(), c1.now(), c4.now()
    m1 = time.monotonic()
    d1 = b1 - a1
    assert 0.2 <= d1 <= m1 - m0 + 1e-9  # scale 1: the wall time between the two readings
    assert (z4 - y4) / 4.0 - 1e-9 <= d1 <= (w4 - x4) / 4.0 + 1e-9  # scale 4: four times as fast
    samples = [c1.now() for _ in range(10_000)]
    assert all(b >= a for a, b in itertools.pairwise(samples))


@pytest.mark.realtime
def test_two_clocks_with_the_same_epoch_agree() -> None:
    """Each clock anchors the epoch when it is made; its error is at most the wall time its making
    took (a preempted constructor included), so that is the tolerance, measured, not guessed."""
    epoch = time.time() - 10.0
    m0 = time.monotonic()
    a = LabClock(2.0, epoch)
    b = LabClock(2.0, epoch)
    tol = 2.0 * (time.monotonic() - m0) + 1e-6  # [s lab] at scale 2
    x, y, z = a.now(), b.now(), a.now()
    assert x - tol <= y <= z + tol
    w0 = time.time()
    v = a.now()
    w1 = time.time()
    assert 2.0 * (w0 - epoch) - tol <= v <= 2.0 * (w1 - epoch) + tol  # ~20 s: ten wall seconds at 2x


def test_clock_from_env_errors() -> None:
    assert clock_from_env({"LAB_TIME_SCALE": "2"}).time_scale == 2.0
    with pytest.raises(ConfigError, match="LAB_TIME_SCALE"):
        clock_from_env({"LAB_TIME_SCALE": "fast"})
    with pytest.raises(ConfigError, match="time_scale"):
        clock_from_env({"LAB_TIME_SCALE": "0"})


@pytest.mark.realtime
def test_rate_loop_keeps_its_period_without_drift() -> None:
    """The schedule is the grid and no tick starts early. How late a tick starts is the machine's
    (a loaded one makes it late); the loop reports it, and the test checks the report against
    what it saw itself."""
    stop = threading.Event()
    clock = LabClock()
    loop = RateLoop("t", 200.0, clock, stop)
    due_times, nows = [], []
    t_start = time.monotonic()
    for k, due in loop:
        nows.append(clock.now())
        due_times.append((k, due))
        if k >= 199:
            stop.set()
    elapsed = time.monotonic() - t_start
    ks = [k for k, _ in due_times]
    t0 = due_times[0][1]
    # the schedule is the grid t0 + k*T exactly: no accumulated drift
    assert all(due == pytest.approx(t0 + k / 200.0, abs=1e-6) for k, due in due_times)
    assert all(now >= due for now, (_, due) in zip(nows, due_times, strict=True))  # never early
    assert elapsed >= ks[-1] / 200.0  # it waited for its last tick's slot
    rep = loop.report()
    assert rep.ticks == len(ks) and rep.missed == ks[-1] + 1 - len(ks)  # every slot run or counted
    assert all(b > a for a, b in itertools.pairwise(ks))
    # the loop's lateness, read before ours: after the first slot each tick was due in (skips included)
    first_due = [t0] + [t0 + (k + 1) / 200.0 for k in ks[:-1]]
    assert rep.late_max_ms <= max(now - d for now, d in zip(nows, first_due, strict=True)) * 1e3 + 1e-6
    assert rep.jitter_ms < 1e3 / 200.0 / 2.0  # late by less than a period (else skipped): std < T/2


@pytest.mark.realtime
def test_rate_loop_counts_missed_deadlines_and_realigns() -> None:
    stop = threading.Event()
    loop = RateLoop("t", 100.0, LabClock(), stop)
    seen, slots = [], []
    for k, due in loop:
        seen.append((k, due))
        slots.append(loop.slots)
        if len(seen) == 6:  # the sixth tick, whatever slot it is (a loaded machine may skip before it)
            time.sleep(0.055)  # a body that overruns by ~5 periods
        if len(seen) >= 12:
            stop.set()
    ks = [k for k, _ in seen]
    assert loop.report().missed >= 4
    # the stall is in the report: the seventh tick was due 10 ms after the sixth and began >= 55 ms after it
    assert loop.report().late_max_ms >= 45.0
    assert ks[6] - ks[5] >= 5  # skipped ticks, no burst of catch-up ticks
    # each tick says how many slots it stands for: what a plant or a law's clock must advance by
    assert slots[0] == 1 and slots[1:] == [b - a for a, b in itertools.pairwise(ks)]
    # realigned: after the stall the ticks are on the grid they started on, not 55 ms behind it
    # (a loaded machine may skip more slots later; each is still a slot of the grid)
    t0 = seen[0][1]
    assert all(due == pytest.approx(t0 + k * 0.01, abs=1e-6) for k, due in seen)


@pytest.mark.realtime
def test_rate_loop_on_scaled_time() -> None:
    """100 Hz of lab time at scale 5: 100 ticks span 0.99 s of lab time and 0.198 s of wall time.
    A late machine adds to the wall time, but a loop that ignored the scale would need the whole
    0.99 s, so that is the bound: four times what a tick-perfect run takes."""
    stop = threading.Event()
    loop = RateLoop("t", 100.0, LabClock(5.0), stop)  # 100 Hz lab time = 500 Hz wall
    t = time.monotonic()
    ks = []
    for k, _ in loop:
        ks.append(k)
        if k >= 99:
            stop.set()
    elapsed = time.monotonic() - t
    assert ks[-1] / 500.0 <= elapsed < 0.99


@pytest.mark.realtime
def test_rate_loop_stops_promptly() -> None:
    stop = threading.Event()
    loop = RateLoop("slow", 0.5, LabClock(), stop)  # 2 s period
    timer = threading.Timer(0.1, stop.set)
    timer.start()
    t = time.monotonic()
    ticks = list(loop)
    assert time.monotonic() - t < loop.period / 2  # set at 0.1 s: it does not sleep out its 2 s period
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
