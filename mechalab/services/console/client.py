"""The lab from Python: one typed client for every console action.

``lab`` (the CLI), ``lab demo`` and a user's script all go through :class:`Lab`, so there is one
implementation of building a command, sending it, collecting its acks and retrying the silent
(``commands.send_until_acked``)::

    import mechalab

    with mechalab.connect(router="tcp/127.0.0.1:7447") as lab:
        lab.wait_for(robots=[1, 2, 3])
        lab.task("formation", kind="lemniscate", shape="wedge")
        frame = lab.poses()                    # the latest pose frame
        lab.params({"k1": 2.0, "v_max": 0.3})
        lab.heli.reference(kind="step", elevation=0.1)
        lab.estop()

Every command validates its input before it touches the bus (:class:`ConfigError`, a
``ValueError``, naming the problem) and returns its acks as values; a command that a responder
refuses, or that one does not ack after the retries, raises :class:`LabError` (carrying the acks
that did come, for a caller that wants to show them).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Generic, Literal, TypeVar

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Publisher, Subscriber
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.gains import LIMITS, validate_limits
from mechalab.protocol.messages import (
    Ack,
    HeliCommand,
    HeliReference,
    HeliState,
    Message,
    PkmCommand,
    PkmState,
    PoseFrame,
    RecorderCommand,
    RobotCommand,
    Task,
    Telemetry,
)
from mechalab.protocol.references import validate_reference_params
from mechalab.services.console.commands import (
    AckCollector,
    Console,
    SendResult,
    formation_offsets,
    new_cmd_id,
    scenario_task,
    send_until_acked,
    task_command,
)

__all__ = ["ConfigError", "HeliClient", "Lab", "LabError", "PkmClient", "RigAck", "check_task", "connect",
           "heli_command", "pkm_command", "settings_for"]

TaskMode = Literal["formation", "trajectory", "setpoint", "joystick", "idle"]
Shape = Literal["square", "line", "column", "wedge"]
HeliKind = Literal["setpoint", "step", "ramp", "sine"]
HeliAdapt = Literal["off", "de", "integral", "integral_dist"]
PkmAxis = Literal["circle", "x", "y"]
RIG_TIMEOUT = 0.6  # [s] a rig's (or the recorder's) ack is due within this; then the command again
RIG_RETRIES = 2
S = TypeVar("S", bound=Message)


class LabError(RuntimeError):
    """A command the lab refused or did not acknowledge; ``result`` holds what did come back
    (a :class:`SendResult` for robots, a :class:`RigAck` or None for a rig or the recorder)."""

    def __init__(self, message: str, result: SendResult | RigAck | None = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass(frozen=True)
class RigAck(Generic[S]):
    """A rig's (or the recorder's) answer to one command, and the rig's state just after it."""

    ok: bool
    state: str
    reason: str
    cmd_id: int
    latest: S | None = None  # the rig's state message (None for the recorder, or if none came)


def settings_for(router: str | Sequence[str] | None = None, fleet: str | None = None) -> BusSettings:
    """The bus settings of a client: the environment's (``LAB_ZENOH_*``, ``LAB_FLEET``), in
    client mode, with ``router`` (one endpoint or several) and ``fleet`` if given."""
    s = replace(BusSettings.from_env(), mode="client")
    if router:
        s = replace(s, connect=(router,) if isinstance(router, str) else tuple(router))
    if fleet:
        s = replace(s, fleet=fleet)
    return s


def connect(router: str | Sequence[str] | None = None, fleet: str | None = None, *, sender: str = "client",
            settings: BusSettings | None = None) -> Lab:
    """A client of the fleet behind ``router`` (default ``$LAB_ZENOH_CONNECT`` or
    tcp/127.0.0.1:7447); use it as a context manager so its session is closed on every path."""
    return Lab(settings if settings is not None else settings_for(router, fleet), sender=sender)


