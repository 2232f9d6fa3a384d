"""The machine stalling a service: SIGSTOP/SIGCONT of its process, as a loaded VM does to it."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

from mechalab.protocol.bus import Subscriber
from mechalab.protocol.codec import Envelope


def stall(pid: int, times: int, length_s: float, every_s: float) -> None:
    """Stop ``pid`` for ``length_s``, ``times`` times, one every ``every_s``. The sleeps are the
    fault (how long the machine withholds the CPU), not a wait for anything."""
    for _ in range(times):
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(length_s)
        finally:
            os.kill(pid, signal.SIGCONT)
        time.sleep(every_s - length_s)


def clock_offsets(sub: Subscriber, n: int, t_of: Callable[[Envelope], float], timeout: float) -> list[float]:
    """``n`` samples of (stamp − the sample's own clock): how far a rig's clock is behind the lab's."""
    out: list[float] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and (left := deadline - time.monotonic()) > 0:
        env = sub.get(left)
        if env is not None:
            out.append(env.stamp - t_of(env))
    assert len(out) == n, f"{len(out)} of {n} states in {timeout} s"
    return out


def rig_lag(sub: Subscriber, t_of: Callable[[Envelope], float], n: int = 50, timeout: float = 10.0) -> float:
    """How far a rig's clock is behind the lab's over the next ``n`` states: the least of (stamp −
    the state's own time). A state sent late (a tick held up, the work of a catch-up) only adds to
    it, so the least is the rig's own lag — unchanged by stalls it caught up, up by what it lost."""
    sub.drain()
    return min(clock_offsets(sub, n, t_of, timeout))
