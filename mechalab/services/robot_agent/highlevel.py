"""The high-level controller (the Intel Atom board) of N robots: tasks, state machine, control.

Vectorized over robots — in ``lab sim`` over the whole fleet, live over the robots one process
hosts — but every robot uses only what it receives: its own low-level reports, the pose frames
its own subscription delivered, the commands addressed to it.

States (reported in telemetry, highest priority first):

* ``ESTOP``     latched by an e-stop command until ``release``; commands zero velocity;
* ``WATCHDOG``  the low-level board stopped on its command watchdog (a link problem);
* ``PROXIMITY`` the low-level board's IR safety stop is acting;
* ``STALE``     the camera pose in use is older than 180 ms: zero velocity until poses return;
* ``RUN``       executing a task (trajectory, set-point, formation, joystick);
* ``IDLE``      no task: zero velocity.

Commands are executed once (by ``cmd_id``; a repeated command is acknowledged again, not re-run).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.gains import CONTROLLER_GAINS, GAINS, LIMITS, defaults, validate_gains, validate_limits
from mechalab.protocol.robot_control import (
    Observation,
    Target,
    Torques,
    Velocity,
    Wheels,
    check_command,
    validate_params,
)
from mechalab.services.robot_agent.commands import (
    Command,
    EStop,
    Joystick,
    NewReference,
    Refused,
    Release,
    SetParams,
    StartTask,
)
from mechalab.services.robot_agent.do import DoLaw, DoState
from mechalab.services.robot_agent.estimator import NeighborViews, PoseEstimator
from mechalab.services.robot_agent.firmware import Status
from mechalab.services.robot_agent.params import MTV3, RobotParams
from mechalab.services.robot_agent.references import Reference, make_reference
from mechalab.services.robot_agent.vfo import ControlInput, Scene, Task, VFOLaw, VFOState

__all__ = ["HighLevel", "HighLevelOutput"]

JOYSTICK_DEADMAN = 0.5  # [s] a joystick command holds this long
KINDS = ("vfo", "vfo_apf", "vfo_dyn", "do")
TORQUE_LAWS = ("vfo_dyn", "do")  # command wheel torques: need the dynamic body
STATE_NAMES = np.array(["ESTOP", "WATCHDOG", "PROXIMITY", "STALE", "IDLE", "RUN"])  # by priority


@dataclass
class HighLevelOutput:
    mode: np.ndarray  # (N,) 1 velocity, 2 torque (firmware.Mode values)
    wheels: np.ndarray  # (N, 2)
    state: list[str]  # (N,)


@njit(cache=True)
def _state_codes(estop: np.ndarray, status: np.ndarray, tracking: np.ndarray, idle: np.ndarray, t_cam: np.ndarray,
                 t: float, stale_after: float, out: np.ndarray) -> None:
    """Each robot's state as an index into STATE_NAMES: the first condition that holds, by priority."""
    for i in range(out.size):
        st = status[i]
        if estop[i]:
            out[i] = 0
        elif (st & 1) != 0 and (st & 4) == 0:  # WATCHDOG, and commanded once (not NEVER_COMMANDED)
            out[i] = 1
        elif (st & 2) != 0:  # PROXIMITY
            out[i] = 2
        elif tracking[i] and t - t_cam[i] > stale_after:
            out[i] = 3
        elif idle[i]:
            out[i] = 4
        else:
            out[i] = 5


