"""The low-level controller (TMS320F28335 firmware) of N robots at 1 kHz, and their bodies.

Per 1 ms substep and robot: encoder counts -> wheel speeds (difference over a 10 ms window),
command watchdog, IR proximity stop, wheel-velocity PI (or torque pass-through) -> current command
-> driver -> RK4 step of the plant -> battery.  :func:`board_substeps` runs any number of substeps
for the whole fleet in one compiled loop; :class:`Firmware` holds its state and accepts commands.

* **Watchdog**: a command counts only if its frame was valid and its 16-bit sequence number
  advances (modulo 2¹⁶, by less than 2¹⁵).  No such command for ``watchdog`` seconds -> brake and
  report WATCHDOG until a fresh command arrives.
* **Proximity**: an IR reading below ``ir_stop`` in the half-plane the robot is commanded to move
  towards removes the linear part of a velocity command (rotation stays allowed) or brakes a
  torque command, and reports PROXIMITY — a safety layer independent of the high-level controller.
* **Kinematic bodies** (a scenario's ``plant: kinematic``, the seed's "simulation results for
  kinematic model"): the wheels turn at exactly the commanded speeds — no motor, no inertia, no
  friction — and the body moves as the unicycle ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, integrated
  exactly over each substep (constant v, ω: an arc).  Braking (watchdog, mode BRAKE) stops the
  wheels at once; a kinematic body has no torque input, so TORQUE commands brake it too.  The
  encoders, gyro, watchdog and IR stop work as on the dynamic body.

Parameters are per robot (``P`` is (N, NP), see ``dynamics.pack``): robots of one fleet may
carry different payloads.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag
from typing import NamedTuple

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.dynamics import P_B, P_IEL, P_KT, P_R, PHL, WL, WR, pack, rk4_step, unicycle_step
from mechalab.services.robot_agent.motor import battery_voltage, brake_current, driver_current
from mechalab.services.robot_agent.params import RobotParams

__all__ = ["Boards", "Firmware", "FirmwareParams", "Mode", "Status", "board_substeps"]


class Mode(IntEnum):
    BRAKE = 0  # windings shorted
    VELOCITY = 1  # a, b = wheel speed set-points [rad/s] left, right
    TORQUE = 2  # a, b = wheel torques [N·m] left, right


class Status(IntFlag):
    OK = 0
    WATCHDOG = 1
    PROXIMITY = 2
    NEVER_COMMANDED = 4


@dataclass(frozen=True)
class FirmwareParams:
    dt: float = 1e-3  # [s] loop period
    kp: float = 0.04  # [N·m·s/rad] wheel-velocity PI, proportional
    ki: float = 0.60  # [N·m/rad] integral
    watchdog: float = 0.200  # [s]
    speed_window: int = 10  # [samples] encoder differencing window


class Boards(NamedTuple):
    """The boards' state, written in place by the compiled loop (one row per robot)."""

    mode: np.ndarray  # (N,) Mode
    setpoint: np.ndarray  # (N, 2) the accepted command's a, b
    t_valid: np.ndarray  # (N,) [s] when it was accepted (-inf: never)
    integ: np.ndarray  # (N, 2) the PI's integrators
    hist: np.ndarray  # (window+1, N, 2) ring of encoder counts
    kk: np.ndarray  # (1,) the ring's write index
    speed: np.ndarray  # (N, 2) [rad/s] the estimated wheel speeds
    status: np.ndarray  # (N,) Status
    ir: np.ndarray  # (N, K) [m] the IR readings the proximity stop sees
    ir_cos: np.ndarray  # (K,) cosine of each IR sensor's bearing
    wd_trips: np.ndarray  # (N,) watchdog trips
    last_seq: np.ndarray  # (N,) the last accepted command's sequence number (-1: none)
    accepted: np.ndarray  # (N,) commands taken
    stale: np.ndarray  # (N,) commands refused (not fresh, or invalid values)