class Lab:
    """One session on the fleet's bus: the robots (through :class:`Console`), the two rigs
    (:attr:`heli`, :attr:`pkm`), the recorder, and the localizer's poses."""

    def __init__(self, settings: BusSettings, sender: str = "client", console: Console | None = None) -> None:
        self.console = console if console is not None else Console(settings, sender=sender)
        self.settings = settings
        self.fleet = settings.fleet
        self.session, self.clock, self.sender = self.console.session, self.console.clock, self.console.sender
        self._subs: dict[str, Subscriber[Any]] = {}
        self._pubs: dict[str, Publisher[Any]] = {}
        self.heli = HeliClient(self)
        self.pkm = PkmClient(self)

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        for sub in self._subs.values():
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self._subs.clear()
        self._pubs.clear()
        self.console.close()

    # --- who is there ---------------------------------------------------------------------------
    def robots(self) -> list[int]:
        """The robots live now (their liveliness tokens, as the router answers)."""
        return self.console.live_robots()

    def wait_for(self, robots: Iterable[int] | None = None, timeout: float = 10.0) -> list[int]:
        """Wait until every robot of ``robots`` (without: at least one) is live; the live robots.
        Raises :class:`LabError` at ``timeout``."""
        want = sorted(set(robots)) if robots is not None else None
        live = self.console.wait_for_robots(want, timeout=timeout)
        missing = sorted(set(want or []) - set(live))
        if missing or not live:
            raise LabError(f"robot(s) {', '.join(map(str, missing)) or 'any'} not live on fleet {self.fleet!r} after "
                           f"{timeout:g} s (live: {', '.join(map(str, live)) or 'none'})")
        return live

    def telemetry(self, robot: int, timeout: float = 1.5) -> Telemetry:
        """The robot's latest telemetry (its mode, estimate, link counters); LabError if none came."""
        tel = self.console.telemetry_of(robot, timeout=timeout)
        if tel is None:
            raise LabError(f"no telemetry from robot {robot} within {timeout:g} s")
        return tel

    # --- poses ----------------------------------------------------------------------------------
    def _sub(self, name: str, key: str, kind: type[S], mode: str) -> Subscriber[S]:
        if name not in self._subs:
            self._subs[name] = Subscriber(self.session, key, kind, receiver=self.sender, clock=self.clock,
                                          mode=mode, order="all")  # type: ignore[arg-type]
        return self._subs[name]

    def poses(self, timeout: float = 2.0, robots: Iterable[int] | None = None) -> PoseFrame:
        """The latest pose frame of the localizer — with every robot of ``robots`` in it, if
        given (the first frames after a start can miss some); LabError after ``timeout``."""
        want = set(robots or [])
        sub = self._sub("poses", keys.poses(self.fleet), PoseFrame, "latest")
        env = sub.wait_latest(lambda e: want <= {p.id for p in e.body.poses}, timeout)
        if env is None:
            raise LabError(f"no pose frame{' with robots ' + str(sorted(want)) if want else ''} from the localizer "
                           f"within {timeout:g} s")
        return env.body

    def pose_frames(self, count: int | None = None, timeout: float = 2.0) -> Iterator[PoseFrame]:
        """Every pose frame from now on, in order (``count`` of them, or until the caller stops);
        LabError when none comes for ``timeout``."""
        sub: Subscriber[PoseFrame] = Subscriber(self.session, keys.poses(self.fleet), PoseFrame,
                                                receiver=self.sender, clock=self.clock, mode="queue", order="all")
        try:
            n = 0
            while count is None or n < count:
                env = sub.get(timeout=timeout)
                if env is None:
                    raise LabError(f"no pose frame from the localizer for {timeout:g} s")
                n += 1
                yield env.body
        finally:
            sub.undeclare()

    # --- robots: tasks, parameters, e-stop --------------------------------------------------------
    def _targets(self, robots: Iterable[int] | None) -> tuple[list[int] | None, list[int]]:
        """(unicast targets or None for a broadcast, the roster whose acks are due): chosen robots
        must all be live; without a choice, every live robot (at least one)."""
        if robots is None:
            live = self.console.wait_for_robots(None, timeout=3.0)
            if not live:
                raise LabError(f"no robots live on fleet {self.fleet!r}")
            return None, live
        ids = sorted(set(robots))
        live = self.console.wait_for_robots(ids, timeout=3.0)
        gone = [r for r in ids if r not in live]
        if gone:
            raise LabError(f"robot(s) {', '.join(map(str, gone))} not live "
                           f"(live: {', '.join(map(str, live)) or 'none'})")
        return ids, ids

    def _send(self, what: str, build: Any, robots: Iterable[int] | None, retries: int) -> SendResult:
        targets, ids = self._targets(robots)
        res = self.console.send(lambda cid: build(cid, ids), targets, retries=retries, roster=ids)
        return _checked(res, what)

    def task(self, mode: TaskMode, *, kind: str | None = None, params: Mapping[str, float] | None = None,
             shape: Shape | None = None, spacing: float | None = None,
             offsets: Mapping[int, tuple[float, float]] | tuple[float, float] | None = None,
             targets: Mapping[int, tuple[float, float]] | tuple[float, float] | None = None,
             controller: str | None = None, start_in: float = 1.0, robots: Iterable[int] | None = None,
             retries: int = 3) -> SendResult:
        """A motion task for the robots (all live ones, broadcast, or ``robots``):

        * ``formation``: the common reference ``kind`` (default lemniscate) plus each robot's
          offset, from ``shape``/``spacing`` (default square, 0.7 m) or explicit ``offsets``;
        * ``trajectory``: the reference ``kind`` (default circle), ``offsets`` one (x, y) for all
          or one per robot (default none);
        * ``setpoint``: go to ``targets`` (one (x, y) for a single robot, or one per robot);
        * ``joystick``: follow velocity commands; ``idle``: brake and wait.
        """
        check_task(mode, kind=kind, params=params, shape=shape, spacing=spacing, offsets=offsets, targets=targets,
                   controller=controller, start_in=start_in, retries=retries)
        what = f"{mode} ({kind})" if kind else mode
        ref_params = {k: float(v) for k, v in (params or {}).items()}

        def build(cid: int, ids: list[int]) -> RobotCommand:
            if mode in ("joystick", "idle"):
                return RobotCommand(cmd_id=cid, action="task", targets=ids, task=Task(mode=mode))
            if mode == "setpoint":
                goal = _per_robot(targets, ids, "targets", one_for_one=True)
                return task_command(cid, "setpoint", controller, self.console.reference("setpoint", {}, 0.0), goal,
                                    ids)
            ref = self.console.reference(kind or ("lemniscate" if mode == "formation" else "circle"), ref_params,
                                         start_in)
            if mode == "formation" and offsets is None:
                offs = formation_offsets(shape or "square", ids, 0.7 if spacing is None else spacing)
            elif mode == "formation":
                offs = _per_robot(offsets, ids, "offsets", common_ok=False)
            else:
                offs = _per_robot(offsets if offsets is not None else (0.0, 0.0), ids, "offsets")
            return task_command(cid, mode, controller, ref, offs, ids)

        return self._send(what, build, robots, retries)

    def scenario_task(self, scenario: Any, t0: float, retries: int = 3) -> SendResult:
        """The task of a loaded scenario, its reference starting (s = 0) at lab time ``t0``,
        broadcast to every live robot (each keeps the controller it was started with)."""
        return _checked(self.console.send(lambda cid: scenario_task(cid, scenario, t0), None, retries=retries),
                        f"{scenario.name} ({scenario.reference.kind})")

    def params(self, values: Mapping[str, float] | None = None, *, robots: Iterable[int] | None = None,
               retries: int = 3, **named: float) -> SendResult:
        """Controller gains (a built-in's, or the params a user's law declares) and speed limits,
        by name (``lab.params(k1=2.0, v_max=0.3)`` or a mapping), checked against the ranges and
        against each robot's controller."""
        values = {**(values or {}), **named}
        if not values:
            raise ConfigError("params: nothing to set")
        # the limits are the vehicle's; every other name is a gain of the robot's controller (a
        # built-in's, checked here against the robot's telemetry, or what a user's law declares)
        gains = {k: float(v) for k, v in values.items() if k not in LIMITS}
        limits = {k: float(v) for k, v in values.items() if k in LIMITS}
        validate_limits(limits, "params")
        _check_retries(retries)

        def build(cid: int, ids: list[int]) -> RobotCommand:
            self.console.check_gains(ids, gains, limits)
            return RobotCommand(cmd_id=cid, action="params", targets=ids, gains=gains or None, limits=limits or None)

        return self._send("vehicle parameters", build, robots, retries)

    def reference(self, kind: str, params: Mapping[str, float] | None = None, *, start_in: float = 1.0,
                  robots: Iterable[int] | None = None, retries: int = 3) -> SendResult:
        """A new reference signal for the running trajectory or formation (each robot keeps its offset)."""
        if kind == "setpoint":
            raise ConfigError("kind setpoint: a set-point is a task of its own (task('setpoint')), not a reference "
                              "signal")
        checked = validate_reference_params(kind, {k: float(v) for k, v in (params or {}).items()}, "params")
        _check_start(start_in)
        _check_retries(retries)
        return self._send(f"reference ({kind})", lambda cid, ids: RobotCommand(
            cmd_id=cid, action="params", targets=ids, reference=self.console.reference(kind, checked, start_in)),
            robots, retries)

    def drive(self, robot: int, a: float, b: float, mode: Literal["velocity", "heading"] = "velocity") -> None:
        """One joystick command to a robot in joystick mode: (v [m/s], ω [rad/s]), or with
        ``mode="heading"`` (speed [m/s], heading [rad] in the lab frame). Not acked: the robot
        stops by itself when they stop coming (its 0.5 s deadman)."""
        self.console.publisher_for(robot).put(RobotCommand(cmd_id=new_cmd_id(), action="joystick", targets=[robot],
                                                           joystick=[float(a), float(b)], joystick_mode=mode))

    def estop(self, release: bool = False, timeout: float = 2.0) -> SendResult:
        """E-stop (or its release) broadcast until every live robot acked; LabError otherwise."""
        if not 0 < timeout <= 60:
            raise ConfigError(f"estop: timeout {timeout} s outside (0, 60]")
        return _checked(self.console.estop(timeout=timeout, release=release), "release" if release else "e-stop")

    # --- rigs and recorder ----------------------------------------------------------------------
    def command(self, who: Literal["heli", "pkm", "recorder"], cmd: Message,
                state_type: type[S] | None = None) -> RigAck[S]:
        """Send ``cmd`` to a rig or the recorder until acked (RIG_RETRIES re-sends of RIG_TIMEOUT);
        the ack, and with ``state_type`` the rig's state right after it. LabError if no ack
        comes or the ack refuses."""
        if who == "recorder":
            cmd_key, ack_key, state_key = keys.recorder_cmd(self.fleet), keys.recorder_ack(self.fleet), None
            label = "recorder"
        else:
            cmd_key, ack_key = keys.rig_cmd(self.fleet, who), keys.rig_ack(self.fleet, who)
            state_key, label = keys.rig_state(self.fleet, who), f"{who} rig"
        acks: Subscriber[Ack] = self._sub(f"{who}.ack", ack_key, Ack, "queue")
        states = None if state_type is None or state_key is None else self._sub(f"{who}.state", state_key,
                                                                                 state_type, "latest")
        if cmd_key not in self._pubs:
            self._pubs[cmd_key] = Publisher(self.session, cmd_key, type(cmd), sender=self.sender, clock=self.clock)
        pub = self._pubs[cmd_key]
        cmd_id = cmd.cmd_id  # type: ignore[attr-defined]
        collector = AckCollector(acks, cmd_id, [label], lambda a: label)  # one responder: any ack of the command
        send_until_acked(lambda _: pub.put(cmd), collector, timeout=RIG_TIMEOUT, retries=RIG_RETRIES)
        got = collector.got.get(label)
        if got is None:
            raise LabError(f"no acknowledgement from the {label} (is it running? lab status)")
        latest = None
        if states is not None:  # one state (50 Hz) after the ack
            env = states.latest() or states.wait_latest(lambda e: True, 0.5)
            latest = None if env is None else env.body
        ack: RigAck[S] = RigAck(got.ok, got.state, got.reason, cmd_id, latest)
        if not got.ok:
            raise LabError(f"{label} refused: {got.reason}", ack)
        return ack

    def write_to_file(self, directory: str | None) -> RigAck[Any]:
        """The recorder appends every row it records to lab export's text files in ``directory``
        (on the recorder's machine) from now on; None switches it off."""
        cmd = RecorderCommand(cmd_id=new_cmd_id(), action="text_off" if directory is None else "text_on",
                              directory=directory)
        return self.command("recorder", cmd)

    def status(self, window: float = 2.5) -> Any:
        """One snapshot of the fleet (live services, their heartbeats, the robots, the camera), as
        ``lab status`` prints it."""
        from mechalab.services.console.status import snapshot

        return snapshot(self.session, self.fleet, self.clock, window)


