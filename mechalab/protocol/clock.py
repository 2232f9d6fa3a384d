"""Lab time and fixed-rate loops.

Lab time is the wall clock scaled by ``time_scale`` and counted from a run epoch shared by every
process of a run (``LAB_EPOCH``, set by the launcher; unix time 0 when unset).  Each process
anchors the epoch once against ``time.time()`` and then advances with ``time.monotonic()``, so lab
time never jumps backwards even if the system clock is stepped.

:class:`RateLoop` keeps a nominal period without drift: tick ``k`` is due at ``t0 + k·T``.  A tick
that starts more than one period late is a missed deadline; the loop skips the ticks it cannot
make and realigns to the grid instead of bursting to catch up (what a control loop wants).

:class:`VirtualClock` is the same interface driven by ``advance()`` for ``lab sim`` and tests.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Protocol

from mechalab.protocol.errors import ConfigError

__all__ = ["CatchUp", "Clock", "LabClock", "LoopReport", "RateLoop", "RateMeter", "VirtualClock", "clock_from_env"]


class Clock(Protocol):
    time_scale: float

    def now(self) -> float: ...


class LabClock:
    """Wall time x ``time_scale`` since ``epoch`` (unix seconds), monotonic."""

    def __init__(self, time_scale: float = 1.0, epoch: float = 0.0) -> None:
        if not (0.0 < time_scale <= 1000.0):
            raise ConfigError(f"time_scale {time_scale} must be in (0, 1000]")
        self.time_scale = float(time_scale)
        self.epoch = float(epoch)
        self._mono0 = time.monotonic()
        self._offset = time.time() - self.epoch  # [s wall] since epoch at _mono0

    def now(self) -> float:
        return (self._offset + (time.monotonic() - self._mono0)) * self.time_scale

    def adopt(self, time_scale: float, epoch: float) -> None:
        """Take another clock's scale and epoch (a console joining a running fleet)."""
        if not (0.0 < time_scale <= 1000.0):
            raise ConfigError(f"time_scale {time_scale} must be in (0, 1000]")
        self.time_scale, self.epoch = float(time_scale), float(epoch)
        self._mono0 = time.monotonic()
        self._offset = time.time() - self.epoch

    def describe(self) -> str:
        """``"<epoch> <time_scale>"``, what heartbeats carry so that others can adopt this clock."""
        return f"{self.epoch!r} {self.time_scale!r}"

    def wall_until(self, t_lab: float) -> float:
        """Wall seconds from now until lab time ``t_lab`` (negative if past)."""
        return (t_lab - self.now()) / self.time_scale

    def sleep_until(self, t_lab: float, stop: threading.Event | None = None) -> bool:
        """Sleep until lab time ``t_lab``; returns False if ``stop`` was set meanwhile."""
        wait = self.wall_until(t_lab)
        if stop is None:
            if wait > 0:
                time.sleep(wait)
            return True
        return not stop.wait(wait) if wait > 0 else not stop.is_set()


class VirtualClock:
    """A clock that only moves when told to (simulation, tests)."""

    def __init__(self, t0: float = 0.0, time_scale: float = 1.0) -> None:
        self.t = float(t0)
        self.time_scale = time_scale

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"cannot advance a clock by {dt} < 0")
        self.t += dt
        return self.t


def clock_from_env(env: dict[str, str] | None = None) -> LabClock:
    """``LAB_TIME_SCALE`` (default 1) and ``LAB_EPOCH`` (default 0)."""
    env = dict(os.environ) if env is None else env
    try:
        scale = float(env.get("LAB_TIME_SCALE", "1"))
    except ValueError:
        raise ConfigError(f"LAB_TIME_SCALE={env['LAB_TIME_SCALE']!r} is not a number") from None
    try:
        epoch = float(env.get("LAB_EPOCH", "0"))
    except ValueError:
        raise ConfigError(f"LAB_EPOCH={env['LAB_EPOCH']!r} is not a number") from None
    return LabClock(scale, epoch)


@dataclass(frozen=True)
class LoopReport:
    name: str
    nominal_hz: float
    achieved_hz: float  # over the recent window
    jitter_ms: float  # std of tick start lateness, lab ms
    missed: int  # deadlines missed since start
    ticks: int
    late_max_ms: float = 0.0  # the latest a tick started after its first due time, over the window


