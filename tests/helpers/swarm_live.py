"""What a test's own subscriber sees of a live manipulator swarm, step by step."""

from __future__ import annotations

import time

from protocol.bus import Subscriber
from protocol.messages import ManipulatorState

States = dict[int, dict[int, ManipulatorState]]  # robot -> swarm step -> its state


def common_step(seen: States) -> int:
    """The newest step at which every member's state is here (0 if none)."""
    return max(set.intersection(*(set(s) for s in seen.values())), default=0)


def states_until(sub: Subscriber[ManipulatorState], robots: list[int], dt: float, swarm_t: float,
                 timeout: float) -> tuple[States, int, float]:
    """Collect until one step at or after ``swarm_t`` holds every member's state (a copy this
    subscriber missed, as publishers drop under congestion, is made up by later steps: the
    agents run on to the scenario's end). Returns (states, that step, wall seconds)."""
    seen: States = {r: {} for r in robots}
    t0 = time.monotonic()
    version = 0
    k_end = 0
    while time.monotonic() - t0 < timeout:
        for env in sub.drain():
            seen[env.body.robot][round(env.body.t / dt)] = env.body
        k_end = common_step(seen)
        if k_end * dt >= swarm_t:
            break
        version = sub.wait_newer(version, 0.5)
    return seen, k_end, time.monotonic() - t0