def heli_command(action: Literal["reference", "start", "stop", "adapt", "gust", "reset"], *,
                 kind: HeliKind = "step", elevation: float = 0.0, travel: float = 0.0,
                 amplitude: tuple[float, float] | None = None, period: float | None = None,
                 rate: tuple[float, float] | None = None, method: HeliAdapt = "integral",
                 torque: float = 0.0) -> HeliCommand:
    """The heli rig's command, checked as the rig would check it (its range, its rates and
    accelerations) without touching the bus: ConfigError naming the problem."""
    from mechalab.services.heli.limits import check_reference
    from mechalab.services.heli.reference import Reference

    ref = None
    try:
        if action == "reference":
            for name, value, kinds in (("amplitude", amplitude, ("sine",)), ("period", period, ("sine",)),
                                       ("rate", rate, ("ramp",))):
                if value is not None and kind not in kinds:
                    raise ConfigError(f"{name}: does not apply to kind {kind} (it is for: {', '.join(kinds)})")
            ref = HeliReference(kind=kind, elevation=elevation, travel=travel, amplitude=list(amplitude or (0.0, 0.0)),
                                period=20.0 if period is None else period, rate=list(rate or (0.0, 0.0)))
        cmd = HeliCommand(cmd_id=new_cmd_id(), action=action, reference=ref,
                          adapt=method if action == "adapt" else None, gust=torque if action == "gust" else None)
    except ConfigError:
        raise
    except ValueError as exc:
        raise ConfigError(f"bad heli command: {exc}") from None
    if ref is not None:
        why = check_reference(Reference.of(ref))
        if why is not None:
            raise ConfigError(f"heli reference: {why}")
    return cmd


