"""What an outside subscriber (a test, a benchmark) sees of a live manipulator swarm, step by step,
and the agents' counters from their heartbeats."""

from __future__ import annotations

import time

from mechalab.protocol.bus import Subscriber
from mechalab.protocol.messages import ManipulatorState, ServiceStats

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


def agent_counters(stats: Subscriber[ServiceStats], agents: list[str], k_end: int, name: str,
                   timeout: float = 10.0) -> dict[str, int]:
    """Counter ``name`` of each agent, from a heartbeat it sent after passing step ``k_end``
    (agents missing after ``timeout`` s of waiting are left out: the caller asserts on the set)."""
    out: dict[str, int] = {}
    deadline = time.monotonic() + timeout
    version = 0
    while len(out) < len(agents) and time.monotonic() < deadline:
        for env in stats.latest_per_key().values():
            c = env.body.counters
            if env.body.instance in agents and c.get("manip.step", 0) >= k_end:
                out[env.body.instance] = int(c.get(name, 0))
        version = stats.wait_newer(version, 0.5)
    return out
