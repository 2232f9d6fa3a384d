"""A service's heartbeat, as a test reads it."""

from __future__ import annotations

import time
from typing import Any

from mechalab.protocol import keys
from mechalab.protocol.bus import Subscriber
from mechalab.protocol.clock import Clock
from mechalab.protocol.messages import ServiceStats


def heartbeat(session: Any, fleet: str, service: str, clock: Clock, after: float, timeout: float = 5.0
              ) -> ServiceStats:
    """The first heartbeat of ``service`` stamped after ``after`` (the fleet's lab time: a stamp of
    one of its messages). Heartbeats come every second: ``timeout`` is five of them. A heartbeat
    that fails to encode never comes: this fails."""
    sub: Subscriber[ServiceStats] = Subscriber(session, keys.stats(fleet, service), ServiceStats, receiver="t",
                                               clock=clock, mode="queue")
    try:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            env = sub.get(left)
            if env is not None and env.stamp > after:
                return env.body
        raise AssertionError(f"no heartbeat from {service} within {timeout} s")
    finally:
        sub.undeclare()