class HighLevel:
    def __init__(
        self,
        ids: list[int],
        controllers: list[str | Any] | None = None,
        gains: list[dict[str, float]] | None = None,
        limits: dict[str, float] | None = None,
        obstacles: np.ndarray | None = None,
        model: RobotParams = MTV3,
        stale_after: float = 0.18,
        torque: bool = True,
        period: float = 0.02,
    ) -> None:
        """``controllers``: per robot a built-in's name, or a user's law (an instance of a class of
        the controller protocol, ``mechalab/protocol/robot_control.py``), stepped once per ``period`` [s] of
        control and stopped if one step uses more CPU time than that."""
        self.ids = list(ids)
        self.torque_ok = torque  # False: the low level drives kinematic bodies (no torque mode)
        self.n = n = len(ids)
        self.index = {rid: i for i, rid in enumerate(ids)}
        self._id_array = np.asarray(ids, dtype=np.int64)
        self.model = model
        self.obstacles = np.zeros((0, 3)) if obstacles is None else np.atleast_2d(np.asarray(obstacles, float))
        given = list(controllers or ["vfo"] * n)
        # a user's law per robot (None: a built-in), its state, and why it was stopped
        self.law_of: list[Any] = [None if isinstance(c, str) else c for c in given]
        self.law_state: list[Any] = [None] * n
        self.law_faults: list[tuple[int, str]] = []  # (robot id, why) not yet reported: the node drains it
        self.period = period
        self.user = np.array([law is not None for law in self.law_of], dtype=bool)
        self.controller = [c if isinstance(c, str) else type(c).__name__ for c in given]
        for c, law in zip(self.controller, self.law_of, strict=True):
            if law is None and c not in KINDS:
                raise ConfigError(f"controller {c!r} unknown; one of {KINDS}")
            if law is None:
                self._check_plant(c)
        self.gains = {k: np.array([defaults(c).get(k, GAINS[k].default) if law is None else GAINS[k].default
                                   for c, law in zip(self.controller, self.law_of, strict=True)]) for k in GAINS}
        for i, g in enumerate(gains or [{}] * n):
            if self.law_of[i] is None:
                for k, v in validate_gains(self.controller[i], g, f"robot {ids[i]} gains").items():
                    self.gains[k][i] = v
        lim = {k: s.default for k, s in LIMITS.items()}
        lim.update(validate_limits(limits or {}))
        self.limits = {k: np.full(n, v) for k, v in lim.items()}
        self.mode = np.full(n, "idle", dtype="<U10")
        self.estop = np.zeros(n, dtype=bool)
        self.refs: list[Reference | None] = [None] * n
        self.offsets = np.zeros((n, 2))
        self.t0 = np.zeros(n)
        self.joystick = np.zeros((n, 2))
        self.joystick_until = np.full(n, -np.inf)
        self.cmd_id = np.zeros(n, dtype=np.int64)
        self._done: list[dict[int, tuple[bool, str]]] = [{} for _ in range(n)]
        # per robot: commands executed, refused, and repeats answered from memory (never re-run)
        self.cmd_counts = {k: np.zeros(n, dtype=np.int64) for k in ("executed", "refused", "duplicates")}
        self.vfo_state = VFOState.new(n)
        self.do_state = DoState.new(n, model)
        self.laws = {"vfo": VFOLaw(model=model), "vfo_apf": VFOLaw(apf=True, model=model),
                     "vfo_dyn": VFOLaw(apf=True, dynamic=True, model=model), "do": DoLaw(model)}
        self.est = PoseEstimator(n, model, stale_after=stale_after)
        self._t_inv = np.linalg.inv(model.T())
        self.last_states = np.full(n, "IDLE", dtype="<U10")
        self.views = NeighborViews(self.ids)
        self.ll_status = np.full(n, int(Status.NEVER_COMMANDED))
        self.battery = np.full(n, model.battery_full)
        self.ir_min = np.full(n, model.ir_range)
        self.torque = np.zeros((n, 2))
        self.wheel_speed = np.zeros((n, 2))
        # last control outputs, for telemetry
        self.ref = np.zeros((n, 3))
        self.e_pos = np.zeros(n)
        self.e_heading = np.zeros(n)
        self.u = np.zeros((n, 2))
        self.u_raw = np.zeros((n, 2))  # before the limits (Joint Motion Limited scaling or saturation)
        self.inside = np.zeros(n, dtype=bool)  # in some APF area
        self.frozen = np.zeros(n, dtype=bool)
        self.saddle = np.zeros(n, dtype=bool)
        self.kick = np.zeros(n, dtype=bool)  # the e_a = ±π/2 perturbation acted
        self.e_a = np.zeros(n)  # auxiliary orientation error [rad]
        self.joystick_mode = np.full(n, "velocity", dtype="<U8")
        self._uniform: bool | None = None  # see _one_group
        self._tracking: np.ndarray | None = None  # see tracking
        self._idle: np.ndarray | None = None  # see state_codes

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every law once, before any loop runs on time."""
        probe = HighLevel([0])
        probe.on_poses(np.array([0]), 0.0, np.array([0]), np.zeros((1, 3)))
        circle = make_reference("circle", {"radius": 0.5})
        for k, kind in enumerate(KINDS):
            probe.on_command(0, k + 1, StartTask("trajectory", kind, "circle", circle), 0.0)
            probe.step(0.01, 0.02)

    # --- inputs -------------------------------------------------------------------------------
    def on_poses(self, egos: np.ndarray, t_capture: float, ids: np.ndarray, poses: np.ndarray) -> None:
        """Robots ``egos`` (indices) all received the same frame: robot ``ids`` (K,) at ``poses`` (K, 3)."""
        egos = np.asarray(egos)
        row_of = np.full(256, -1)
        row_of[np.asarray(ids, dtype=np.int64)] = np.arange(len(ids))
        rows = row_of[self._id_array[egos]]
        have = rows >= 0
        if have.any():
            self.est.on_camera(egos[have], t_capture, poses[rows[have]])
        self.views.update(egos, t_capture, ids, poses[:, :2])

    def on_lowlevel(self, idx: np.ndarray, t: np.ndarray | float, encoders: np.ndarray, gyro: np.ndarray,
                    speed: np.ndarray, status: np.ndarray, battery: np.ndarray, ir_min: np.ndarray,
                    torque: np.ndarray) -> None:
        """Low-level reports of robots ``idx`` (K,), each field an array over them, measured at ``t``
        (one time, or one per report)."""
        idx = np.asarray(idx)
        self.est.on_odometry(idx, t, encoders, gyro, speed)
        self.ll_status[idx] = status
        self.battery[idx] = battery
        self.ir_min[idx] = ir_min
        self.torque[idx] = torque
        self.wheel_speed[idx] = speed

    # --- commands -----------------------------------------------------------------------------
    def executed(self, i: int, cmd_id: int) -> bool:
        """Robot index ``i`` has run (or refused) command ``cmd_id`` already."""
        return cmd_id in self._done[i]

    def on_command(self, i: int, cmd_id: int, cmd: Command, t: float) -> tuple[bool, str]:
        """Execute ``cmd`` (id ``cmd_id``) for robot index ``i`` once; returns (ok, reason) for the ack."""
        done = self._done[i]
        self._uniform = self._tracking = self._idle = None  # tasks may change: the control groups are found again
        if cmd_id in done:
            ok, reason = done[cmd_id]
            self.cmd_counts["duplicates"][i] += 1
            return ok, (reason + "; " if reason else "") + "duplicate, executed once"
        try:
            reason = self._execute(i, cmd, t)
            ok = True
        except ConfigError as exc:
            ok, reason = False, str(exc)
        done[cmd_id] = (ok, reason)
        self.cmd_counts["executed" if ok else "refused"][i] += 1
        if len(done) > 256:
            done.pop(next(iter(done)))
        if ok:
            self.cmd_id[i] = cmd_id
        return ok, reason

    def _execute(self, i: int, cmd: Command, t: float) -> str:
        rid = self.ids[i]
        if isinstance(cmd, Refused):
            raise ConfigError(cmd.reason)
        if isinstance(cmd, EStop):
            self.estop[i] = True
            return ""
        if isinstance(cmd, Release):
            self.estop[i] = False
            return ""
        if isinstance(cmd, SetParams):
            law = self.law_of[i]
            if cmd.gains and law is not None:  # a user's law: its declared params, a new frozen law
                checked = validate_params(type(law), dict(cmd.gains), f"robot {rid} ({self.controller[i]}) params")
                self.law_of[i] = dataclasses.replace(law, **checked)
            elif cmd.gains:
                for k, v in validate_gains(self.controller[i], dict(cmd.gains), f"robot {rid} gains").items():
                    self.gains[k][i] = v
            if cmd.limits:
                for k, v in validate_limits(dict(cmd.limits), f"robot {rid} limits").items():
                    self.limits[k][i] = v
            if cmd.reference is not None:
                self._set_reference(i, cmd.reference, t)
            return ""
        if self.estop[i]:
            raise ConfigError(f"robot {rid} is e-stopped: release it first")
        if isinstance(cmd, Joystick):
            self.mode[i] = "joystick"
            self.joystick[i] = cmd.value
            self.joystick_mode[i] = cmd.mode
            self.joystick_until[i] = t + JOYSTICK_DEADMAN
            return ""
        if cmd.mode == "idle":
            self.mode[i] = "idle"
            return ""
        if cmd.mode == "joystick":
            self.mode[i] = "joystick"
            self.joystick[i] = 0.0
            return ""
        ctl = cmd.controller or self.controller[i]
        assert cmd.trajectory is not None
        user = self.law_of[i] is not None and cmd.controller is None
        if ctl == "do" and cmd.kind == "setpoint" and not user:
            raise ConfigError("controller 'do' needs a moving reference (Do's method assumes u_d > 0), "
                              "not a set-point")
        if user:  # the law starts afresh with every task
            self.law_state[i] = self._init_law(i)
        elif ctl != self.controller[i] or self.law_of[i] is not None:
            self._switch_controller(i, ctl)
        self.refs[i] = cmd.trajectory
        self.offsets[i] = cmd.offset
        self.t0[i] = cmd.t0 if cmd.t0 != 0 else t  # 0: now (a negative t0 starts a reference mid-way)
        self.mode[i] = cmd.mode
        idx = np.array([i])
        self.vfo_state.reset(idx)
        self.do_state.reset(idx, self.model)
        return ""

    def _set_reference(self, i: int, ref: NewReference, t: float) -> None:
        """New reference signal for the running trajectory/formation task; the robot keeps its
        formation offset and controller (the original's "Set Reference Signal Parameters")."""
        rid = self.ids[i]
        if self.mode[i] not in ("trajectory", "formation"):
            raise ConfigError(f"robot {rid} runs no trajectory or formation task (mode {self.mode[i]}): "
                              "send a task instead")
        if ref.kind == "setpoint":
            raise ConfigError("a set-point is a task of its own: use 'lab task setpoint'")
        self.refs[i] = ref.trajectory
        self.t0[i] = ref.t0 if ref.t0 != 0 else t  # 0: now (a negative t0 starts a reference mid-way)

    def _one_group(self) -> bool:
        """Every robot runs the same controller on the same reference (equal: frozen dataclasses)
        from the same start (the usual formation): one call for all.  Cached until the next command."""
        if self._uniform is None:
            self._uniform = (len(set(self.controller)) == 1 and not self.user.any()
                             and all(r == self.refs[0] for r in self.refs) and bool(np.all(self.t0 == self.t0[0])))
        return self._uniform

    def _check_plant(self, ctl: str) -> None:
        if not self.torque_ok and ctl in TORQUE_LAWS:
            raise ConfigError(f"controller {ctl!r} commands wheel torques; these robots are kinematic bodies "
                              f"(plant: kinematic) — use {' or '.join(k for k in KINDS if k not in TORQUE_LAWS)}")

    def _init_law(self, i: int) -> Any:
        """A user's law's state at the start of a task; its ``init`` raising refuses the task."""
        law = self.law_of[i]
        try:
            return law.init(self.model)
        except Exception as exc:  # the user's code: whatever it raises is the reason
            raise ConfigError(f"{self.controller[i]}.init raised {type(exc).__name__}: {exc}") from None

    def _switch_controller(self, i: int, ctl: str) -> None:
        if ctl not in KINDS:
            raise ConfigError(f"controller {ctl!r} unknown; one of {KINDS}")
        self._check_plant(ctl)
        self.controller[i] = ctl
        self.law_of[i] = None  # a built-in from now on
        self.user[i] = False
        self._uniform = None
        for k, v in defaults(ctl).items():
            if k in CONTROLLER_GAINS[ctl]:
                self.gains[k][i] = v

    # --- state --------------------------------------------------------------------------------
    def states(self, t: float) -> list[str]:
        return self.state_array(t).tolist()

    def tracking(self) -> np.ndarray:
        """(N,) robots whose task follows a reference (cached until the next command)."""
        if self._tracking is None:
            self._tracking = (self.mode == "trajectory") | (self.mode == "setpoint") | (self.mode == "formation")
        return self._tracking

    def state_codes(self, t: float) -> np.ndarray:
        """(N,) index into ``STATE_NAMES`` of each robot's state (the highest-priority condition)."""
        if self._idle is None:
            self._idle = self.mode == "idle"
        code = np.empty(self.n, dtype=np.int64)
        _state_codes(self.estop, self.ll_status, self.tracking(), self._idle, self.est.t_cam, float(t),
                     self.est.stale_after, code)
        return code

    def state_array(self, t: float) -> np.ndarray:
        return STATE_NAMES[self.state_codes(t)]

    # --- control ------------------------------------------------------------------------------
    def _joystick_controls(self, i: int, pose: np.ndarray) -> np.ndarray:
        """(u_v, u_ω) of a joystick command: Option 1 ("velocity") is (v, ω) as sent; Option 2
        ("heading") is (speed, heading in the lab frame) held by the robot on its own estimate —
        u_ω = k_θ·(heading − θ) with its orientation gain, u_v = speed·max(cos(heading − θ), 0), so
        it turns first and drives as it lines up."""
        a, b = self.joystick[i]
        if self.joystick_mode[i] != "heading":
            return np.array([a, b])
        err = float(np.angle(np.exp(1j * (b - pose[2]))))
        return np.array([a * max(np.cos(err), 0.0), self.gains["ka"][i] * err])

    def step(self, t: float, dt: float) -> HighLevelOutput:
        n = self.n
        pose = self.est.pose(t)
        vel = self.est.vel
        codes = self.state_codes(t)
        states = STATE_NAMES[codes]
        mode = np.full(n, 1, dtype=np.int64)  # velocity
        wheels = np.zeros((n, 2))
        running = codes == 5
        tracking = running & self.tracking()
        users = tracking & self.user if self.user.any() else None
        active = tracking & ~self.user if users is not None else tracking
        others, others_vel, mask = self.views.scene_arrays(t)
        groups: dict[tuple[str, Reference | None, float], list[int]] = {}
        if active.all() and self._one_group():
            groups[(self.controller[0], self.refs[0], float(self.t0[0]))] = list(range(n))
        else:
            for i in np.flatnonzero(active):  # one vectorized call per (controller, reference, start time)
                groups.setdefault((self.controller[i], self.refs[i], float(self.t0[i])), []).append(int(i))
        for (kind, ref, t0), members in groups.items():
            assert ref is not None
            whole = len(members) == n  # the usual case in a formation: no subsets to gather
            idx: np.ndarray | slice = slice(None) if whole else np.array(members)
            task = Task(ref, self.offsets[idx], t0)
            inp = ControlInput(t, pose[idx], vel[idx])
            scene = Scene(others[idx], others_vel[idx], mask[idx], self.obstacles)
            gains = self.gains if whole else {k: v[idx] for k, v in self.gains.items()}
            limits = self.limits if whole else {k: v[idx] for k, v in self.limits.items()}
            if kind == "do":
                st_do = self.do_state if whole else self.do_state.take(idx)  # type: ignore[arg-type]
                out = self.laws[kind].step(inp, task, scene, dt, gains, limits, st_do)
                if not whole:
                    self.do_state.put(idx, st_do)  # type: ignore[arg-type]
            else:
                st_vfo = self.vfo_state if whole else self.vfo_state.take(idx)  # type: ignore[arg-type]
                out = self.laws[kind].step(inp, task, scene, dt, gains, limits, st_vfo)
                if not whole:
                    self.vfo_state.put(idx, st_vfo)  # type: ignore[arg-type]
            mode[idx] = 2 if out.mode == "torque" else 1
            wheels[idx] = out.wheels
            self.ref[idx] = out.ref
            self.e_pos[idx] = out.e_pos
            self.e_heading[idx] = out.e_heading
            self.u[idx] = out.u
            self.u_raw[idx] = out.u if out.u_raw is None else out.u_raw
            self.inside[idx] = out.inside
            self.frozen[idx] = out.frozen
            self.saddle[idx] = out.saddle
            self.kick[idx] = False if out.kick is None else out.kick
            self.e_a[idx] = 0.0 if out.e_a is None else out.e_a
        if users is not None:
            for i in np.flatnonzero(users):
                m, w = self._step_law(int(i), t, dt, pose[i], vel[i], others[i][mask[i]], others_vel[i][mask[i]])
                mode[i], wheels[i] = m, w
            active = active | users
        for i in np.flatnonzero(~active) if not active.all() else ():
            u = np.zeros(2)
            if running[i] and self.mode[i] == "joystick" and t <= self.joystick_until[i]:
                u = self._joystick_controls(i, pose[i])
            self.u_raw[i] = u
            u = np.clip(u, [-self.limits["v_max"][i], -self.limits["w_max"][i]],
                        [self.limits["v_max"][i], self.limits["w_max"][i]])
            self.u[i] = u
            self.inside[i] = self.frozen[i] = self.saddle[i] = self.kick[i] = False
            self.e_a[i] = 0.0
            wheels[i] = self._t_inv @ u
            self.ref[i] = pose[i]
            self.e_pos[i] = 0.0
            self.e_heading[i] = 0.0
        self.last_states = states
        return HighLevelOutput(mode, wheels, states.tolist())

    # --- a user's law ------------------------------------------------------------------------------
    def _target(self, i: int, t: float) -> Target:
        ref = self.refs[i]
        assert ref is not None
        s = t - float(self.t0[i])
        p, dp, ddp, _ = ref.evaluate(np.array([s]))
        off = self.offsets[i]
        speed = math.hypot(dp[0, 0], dp[0, 1])
        return Target(str(self.mode[i]), (float(p[0, 0] + off[0]), float(p[0, 1] + off[1])),
                      (float(dp[0, 0]), float(dp[0, 1])), (float(ddp[0, 0]), float(ddp[0, 1])),
                      math.atan2(dp[0, 1], dp[0, 0]) if speed > 1e-9 else None, s, ref,
                      (float(off[0]), float(off[1])), float(self.t0[i]))

    def _step_law(self, i: int, t: float, dt: float, pose: np.ndarray, vel: np.ndarray, nb: np.ndarray,
                  nb_vel: np.ndarray) -> tuple[int, np.ndarray]:
        """One period of robot ``i``'s own law, guarded: (firmware mode, wheel set-points or torques)."""
        law, name = self.law_of[i], self.controller[i]
        target = self._target(i, t)
        obs = Observation(self.ids[i], t, (float(pose[0]), float(pose[1]), float(pose[2])),
                          (float(vel[0]), float(vel[1])), float(t - self.est.t_cam[i]), nb.copy(), nb_vel.copy(),
                          self.obstacles, float(self.ir_min[i]))
        why = cmd = None
        c0 = time.thread_time()
        try:
            state, cmd = law.step(self.law_state[i], obs, target, dt)
        except Exception as exc:  # the user's code: whatever it raises stops its robot, not the process
            why = f"{name}.step raised {type(exc).__name__}: {exc}"
        used = time.thread_time() - c0
        why = why or check_command(cmd)
        if why is None and used > self.period:
            why = f"{name}.step used {used * 1e3:.1f} ms of CPU, more than its {self.period * 1e3:.0f} ms period"
        if why is None and isinstance(cmd, Torques) and not self.torque_ok:
            why = f"{name} commands wheel torques; these robots are kinematic bodies (plant: kinematic)"
        if why is not None:
            self._stop_law(i, why, pose)
            return 1, np.zeros(2)
        self.law_state[i] = state
        self.ref[i] = (*target.point, pose[2] if target.heading is None else target.heading)
        self.e_pos[i] = math.hypot(target.point[0] - pose[0], target.point[1] - pose[1])
        self.e_heading[i] = 0.0 if target.heading is None else float(np.angle(np.exp(1j * (target.heading - pose[2]))))
        self.inside[i] = self.frozen[i] = self.saddle[i] = self.kick[i] = False
        self.e_a[i] = 0.0
        if isinstance(cmd, Torques):
            self.u[i] = self.u_raw[i] = vel
            return 2, np.array([cmd.left, cmd.right])
        u = np.array(cmd) if isinstance(cmd, Velocity) else self.model.T() @ np.array([cmd.left, cmd.right])
        assert isinstance(cmd, Velocity | Wheels)
        self.u_raw[i] = u
        lim = np.array([self.limits["v_max"][i], self.limits["w_max"][i]])
        if self.limits["joint"][i] >= 0.5:  # Joint Motion Limited: one scale keeps the curvature
            u = u / max(1.0, float(np.max(np.abs(u) / np.maximum(lim, 1e-9))))
        else:
            u = np.clip(u, -lim, lim)
        self.u[i] = u
        return 1, self._t_inv @ u

    def _stop_law(self, i: int, why: str, pose: np.ndarray) -> None:
        """The robot's law misbehaved: the robot idles (zero command) until its next task; why goes to
        ``law_faults`` (the node reports it as an event, ``lab sim`` in its metrics)."""
        self.mode[i] = "idle"
        self._tracking = self._idle = None
        self.law_faults.append((self.ids[i], why))
        self.u[i] = self.u_raw[i] = 0.0
        self.ref[i] = pose
        self.e_pos[i] = self.e_heading[i] = 0.0