def pkm_command(action: Literal["serve", "track", "hit", "stop", "home"], *, count: int = 1, interval: float = 2.2,
                spread: float = 0.08, path: bool = False, speed: float = 0.5, radius: float = 0.15,
                axis: PkmAxis = "circle", target: Sequence[float] | None = None, n: float = 4.0,
                velocity: Sequence[float] | None = None, estimator: str | None = None) -> PkmCommand:
    """The pkm rig's command, checked as the rig would check it (the camera's working range, the
    planner's speed, the launcher's counts) without touching the bus: ConfigError naming the problem."""
    from mechalab.services.pkm.estimator import ESTIMATORS
    from mechalab.services.pkm.limits import check_command

    axes = {"circle": 0.0, "x": 1.0, "y": 2.0}
    params: dict[str, float] = {}
    if action == "serve" and path:
        if axis not in axes:
            raise ConfigError(f"pkm serve: axis {axis!r}: one of {', '.join(axes)}")
        params = {"path": 1.0, "speed": float(speed), "radius": float(radius), "axis": axes[axis]}
    elif action == "serve":
        params = {"count": float(count), "interval": float(interval), "spread": float(spread)}
    elif action == "track":
        params = {"n": float(n)}
    if estimator is not None:
        if estimator not in ESTIMATORS:
            raise ConfigError(f"estimator {estimator!r}: one of {', '.join(ESTIMATORS)}")
        params["estimator"] = float(ESTIMATORS.index(estimator))
    try:
        cmd = PkmCommand(cmd_id=new_cmd_id(), action=action, params=params,
                         target=None if target is None else [float(v) for v in target],
                         velocity=None if velocity is None else [float(v) for v in velocity])
    except ValueError as exc:
        raise ConfigError(f"bad pkm command: {exc}") from None
    why = check_command(cmd)
    if why is not None:
        raise ConfigError(f"pkm {action}: {why}")
    return cmd


