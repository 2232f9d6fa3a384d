"""The console's side of commanding robots: who is live, commands with acks and retries, e-stop.

A command goes *broadcast* (``robot/all/cmd``, every robot on the bus is expected to ack) or
*unicast* (``robot/<id>/cmd`` to each chosen robot).  Acks are matched by ``cmd_id`` (unique per
command: milliseconds since the epoch and 16 random bits, so two consoles never collide).  A robot
that has not acked after ``timeout`` gets the command again, unicast, up to ``retries`` times;
robots execute a ``cmd_id`` once and ack repeats, so a retry never runs a command twice.
E-stop is broadcast every ``interval`` until every live robot has acked it.
"""

from __future__ import annotations

import math
import os
import secrets
import time
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, Publisher, Subscriber, alive_now, close_session, open_session
from mechalab.protocol.clock import clock_from_env
from mechalab.protocol.codec import Envelope
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults import FaultSpec, faults_from_env
from mechalab.protocol.gains import CONTROLLER_GAINS, GAINS, validate_gains, validate_limits
from mechalab.protocol.messages import Ack, Reference, RobotCommand, Task, Telemetry
from mechalab.protocol.node import sync_clock
from mechalab.protocol.references import validate_reference_params

__all__ = ["AckCollector", "Console", "SendResult", "formation_offsets", "new_cmd_id", "send_until_acked"]

SHAPES = ("square", "line", "column", "wedge")