@njit(cache=True)
def board_substeps(n_sub: int, t0: float, dt: float, P: np.ndarray, F: np.ndarray, kinematic: np.ndarray,
                   mode: np.ndarray, setpoint: np.ndarray, t_valid: np.ndarray, integ: np.ndarray, hist: np.ndarray,
                   kk: np.ndarray, speed: np.ndarray, status: np.ndarray, ir: np.ndarray, ir_cos: np.ndarray,
                   wd_trips: np.ndarray, last_seq: np.ndarray, accepted: np.ndarray, stale: np.ndarray,
                   x: np.ndarray, tau_out: np.ndarray, used_mah: np.ndarray, v_bat: np.ndarray, gyro_acc: np.ndarray,
                   effort: np.ndarray) -> float:
    """Run ``n_sub`` substeps of every robot from time ``t0``; returns the new time.

    ``P`` (N, NP) the robots' packed parameters; ``F`` = [kp, ki, watchdog, cpr, torque_limit,
    ir_stop]; ``kinematic`` (N,) which bodies are unicycles; then the boards' state, the fields of
    :class:`Boards` in its order (the caller spreads it: ``*boards``; a named tuple argument would
    be typed in Python, ~2 µs a call at the sim's 250 calls a second), then the bodies': the
    plant's state ``x`` (N, NX), the wheel torques applied (N, 2), the battery's drawn mAh and
    voltage, the yaw rate summed since the last sample, ∫ τ_l² + τ_r² dt (each (N,)).
    """
    kp, ki, wd, cpr, tmax, ir_stop = F[0], F[1], F[2], F[3], F[4], F[5]
    n = x.shape[0]
    w = hist.shape[0] - 1
    t = t0
    two_pi = 2.0 * np.pi
    for _ in range(n_sub):
        kk[0] += 1
        slot = kk[0] % (w + 1)
        old = (kk[0] - w) % (w + 1) if kk[0] >= w else 0
        span = min(kk[0], w) * dt
        for i in range(n):
            # encoders and speed estimate
            for s in range(2):
                c = np.floor(x[i, PHL + s] * (cpr / two_pi))
                hist[slot, i, s] = np.int64(c)
                speed[i, s] = (hist[slot, i, s] - hist[old, i, s]) * (two_pi / cpr) / span
            # watchdog
            expired = (t - t_valid[i]) >= wd - 1e-9
            st = 0
            if expired:
                if (status[i] & 1) == 0 and np.isfinite(t_valid[i]):
                    wd_trips[i] += 1
                st |= 1
            if not np.isfinite(t_valid[i]):
                st |= 4
            m = mode[i]
            a, b = setpoint[i, 0], setpoint[i, 1]
            # proximity
            blocked = False
            if m != 0 and not expired:
                lin = a + b
                sgn = 1.0 if lin > 0 else (-1.0 if lin < 0 else 0.0)
                for k in range(ir.shape[1]):
                    if ir_cos[k] * sgn > 0.3 and ir[i, k] < ir_stop:
                        blocked = True
                if blocked:
                    st |= 2
                    half = 0.5 * (b - a)
                    a, b = -half, half
            brake = m == 0 or expired or (blocked and m == 2)
            Pi = P[i]
            cur_total = Pi[P_IEL]
            if kinematic[i]:
                go = not brake and m == 1
                x[i, WL] = a if go else 0.0
                x[i, WR] = b if go else 0.0
                tau_out[i, 0] = 0.0
                tau_out[i, 1] = 0.0
                integ[i, 0] = 0.0
                integ[i, 1] = 0.0
                status[i] = st
                unicycle_step(x[i], dt, Pi)
                used_mah[i] += cur_total * dt / 3.6
                v_bat[i] = battery_voltage(used_mah[i], cur_total, Pi)
                gyro_acc[i] += (x[i, WR] - x[i, WL]) * Pi[P_R] / (2.0 * Pi[P_B])
                continue
            if brake:
                il = brake_current(x[i, WL], Pi)
                ir_ = brake_current(x[i, WR], Pi)
                integ[i, 0] = 0.0
                integ[i, 1] = 0.0
            else:
                if m == 1:
                    el, er = a - speed[i, 0], b - speed[i, 1]
                    tl = kp * el + ki * integ[i, 0]
                    tr = kp * er + ki * integ[i, 1]
                    if abs(tl) < tmax or el * tl < 0:
                        integ[i, 0] += el * dt
                    if abs(tr) < tmax or er * tr < 0:
                        integ[i, 1] += er * dt
                else:
                    tl, tr = a, b
                il = driver_current(tl / Pi[P_KT], x[i, WL], v_bat[i], Pi)
                ir_ = driver_current(tr / Pi[P_KT], x[i, WR], v_bat[i], Pi)
                cur_total += abs(il) + abs(ir_)
            tau_l, tau_r = Pi[P_KT] * il, Pi[P_KT] * ir_
            tau_out[i, 0] = tau_l
            tau_out[i, 1] = tau_r
            status[i] = st
            effort[i] += (tau_l * tau_l + tau_r * tau_r) * dt
            rk4_step(x[i], tau_l, tau_r, dt, Pi)
            used_mah[i] += cur_total * dt / 3.6
            v_bat[i] = battery_voltage(used_mah[i], cur_total, Pi)
            gyro_acc[i] += (x[i, WR] - x[i, WL]) * Pi[P_R] / (2.0 * Pi[P_B])
        t += dt
    return t


def _as(v: np.ndarray | float, dtype: type, shape: tuple[int, ...]) -> np.ndarray:
    """``v`` as a contiguous array of ``shape`` (a scalar or a broadcastable array is spread)."""
    if isinstance(v, np.ndarray) and v.shape == shape:
        return np.ascontiguousarray(v, dtype=dtype)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=dtype), shape))