class HeliClient:
    """The helicopter rig (``lab heli``): every method returns the rig's :class:`RigAck`; the
    arguments are :func:`heli_command`'s."""

    def __init__(self, lab: Lab) -> None:
        self._lab = lab

    def send(self, cmd: HeliCommand) -> RigAck[HeliState]:
        return self._lab.command("heli", cmd, HeliState)

    def reference(self, kind: HeliKind = "step", elevation: float = 0.0, travel: float = 0.0,
                  amplitude: tuple[float, float] | None = None, period: float | None = None,
                  rate: tuple[float, float] | None = None) -> RigAck[HeliState]:
        """A reference for elevation and travel [rad]: ``amplitude`` and ``period`` for a sine,
        ``rate`` [rad/s] for a ramp; checked against the rig's range before sending."""
        return self.send(heli_command("reference", kind=kind, elevation=elevation, travel=travel,
                                      amplitude=amplitude, period=period, rate=rate))

    def start(self) -> RigAck[HeliState]:
        return self.send(heli_command("start"))

    def stop(self) -> RigAck[HeliState]:
        return self.send(heli_command("stop"))

    def reset(self) -> RigAck[HeliState]:
        return self.send(heli_command("reset"))

    def adapt(self, method: HeliAdapt = "integral") -> RigAck[HeliState]:
        """The parameter identification the controller adapts with (off, de, integral, integral_dist)."""
        return self.send(heli_command("adapt", method=method))

    def gust(self, torque: float) -> RigAck[HeliState]:
        """A disturbance torque [N·m] on the travel axis, held until the next gust."""
        return self.send(heli_command("gust", torque=torque))

    def state(self, timeout: float = 1.0) -> HeliState:
        """The rig's latest state (50 Hz); LabError if none comes."""
        return _state(self._lab, "heli", HeliState, timeout)