def new_cmd_id() -> int:
    return (time.time_ns() // 1_000_000) << 16 | secrets.randbits(16)


def formation_offsets(shape: str, ids: list[int], spacing: float) -> dict[int, tuple[float, float]]:
    """Offsets (l_x, l_y) of a formation of ``ids`` (sorted), centred on the reference point.

    square: a grid (as square as possible); line: side by side along y; column: one behind the
    other along x; wedge: a V opening backwards, the first robot at the tip.
    """
    if shape not in SHAPES:
        raise ConfigError(f"formation shape {shape!r} unknown; one of {', '.join(SHAPES)}")
    if not 0.2 <= spacing <= 3.0:
        raise ConfigError(f"formation spacing {spacing} m outside [0.2, 3.0]")
    ids = sorted(ids)
    n = len(ids)
    pts: list[tuple[float, float]] = []
    if shape == "square":
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        pts = [((k % cols - (cols - 1) / 2) * spacing, ((rows - 1) / 2 - k // cols) * spacing) for k in range(n)]
    elif shape == "line":
        pts = [(0.0, ((n - 1) / 2 - k) * spacing) for k in range(n)]
    elif shape == "column":
        pts = [(((n - 1) / 2 - k) * spacing, 0.0) for k in range(n)]
    else:  # wedge
        for k in range(n):
            rank, side = (k + 1) // 2, (1 if k % 2 else -1)
            pts.append((-rank * spacing * 0.8, side * rank * spacing * 0.6 if k else 0.0))
        cx = sum(p[0] for p in pts) / n
        pts = [(x - cx, y) for x, y in pts]
    return {rid: (round(x, 4), round(y, 4)) for rid, (x, y) in zip(ids, pts, strict=True)}


@dataclass
class SendResult:
    cmd_id: int
    expected: list[int]
    acks: dict[int, Ack] = field(default_factory=dict)
    latency: dict[int, float] = field(default_factory=dict)  # [s] command -> first ack
    attempts: int = 1

    @property
    def missing(self) -> list[int]:
        return sorted(set(self.expected) - set(self.acks))

    @property
    def refused(self) -> dict[int, str]:
        return {r: a.reason for r, a in self.acks.items() if not a.ok}

    @property
    def ok(self) -> bool:
        return not self.missing and not self.refused and bool(self.expected)


R = TypeVar("R", bound=Hashable)


class AckCollector(Generic[R]):
    """The acks of one command from the responders expected, read off a queue subscriber of acks
    (acks of other commands and repeats are skipped; so are responders not expected, unless
    ``grow``: then a responder that acks a broadcast joins the expected — it heard it, so it is
    live, whatever the liveliness answer that made the roster missed)."""

    def __init__(self, acks: Subscriber[Ack], cmd_id: int, expected: list[R], responder: Callable[[Ack], R | None],
                 on_ack: Callable[[R, Envelope[Ack]], None] | None = None, grow: bool = False) -> None:
        self.acks, self.cmd_id, self.expected = acks, cmd_id, list(expected)
        self.responder, self.on_ack, self.grow = responder, on_ack, grow
        self.got: dict[R, Ack] = {}

    @property
    def missing(self) -> list[R]:
        return [r for r in self.expected if r not in self.got]

    def collect(self, until: float) -> None:
        """Take acks until every expected responder acked or ``until`` (monotonic); growing, also
        the acks already queued then (they name responders the roster may lack)."""
        while self.missing or self.grow:
            left = until - time.monotonic() if self.missing else 0.0
            if self.missing and left <= 0:
                return
            env = self.acks.get(timeout=left)
            if env is None:
                return
            self._take(env)

    def _take(self, env: Envelope[Ack]) -> None:
        a = env.body
        r = self.responder(a) if a.cmd_id == self.cmd_id else None
        if r is not None and self.grow and r not in self.expected:
            self.expected.append(r)
        if r is not None and r in self.expected and r not in self.got:
            self.got[r] = a
            if self.on_ack is not None:
                self.on_ack(r, env)


def send_until_acked(send: Callable[[list[R]], None], acks: AckCollector[R], timeout: float, retries: int) -> int:
    """The console's one command/ack/retry loop (robots, rigs, recorder): ``send`` to every
    expected responder, collect for ``timeout``, then ``send`` to the silent ones again, up to
    ``retries`` times — safe because a responder executes a ``cmd_id`` once and acks repeats.
    Returns the sends made."""
    sends = 1
    send(acks.missing)
    acks.collect(time.monotonic() + timeout)
    for _ in range(retries):
        if not acks.missing:
            break
        sends += 1
        send(acks.missing)
        acks.collect(time.monotonic() + timeout)
    return sends


class Console:
    def __init__(self, settings: BusSettings, sender: str = "console", faults: FaultSpec | None = None) -> None:
        self.settings = settings
        self.fleet = settings.fleet
        self.clock = clock_from_env()
        self.session = open_session(settings)
        if "LAB_EPOCH" not in os.environ:  # a console joining a running fleet takes the fleet's clock
            sync_clock(self.session, self.fleet, self.clock)
        self.sender = f"{sender}.{secrets.token_hex(2)}"
        self.robots = Presence(self.session, keys.alive(self.fleet, "robot_agent"))
        # the console's own receive side takes faults too (ack loss: the retry path, the robots' dedupe)
        self.acks: Subscriber[Ack] = Subscriber(self.session, keys.robot_ack(self.fleet, "*"), Ack,
                                                receiver=self.sender, clock=self.clock, mode="queue", order="all",
                                                faults=faults if faults is not None else faults_from_env())
        self.telemetry: Subscriber[Telemetry] = Subscriber(self.session, keys.telemetry(self.fleet, "*"), Telemetry,
                                                           receiver=self.sender, clock=self.clock,
                                                           mode="latest_per_key")
        self._pubs: dict[Any, Publisher[RobotCommand]] = {}

    # --- who is there ---------------------------------------------------------------------------
    def live_robots(self) -> list[int]:
        """Robots live now: a liveliness query, complete once the router answered (the watched
        tokens are for waiting only: a session does not always see its own tokens go)."""
        found = alive_now(self.session, keys.alive(self.fleet, "robot_agent"), timeout=1.0)
        return sorted(int(i) for _, i in map(keys.parse_alive, found) if i.isdigit())

    def wait_for_robots(self, ids: list[int] | None = None, timeout: float = 3.0) -> list[int]:
        """Robots live now, after waiting up to ``timeout`` for ``ids`` (or, without ids, for every
        robot whose token this console watches) to appear. The liveliness query decides; it is
        asked again until the deadline, since on a loaded machine one answer can miss its 1 s
        timeout — or come back with only some of the tokens — while the tokens are there; what it
        still lacks at the deadline, the tokens this console watches supply (a robot is named not
        live only when neither the query nor the watch has it)."""
        want = set(ids or [])

        def watched() -> set[int]:
            return {int(i) for _, i in map(keys.parse_alive, self.robots.alive()) if i.isdigit()}

        def enough(have: set[int]) -> bool:
            return want <= have if want else bool(have) and watched() <= have

        def tokens_enough(alive: set[str]) -> bool:
            return enough({int(i) for _, i in map(keys.parse_alive, alive) if i.isdigit()})

        deadline = time.monotonic() + timeout
        live = self.live_robots()
        while not enough(set(live)) and (left := deadline - time.monotonic()) > 0:
            seen = self.robots.alive()
            if tokens_enough(seen):  # the tokens say yes, the query said no: ask again on a change or in 0.25 s
                self.robots.wait_until(lambda a, s=seen: a != s, min(left, 0.25))
            else:  # wake as soon as the watched tokens show
                self.robots.wait_until(tokens_enough, left)
            live = self.live_robots()
        if not enough(set(live)):  # the last answer may have missed its timeout: the watched tokens count too
            live = sorted(set(live) | watched())
        return live

    def telemetry_of(self, robot: int, timeout: float = 1.5) -> Telemetry | None:
        key = keys.telemetry(self.fleet, robot)
        deadline = time.monotonic() + timeout
        version = 0
        while True:
            env = self.telemetry.latest_per_key().get(key)
            if env is not None or time.monotonic() >= deadline:
                return env.body if env is not None else None
            version = self.telemetry.wait_newer(version, max(0.0, deadline - time.monotonic()))

    # --- sending ----------------------------------------------------------------------------------
    def publisher_for(self, target: int | str) -> Publisher[RobotCommand]:
        if target not in self._pubs:
            self._pubs[target] = Publisher(self.session, keys.robot_cmd(self.fleet, target),  # type: ignore[arg-type]
                                           RobotCommand, sender=self.sender, clock=self.clock)
        return self._pubs[target]

    def send(self, build: Any, targets: list[int] | None = None, retries: int = 3, timeout: float = 0.6,
             roster: list[int] | None = None) -> SendResult:
        """Send ``build(cmd_id)`` (a RobotCommand) to ``targets`` (None: broadcast to every live
        robot — ``roster`` if the caller already asked who that is) and collect the acks,
        retrying the silent ones (unicast)."""
        cmd_id = new_cmd_id()
        cmd: RobotCommand = build(cmd_id)
        if targets is not None:
            expected = sorted(targets)
        else:
            expected = sorted(roster) if roster is not None else self.wait_for_robots(None, timeout=3.0)
        res = SendResult(cmd_id, expected)
        sent = self.clock.now()
        broadcast = [targets is None]  # the first send only

        def put(robots: list[int]) -> None:
            if broadcast[0]:
                self.publisher_for("all").put(cmd)
                broadcast[0] = False
            else:
                for r in robots:
                    self.publisher_for(r).put(cmd)

        acks = AckCollector(self.acks, cmd_id, expected, lambda a: a.robot,
                            on_ack=lambda r, env: self._latency(res, r, env.stamp, sent), grow=targets is None)
        res.attempts = send_until_acked(put, acks, timeout, retries)
        res.acks, res.expected = acks.got, sorted(acks.expected)
        return res

    def _latency(self, res: SendResult, robot: int, stamp: float, sent_at: float) -> None:
        """Latency is the ack's own stamp less ``sent_at`` (both lab time): when the robot acked,
        not when this console got round to reading it (it may have been asking who is live)."""
        res.latency[robot] = max(0.0, (stamp - sent_at) / self.clock.time_scale)

    def estop(self, timeout: float = 2.0, interval: float = 0.03, release: bool = False) -> SendResult:
        """Broadcast e-stop (or its release) every ``interval`` until every live robot acked."""
        cmd_id = new_cmd_id()
        cmd = RobotCommand(cmd_id=cmd_id, action="release" if release else "estop")
        t0 = time.monotonic()
        sent = self.clock.now()
        self.publisher_for("all").put(cmd)  # first, before anything that can wait
        res = SendResult(cmd_id, self.wait_for_robots(None, timeout=min(timeout, 1.5)))
        acks = AckCollector(self.acks, cmd_id, res.expected, lambda a: a.robot,
                            on_ack=lambda r, env: self._latency(res, r, env.stamp, sent), grow=True)
        while time.monotonic() - t0 < timeout:
            acks.collect(time.monotonic() + interval)
            if not acks.missing:
                # every robot of the roster acked; one more query, since an answer can come back
                # with only some of the tokens (measured: 10 first queries in 70 on fresh sessions)
                late = sorted(set(self.live_robots()) - set(acks.expected))
                if not late:
                    break
                acks.expected.extend(late)
                continue
            res.attempts += 1
            self.publisher_for("all").put(cmd)
        res.acks, res.expected = acks.got, sorted(acks.expected)
        return res

    # --- what to send -------------------------------------------------------------------------------
    def reference(self, kind: str, params: dict[str, float], start_in: float, offset: tuple[float, float] = (0, 0),
                  target: tuple[float, float] | None = None) -> Reference:
        checked = validate_reference_params(kind, params)
        return Reference(kind=kind, params=checked, offset=list(offset), target=list(target) if target else None,
                         t0=self.clock.now() + start_in)

    def check_gains(self, robots: list[int], gains: dict[str, float], limits: dict[str, float]) -> None:
        """Refuse before sending what a robot would refuse: names, ranges, per its controller (a
        built-in's gains; a user's law declares its own params, which its robot checks)."""
        validate_limits(limits)
        for r in robots:
            tel = self.telemetry_of(r, timeout=0.5)
            if tel is not None and tel.controller not in CONTROLLER_GAINS:
                continue  # a user's law: its robot knows what it declares
            if tel is not None:
                validate_gains(tel.controller, gains, f"robot {r} ({tel.controller}) gains")
                continue
            for k, v in gains.items():  # no telemetry yet: what holds for every built-in
                if k not in GAINS:
                    raise ConfigError(f"gains: unknown name {k!r} for robot {r} (no telemetry yet to tell its "
                                      f"controller; the built-ins' gains: {', '.join(GAINS)})")
                spec = GAINS[k]
                if not spec.lo <= v <= spec.hi:
                    raise ConfigError(f"gains: {k}={v} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}")

    def close(self) -> None:
        self.acks.undeclare()
        self.telemetry.undeclare()
        self.robots.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        close_session(self.session, timeout=1.0)


def task_command(cmd_id: int, mode: str, controller: str | None, reference: Reference,
                 offsets: dict[int, tuple[float, float]] | None = None, targets: list[int] | None = None
                 ) -> RobotCommand:
    if controller is not None and controller not in CONTROLLER_GAINS:
        raise ConfigError(f"controller {controller!r} unknown; one of {', '.join(CONTROLLER_GAINS)}")
    return RobotCommand(cmd_id=cmd_id, action="task", targets=list(targets or []),
                        task=Task(mode=mode, controller=controller, reference=reference),  # type: ignore[arg-type]
                        offsets={str(k): list(v) for k, v in offsets.items()} if offsets else None)


def scenario_task(cmd_id: int, sc: Any, t0: float, targets: list[int] | None = None) -> RobotCommand:
    """The task of a scenario as the console broadcasts it: one command, every robot's own
    offset (or set-point target) and controller carried in it.

    Robots of a scenario may run different controllers; the command names none, so each keeps the
    controller it was started with (the scenario's, given to the robots service)."""
    ref = sc.reference
    params = {k: float(v) for k, v in ref.params.items()}
    ids = [r.id for r in sc.robots] if targets is None else targets
    if ref.kind == "setpoint":
        offsets = {r: tuple(ref.targets[r]) for r in ids if r in ref.targets}
        mode = "setpoint"
    else:
        offsets = {r: sc.offset(r) for r in ids}
        mode = "formation" if len(ids) > 1 else "trajectory"
    reference = Reference(kind=ref.kind, params=params, t0=(t0 - sc.start_time) or 1e-9)  # 0 would mean "now"
    return task_command(cmd_id, mode, None, reference, offsets, ids)
