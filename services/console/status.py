"""``lab status``: who is live on the bus, with their heartbeat figures."""

from __future__ import annotations

import time
from dataclasses import dataclass

from protocol import keys
from protocol.bus import BusSettings, Presence, Subscriber, close_session, open_session
from protocol.clock import LabClock
from protocol.messages import ServiceStats

__all__ = ["ServiceRow", "collect_status"]


@dataclass(frozen=True)
class ServiceRow:
    service: str
    instance: str
    stats: ServiceStats | None  # None: live token but no heartbeat heard in the window


def collect_status(settings: BusSettings, window: float = 2.5) -> list[ServiceRow]:
    """Live services (liveliness) and their latest heartbeat, waiting up to ``window`` seconds for
    every live service to have sent one (heartbeats are 1 Hz)."""
    session = open_session(settings)
    try:
        presence = Presence(session, keys.alive(settings.fleet))
        stats: Subscriber[ServiceStats] = Subscriber(
            session, keys.stats(settings.fleet), ServiceStats, receiver="console.status", clock=LabClock(),
            mode="latest_per_key",
        )
        deadline = time.monotonic() + window
        version = 0

        def heard() -> set[tuple[str, str]]:
            return {(e.body.service, e.body.instance) for e in stats.latest_per_key().values()}

        def live() -> set[tuple[str, str]]:
            return {keys.parse_alive(k) for k in presence.alive()}

        # liveliness history arrives first; then wait for each live service's heartbeat
        while time.monotonic() < deadline:
            alive = live()
            if alive and alive <= heard():
                break
            version = stats.wait_newer(version, min(0.2, max(0.0, deadline - time.monotonic())))
        latest = {(e.body.service, e.body.instance): e.body for e in stats.latest_per_key().values()}
        rows = [ServiceRow(s, i, latest.get((s, i))) for s, i in sorted(live())]
        stats.undeclare()
        presence.undeclare()
        return rows
    finally:
        close_session(session, timeout=1.0)