class PkmClient:
    """The parallel robot rig, Robotenis (``lab pkm``): every method returns the rig's
    :class:`RigAck`; the arguments are :func:`pkm_command`'s."""

    def __init__(self, lab: Lab) -> None:
        self._lab = lab

    def send(self, cmd: PkmCommand) -> RigAck[PkmState]:
        return self._lab.command("pkm", cmd, PkmState)

    def serve(self, count: int = 1, interval: float = 2.2, spread: float = 0.08) -> RigAck[PkmState]:
        """Launch ``count`` balls, ``interval`` [s] apart, apex spread ``spread`` [m]."""
        return self.send(pkm_command("serve", count=count, interval=interval, spread=spread))

    def carry(self, speed: float = 0.5, radius: float = 0.15, axis: PkmAxis = "circle") -> RigAck[PkmState]:
        """Carry the ball on a path (tracking tests): a circle of ``radius`` or a line along x or y."""
        return self.send(pkm_command("serve", path=True, speed=speed, radius=radius, axis=axis))

    def track(self, target: Sequence[float] | None = None, n: float = 4.0,
              estimator: str | None = None) -> RigAck[PkmState]:
        """Visual servoing: hold the ball at ``target`` [m] in the camera frame; the error vanishes
        in ``n`` periods (λ = 1/(nT))."""
        return self.send(pkm_command("track", target=target, n=n, estimator=estimator))

    def hit(self, velocity: Sequence[float] | None = None, estimator: str | None = None) -> RigAck[PkmState]:
        """Hit the ball with ``velocity`` [m/s] relative to it at impact, camera frame."""
        return self.send(pkm_command("hit", velocity=velocity, estimator=estimator))

    def stop(self) -> RigAck[PkmState]:
        return self.send(pkm_command("stop"))

    def home(self) -> RigAck[PkmState]:
        return self.send(pkm_command("home"))

    def state(self, timeout: float = 1.0) -> PkmState:
        """The rig's latest state (50 Hz); LabError if none comes."""
        return _state(self._lab, "pkm", PkmState, timeout)


# --- helpers --------------------------------------------------------------------------------------
def _checked(res: SendResult, what: str) -> SendResult:
    if not res.expected:
        raise LabError(f"{what}: no robot to send to", res)
    if res.missing:
        raise LabError(f"{what}: no ack from robot(s) {', '.join(map(str, res.missing))} after {res.attempts} "
                       "attempt(s)", res)
    if res.refused:
        raise LabError(f"{what}: refused by " + "; ".join(f"robot {r}: {why}" for r, why in res.refused.items()), res)
    return res


