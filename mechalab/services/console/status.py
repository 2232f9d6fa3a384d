"""``lab status``: who is live on the bus, with their heartbeats, and how every robot is doing."""

from __future__ import annotations

import os
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, Subscriber, close_session, open_session
from mechalab.protocol.clock import LabClock, clock_from_env
from mechalab.protocol.messages import PoseFrame, ServiceStats, Telemetry
from mechalab.protocol.node import sync_clock

__all__ = ["FleetStatus", "ServiceRow", "StatusMonitor", "collect_status"]

RATE_WINDOW = 2.0  # [s] of pose frames the rate is measured over


@dataclass(frozen=True)
class ServiceRow:
    service: str
    instance: str
    stats: ServiceStats | None  # None: live token but no heartbeat heard yet


@dataclass
class FleetStatus:
    services: list[ServiceRow] = field(default_factory=list)
    robots: dict[int, Telemetry] = field(default_factory=dict)  # latest telemetry per robot
    robots_live: set[int] = field(default_factory=set)
    frame: PoseFrame | None = None  # the localizer's latest broadcast
    frame_age: float | None = None  # [s]
    pose_rate: float | None = None  # [Hz] frames per second over the last RATE_WINDOW


class StatusMonitor:
    """Subscriptions that keep the fleet's status current; ``snapshot()`` reads it."""

    def __init__(self, session: object, fleet: str, clock: LabClock) -> None:
        self.clock = clock
        self.presence = Presence(session, keys.alive(fleet))
        self.stats: Subscriber[ServiceStats] = Subscriber(session, keys.stats(fleet), ServiceStats,
                                                          receiver="console", clock=clock, mode="latest_per_key")
        self.tel: Subscriber[Telemetry] = Subscriber(session, keys.telemetry(fleet, "*"), Telemetry,
                                                     receiver="console", clock=clock, mode="latest_per_key")
        self.frames: Subscriber[PoseFrame] = Subscriber(session, keys.poses(fleet), PoseFrame, receiver="console",
                                                        clock=clock, mode="queue", maxlen=1000)
        self._recent: deque[float] = deque(maxlen=512)
        self._last: PoseFrame | None = None

    def live(self) -> set[tuple[str, str]]:
        return {keys.parse_alive(k) for k in self.presence.alive()}

    def wait_heartbeats(self, timeout: float) -> None:
        """Until every live service has sent a heartbeat (they are 1 Hz), at most ``timeout`` s."""
        t_start = time.monotonic()
        deadline = t_start + timeout
        version = 0
        while time.monotonic() < deadline:
            alive = self.live()
            heard = {(e.body.service, e.body.instance) for e in self.stats.latest_per_key().values()}
            if alive and alive <= heard:
                return
            version = self.stats.wait_newer(version, min(0.2, max(0.0, deadline - time.monotonic())))

    def snapshot(self) -> FleetStatus:
        live = self.live()
        out = FleetStatus()
        latest = {(e.body.service, e.body.instance): e.body for e in self.stats.latest_per_key().values()}
        out.services = [ServiceRow(s, i, latest.get((s, i))) for s, i in sorted(live)]
        out.robots_live = {int(i) for s, i in live if s == "robot_agent" and i.isdigit()}
        out.robots = {e.body.robot: e.body for e in self.tel.latest_per_key().values()}
        for env in self.frames.drain():
            self._recent.append(env.body.capture_time)
            self._last = env.body
        if self._last is not None:
            now = self.clock.now()
            out.frame = self._last
            out.frame_age = now - self._last.capture_time
            recent = [t for t in self._recent if t >= now - RATE_WINDOW]
            span = recent[-1] - recent[0] if len(recent) > 1 else 0.0
            out.pose_rate = (len(recent) - 1) / span if span > 0 else None
        return out

    def close(self) -> None:
        for s in (self.stats, self.tel, self.frames):
            s.undeclare()
        self.presence.undeclare()


def collect_status(settings: BusSettings, window: float = 2.5) -> FleetStatus:
    """One snapshot (:func:`snapshot`) on a session of its own."""
    session = open_session(settings)
    try:
        clock = clock_from_env()
        if "LAB_EPOCH" not in os.environ:
            sync_clock(session, settings.fleet, clock)
        return snapshot(session, settings.fleet, clock, window)
    finally:
        close_session(session, timeout=1.0)


def snapshot(session: Any, fleet: str, clock: LabClock, window: float = 2.5) -> FleetStatus:
    """Live services (liveliness) and their latest heartbeat, waiting up to ``window`` seconds for
    every live service to have sent one; robots' telemetry and the camera meanwhile."""
    mon = StatusMonitor(session, fleet, clock)
    try:
        t0 = time.monotonic()
        mon.wait_heartbeats(window)
        # a rate needs frames: give the camera (25 Hz) a moment if the heartbeats came quickly
        if mon.live() and time.monotonic() - t0 < 0.5:
            mon.frames.wait_newer(0, 0.5)
            time.sleep(max(0.0, 0.5 - (time.monotonic() - t0)))  # measure the rate over a fixed window
        return mon.snapshot()
    finally:
        mon.close()