class RateMeter:
    """Achieved rate, jitter and missed deadlines of a loop, from the lab times of its ticks.

    Also used on its own for event-driven loops (e.g. a controller stepped on every pose frame).
    """

    def __init__(self, name: str, nominal_hz: float, window: int = 200) -> None:
        self.name = name
        self.nominal_hz = nominal_hz
        self.missed = 0
        self.ticks = 0
        self._starts: deque[float] = deque(maxlen=window)  # lab time of tick starts
        self._late: deque[float] = deque(maxlen=window)  # lab s late at each tick
        self._lag: deque[float] = deque(maxlen=window)  # lab s late at each tick, slots it skipped included
        self._lock = threading.Lock()

    def tick(self, now: float, late: float = 0.0, missed: int = 0, lag: float | None = None) -> None:
        """``late``: after the slot the tick runs in; ``lag``: after the first slot it was due in
        (``late`` plus the ``missed`` slots skipped): how long the loop did not run."""
        with self._lock:
            self.ticks += 1
            self.missed += missed
            self._starts.append(now)
            self._late.append(late)
            self._lag.append(late if lag is None else lag)

    def report(self) -> LoopReport:
        with self._lock:
            starts = list(self._starts)
            late = list(self._late)
            lag = max(self._lag, default=0.0)
            missed, ticks = self.missed, self.ticks
        achieved = 0.0
        if len(starts) >= 2 and starts[-1] > starts[0]:
            achieved = (len(starts) - 1) / (starts[-1] - starts[0])
        if len(late) >= 2 and any(late):
            jitter = _std(late)
        elif len(starts) >= 3:  # event-driven: jitter of the inter-tick period
            jitter = _std([b - a for a, b in itertools.pairwise(starts)])
        else:
            jitter = 0.0
        return LoopReport(self.name, self.nominal_hz, achieved, jitter * 1e3, missed, ticks, max(lag, 0.0) * 1e3)


def _std(xs: list[float]) -> float:
    mean = sum(xs) / len(xs)
    return (sum((x - mean) ** 2 for x in xs) / (len(xs) - 1)) ** 0.5


class RateLoop:
    """A drift-free fixed-rate loop on a :class:`LabClock`.  A tick that comes more than a period
    late skips the slots it missed (the schedule never bunches up); ``slots`` says how many slots
    the tick stands for, so that a loop that advances a clock or a plant keeps lab time.

    >>> loop = RateLoop("ctl", 100.0, LabClock(), stop)          # doctest: +SKIP
    >>> for k, t in loop: step(t)                                 # doctest: +SKIP
    """

    def __init__(self, name: str, rate_hz: float, clock: LabClock, stop: threading.Event) -> None:
        if not (0.0 < rate_hz <= 1.0e5):
            raise ConfigError(f"loop {name!r}: rate {rate_hz} Hz must be in (0, 1e5]")
        self.name = name
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz  # [s lab]
        self.clock = clock
        self.stop = stop
        self.meter = RateMeter(name, rate_hz)
        self.slots = 1  # the slots the tick just yielded stands for: 1, plus those skipped before it

    def __iter__(self) -> Iterator[tuple[int, float]]:
        """Yield ``(k, t_k)``: tick index and its scheduled lab time, until ``stop`` is set."""
        t0 = self.clock.now()
        k = 0
        while not self.stop.is_set():
            due = t0 + k * self.period
            if not self.clock.sleep_until(due, self.stop):
                return
            now = self.clock.now()
            late = lag = now - due
            skipped = 0
            if late > self.period:
                skipped = int(late // self.period)
                k += skipped
                due = t0 + k * self.period
                late = now - due
            self.meter.tick(now, late, skipped, lag)
            self.slots = skipped + 1
            yield k, due
            k += 1

    def report(self) -> LoopReport:
        return self.meter.report()


class CatchUp:
    """The periods a simulated rig steps on each tick of its :class:`RateLoop` so its clock keeps lab
    time.  Every slot the loop skipped is owed; a tick pays at most ``per_tick`` of the debt (a stall
    is caught up over a few ticks, the cost of one tick bounded so a slow machine cannot spiral), and
    a debt past ``give_up`` periods is written off and counted in ``lost`` (the rig's clock then
    trails lab time by that much, and says so).

    >>> c = CatchUp(per_tick=4, give_up=10)
    >>> [c.owe(s) for s in (1, 7, 1, 1, 1)], c.lost
    ([1, 4, 4, 1, 1], 0)
    """

    def __init__(self, per_tick: int = 10, give_up: int = 100) -> None:
        if not (2 <= per_tick <= give_up):  # one period a tick would never pay a debt off
            raise ConfigError(f"catch-up of {per_tick} periods a tick must be in [2, give_up={give_up}]")
        self.per_tick = per_tick
        self.give_up = give_up
        self.debt = 0  # periods owed, not yet stepped
        self.lost = 0  # periods written off

    def owe(self, slots: int) -> int:
        """Add the ``slots`` a tick stands for; return the periods to step now."""
        self.debt += slots
        if self.debt > self.give_up:
            self.lost += self.debt - self.give_up
            self.debt = self.give_up
        n = min(self.debt, self.per_tick)
        self.debt -= n
        return n