def _state(lab: Lab, rig: str, kind: type[S], timeout: float) -> S:
    env = lab._sub(f"{rig}.state", keys.rig_state(lab.fleet, rig), kind, "latest").wait_latest(lambda e: True,
                                                                                                timeout)
    if env is None:
        raise LabError(f"no state from the {rig} rig within {timeout:g} s (is it running? lab status)")
    return env.body


def _per_robot(given: Mapping[int, tuple[float, float]] | tuple[float, float] | None, ids: list[int], what: str,
               common_ok: bool = True, one_for_one: bool = False) -> dict[int, tuple[float, float]]:
    """One (x, y) per robot of ``ids``: from a mapping (every robot must be in it) or one pair for
    all (for one robot only with ``one_for_one``)."""
    if given is None:
        raise ConfigError(f"{what}: none given")
    if not isinstance(given, Mapping):
        if not common_ok:
            raise ConfigError(f"{what}: a formation needs one (x, y) per robot")
        if one_for_one and len(ids) > 1:
            raise ConfigError(f"{what}: one (x, y) is for one robot: give one per robot")
        return {r: (float(given[0]), float(given[1])) for r in ids}
    missing = sorted(set(ids) - set(given))
    if missing:
        raise ConfigError(f"{what}: none for robot(s) {missing}")
    return {r: (float(given[r][0]), float(given[r][1])) for r in ids}


def _check_start(start_in: float) -> None:
    if not 0.0 <= start_in <= 600.0:
        raise ConfigError(f"start_in {start_in} s outside [0, 600]")


def _check_retries(retries: int) -> None:
    if not 0 <= retries <= 20:
        raise ConfigError(f"retries {retries} outside [0, 20]")


def check_task(mode: str, *, kind: str | None = None, params: Mapping[str, float] | None = None,
               shape: str | None = None, spacing: float | None = None, offsets: object = None, targets: object = None,
               controller: str | None = None, start_in: float = 1.0, retries: int = 3,
               names: Mapping[str, str] | None = None) -> None:
    """Everything about a task that can be checked before the bus is touched; a message names an
    argument as the caller took it (``names``: the CLI's ``{"offsets": "--offset", ...}``)."""
    from mechalab.protocol.gains import CONTROLLER_GAINS

    def n(arg: str) -> str:
        return (names or {}).get(arg, arg)

    modes = ("formation", "trajectory", "setpoint", "joystick", "idle")
    if mode not in modes:
        raise ConfigError(f"task mode {mode!r}: one of {', '.join(modes)}")
    _check_start(start_in)
    _check_retries(retries)
    if controller is not None and controller not in CONTROLLER_GAINS:
        raise ConfigError(f"{n('controller')} {controller!r} unknown; one of {', '.join(CONTROLLER_GAINS)}")
    moving = mode in ("formation", "trajectory")
    for name, value, ok in (("kind", kind, moving), ("params", params, moving), ("shape", shape, mode == "formation"),
                            ("spacing", spacing, mode == "formation"), ("offsets", offsets, moving),
                            ("targets", targets, mode == "setpoint"),
                            ("controller", controller, mode in ("formation", "trajectory", "setpoint"))):
        if value is not None and not ok:
            raise ConfigError(f"{n(name)}: does not apply to a {mode} task")
    if mode == "setpoint":
        if controller == "do":
            raise ConfigError(f"{n('controller')} do: Do's method needs a moving reference (u_d > 0), not a "
                              "set-point; use vfo, vfo_apf or vfo_dyn")
        if targets is None:
            raise ConfigError(f"setpoint: give {n('targets')} ((x, y) for one robot, or {{id: (x, y)}})")
    if moving:
        validate_reference_params(kind or ("lemniscate" if mode == "formation" else "circle"),
                                  {k: float(v) for k, v in (params or {}).items()}, n("params"))
    if mode == "formation":
        if offsets is not None and not isinstance(offsets, Mapping):
            raise ConfigError(f"{n('offsets')}: a formation needs one offset per robot, not one for all")
        if offsets is not None and (shape is not None or spacing is not None):
            raise ConfigError(f"{n('shape') if shape is not None else n('spacing')}: does not apply with explicit "
                              f"{n('offsets')} (the offsets are the formation)")
        formation_offsets(shape or "square", [1], 0.7 if spacing is None else spacing)  # shape and spacing