@njit(cache=True)
def _accept(idx: np.ndarray, seq: np.ndarray, mode: np.ndarray, a: np.ndarray, b: np.ndarray, t: float,
            limits: np.ndarray, take: np.ndarray, mode_now: np.ndarray, setpoint: np.ndarray, t_valid: np.ndarray,
            integ: np.ndarray, hist: np.ndarray, kk: np.ndarray, speed: np.ndarray, status: np.ndarray,
            ir: np.ndarray, ir_cos: np.ndarray, wd_trips: np.ndarray, last_seq: np.ndarray, accepted: np.ndarray,
            stale: np.ndarray) -> None:
    """Command acceptance, robot by robot: a fresh sequence number and valid values; a mode change
    clears the PI integrators; set-points clipped to the mode's limit (``limits`` = speed, torque;
    then the fields of :class:`Boards`, spread, as :func:`board_substeps` takes them)."""
    speed_lim, torque_lim = limits[0], limits[1]
    for k in range(idx.size):
        i = idx[k]
        last = last_seq[i]
        ahead = (seq[k] - last) % 65536
        fresh = last < 0 or (ahead != 0 and ahead < 32768)
        valid = 0 <= mode[k] <= 2 and np.isfinite(a[k]) and np.isfinite(b[k])
        take[k] = fresh and valid
        if not take[k]:
            stale[i] += 1
            continue
        if mode_now[i] != mode[k]:
            integ[i, 0] = integ[i, 1] = 0.0
        last_seq[i] = seq[k]
        t_valid[i] = t
        mode_now[i] = mode[k]
        lim = speed_lim if mode[k] == 1 else torque_lim  # Mode.VELOCITY
        setpoint[i, 0] = min(max(a[k], -lim), lim)
        setpoint[i, 1] = min(max(b[k], -lim), lim)
        accepted[i] += 1


class Firmware:
    """State of the low-level boards of N robots, and command acceptance (sequence numbers).

    ``params`` (one per robot, default ``p`` for all) are the bodies' physical parameters — a
    payload makes one robot's differ; ``kinematic`` (N,) which bodies are unicycles."""

    def __init__(self, n: int, p: RobotParams, fw: FirmwareParams | None = None,
                 params: list[RobotParams] | None = None, kinematic: np.ndarray | bool = False) -> None:
        self.n = n
        self.p = p
        self.fw = fw or FirmwareParams()
        self.params = list(params) if params is not None else [p] * n
        if len(self.params) != n:
            raise ValueError(f"{len(self.params)} parameter sets for {n} robots")
        self.P = np.array([pack(q) for q in self.params]).reshape(n, -1)
        self.kinematic = np.broadcast_to(np.asarray(kinematic, dtype=np.bool_), (n,)).copy()
        self.F = np.array([self.fw.kp, self.fw.ki, self.fw.watchdog, p.encoder_counts, p.torque_limit, p.ir_stop])
        self.mode = np.zeros(n, dtype=np.int64)
        self.setpoint = np.zeros((n, 2))
        self.last_seq = np.full(n, -1, dtype=np.int64)
        self.t_valid = np.full(n, -np.inf)
        self.integ = np.zeros((n, 2))
        self.hist = np.zeros((self.fw.speed_window + 1, n, 2), dtype=np.int64)
        self.kk = np.zeros(1, dtype=np.int64)
        self.speed = np.zeros((n, 2))
        self.status = np.full(n, int(Status.NEVER_COMMANDED), dtype=np.int64)
        self.ir = np.full((n, len(p.ir_angles)), p.ir_range)
        self.ir_cos = np.cos(np.asarray(p.ir_angles))
        self.accepted = np.zeros(n, dtype=np.int64)
        self.stale = np.zeros(n, dtype=np.int64)
        self.watchdog_trips = np.zeros(n, dtype=np.int64)
        self._effort = np.zeros(n)  # where run() accumulates the effort when not asked for it
        # the same arrays, as the compiled loop takes them (never rebound: written in place)
        self.boards = Boards(self.mode, self.setpoint, self.t_valid, self.integ, self.hist, self.kk, self.speed,
                             self.status, self.ir, self.ir_cos, self.watchdog_trips, self.last_seq, self.accepted,
                             self.stale)
        self._limits = np.array([p.wheel_speed_max * 1.2, p.torque_limit])  # what a set-point is clipped to

    def command(self, idx: np.ndarray | int, seq: np.ndarray | int, mode: np.ndarray | int, a: np.ndarray | float,
                b: np.ndarray | float, t: float) -> np.ndarray:
        """Apply decoded commands to robots ``idx`` where their sequence number advances (modulo 2¹⁶,
        by less than 2¹⁵) and the values are valid; returns which were taken."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        shape = idx.shape
        take = np.empty(shape, dtype=np.bool_)
        _accept(idx, _as(seq, np.int64, shape), _as(mode, np.int64, shape), _as(a, np.float64, shape),
                _as(b, np.float64, shape), float(t), self._limits, take, *self.boards)
        return take

    def run(self, n_sub: int, t: float, x: np.ndarray, tau: np.ndarray, used_mah: np.ndarray, v_bat: np.ndarray,
            gyro_acc: np.ndarray, effort: np.ndarray | None = None) -> float:
        """``n_sub`` substeps of boards and bodies (compiled); returns the new time.  ``effort``
        (N,), if given, accumulates ∫ τ_l² + τ_r² dt."""
        return board_substeps(n_sub, t, self.fw.dt, self.P, self.F, self.kinematic, *self.boards, x, tau, used_mah,
                              v_bat, gyro_acc, self._effort if effort is None else effort)
