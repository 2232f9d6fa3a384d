"""The bodies and low-level boards of N robots: firmware at 1 kHz + RK4 plant in 1 ms substeps.

Two bodies (the scenario's ``plant``): ``dynamic`` — the wheel-level dynamics of ``dynamics.py``
driven by the motors — and ``kinematic`` — the seed's unicycle, wheels at the commanded speeds.
A robot may carry a payload (kg): its true mass and inertia then differ from the model its
controller uses.

``step()`` advances one tick (default 10 ms = 10 substeps, in one compiled call for the whole
fleet) and samples the sensors into a :class:`SensorBatch` — what the board sends
up the serial link at 100 Hz.
  Used unchanged by ``lab sim`` (all robots of a scenario, virtual
clock) and by the live robot agent (the robots one process hosts, wall clock).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.dynamics import NX, PHL, PHR, TH, WL, WR
from mechalab.services.robot_agent.firmware import Firmware, FirmwareParams
from mechalab.services.robot_agent.params import MTV3, RobotParams
from mechalab.services.robot_agent.sensors import _ir_kernel

__all__ = ["FleetPlant", "SensorBatch"]


@dataclass(frozen=True)
class SensorBatch:
    """The boards' 100 Hz reports of N robots, as arrays (row i: what robot i sends up its link)."""

    t: float  # [s] board time
    encoders: np.ndarray  # (N, 2) [counts] left, right (wrapping 32-bit on the wire)
    gyro: np.ndarray  # (N,) [rad/s] yaw rate, mean since the previous report
    accel: np.ndarray  # (N, 2) [m/s²] body x (forward), y (left)
    compass: np.ndarray  # (N,) [rad] magnetic heading
    ir: np.ndarray  # (N, K) [m] per sensor, from the body edge; ir_range = nothing
    battery: np.ndarray  # (N,) [V]
    status: np.ndarray  # (N,) firmware.Status flags
    mode: np.ndarray  # (N,) firmware.Mode
    last_seq: np.ndarray  # (N,) last accepted command sequence number (-1: none)
    speed: np.ndarray  # (N, 2) [rad/s] wheel speeds as estimated by the board
    torque: np.ndarray  # (N, 2) [N·m] applied


class FleetPlant:
    def __init__(
        self,
        poses: np.ndarray,
        arena: tuple[float, float, float, float],
        obstacles: np.ndarray | None = None,
        p: RobotParams = MTV3,
        seed: int = 0,
        fw: FirmwareParams | None = None,
        tick: float = 0.01,
        kinematic: bool = False,
        payload: np.ndarray | list[float] | None = None,
    ) -> None:
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        self.n = poses.shape[0]
        self.p = p
        self.kinematic = kinematic
        masses = np.zeros(self.n) if payload is None else np.asarray(payload, float)
        self.params = [p.with_payload(float(m)) for m in masses]  # the true bodies (the controllers know p)
        self.fw = Firmware(self.n, p, fw, params=self.params, kinematic=kinematic)
        self.dt = self.fw.fw.dt
        self.substeps = round(tick / self.dt)
        self.tick = self.substeps * self.dt
        self.x = np.zeros((self.n, NX))
        self.x[:, :3] = poses
        self.arena = tuple(float(a) for a in arena)
        self.obstacles = np.zeros((0, 3)) if obstacles is None else np.atleast_2d(np.asarray(obstacles, float))
        self.others = np.zeros((0, 3))  # bodies simulated elsewhere (live: robots of other processes)
        self._circles: np.ndarray | None = None  # see circles()
        self._others_seen: np.ndarray | None = None
        self._own_rows = np.arange(self.n)
        self.t = 0.0
        self.used_mah = np.zeros(self.n)
        self.v_bat = np.full(self.n, p.battery_full)
        self.tau = np.zeros((self.n, 2))
        self.effort = np.zeros(self.n)  # [N²·m²·s] ∫ τ_l² + τ_r² dt of each robot's wheels
        self._gyro_acc = np.zeros(self.n)
        self._since_sense = 0
        self.rng = np.random.default_rng([seed, 0xB0A2D])
        self.gyro_bias = self.rng.normal(0.0, p.gyro_bias, self.n)
        self.compass_offset = self.rng.normal(0.0, p.compass_offset, self.n)
        self._v_prev = np.zeros(self.n)
        self._t_prev = 0.0
        # sense()'s constants, made once (p and the arena do not change under a plant)
        self._arena = np.array(self.arena, float)
        self._ir_angles = np.asarray(p.ir_angles, float)
        self._noise = np.array([p.ir_noise, p.ir_range, p.gyro_noise, p.accel_noise, p.compass_noise, p.wheel_radius,
                                p.half_track, p.encoder_counts])

    # --- geometry ------------------------------------------------------------------------------
    @property
    def poses(self) -> np.ndarray:
        return self.x[:, :3].copy()

    def body_velocity(self) -> np.ndarray:
        """(N, 2) true v [m/s], ω [rad/s]."""
        r, b = self.p.wheel_radius, self.p.half_track
        wl, wr = self.x[:, WL], self.x[:, WR]
        out = np.empty((self.n, 2))
        out[:, 0] = r * (wl + wr) / 2
        out[:, 1] = r * (wr - wl) / (2 * b)
        return out

    def circles(self) -> tuple[np.ndarray, np.ndarray]:
        """Every body an IR sensor can see (x, y, radius), and the row of each own robot (one
        buffer, refilled: the own rows always, the rest when the other bodies change)."""
        rows = self.n + len(self.obstacles) + len(self.others)
        buf = self._circles
        if buf is None or buf.shape[0] != rows or self._others_seen is not self.others:
            buf = self._circles = np.vstack([np.zeros((self.n, 3)), self.obstacles, self.others])
            buf[:self.n, 2] = self.p.body_radius
            self._others_seen = self.others
        buf[:self.n, :2] = self.x[:, :2]
        return buf, self._own_rows

    # --- stepping ------------------------------------------------------------------------------
    def advance(self, n_sub: int) -> None:
        """Run ``n_sub`` 1 ms substeps (commands given to ``fw.command`` apply from now on)."""
        if n_sub > 0:
            self.t = self.fw.run(n_sub, self.t, self.x, self.tau, self.used_mah, self.v_bat, self._gyro_acc,
                                 self.effort)
            self._since_sense += n_sub

    def step(self) -> SensorBatch:
        """Advance one tick and return the telemetry at its end."""
        self.advance(self.substeps)
        return self.sense()

    def sense(self) -> SensorBatch:
        """Sample every sensor now (gyro and accelerometer are means since the previous call)."""
        p = self.p
        span = max(self._since_sense, 1)
        self._since_sense = 0
        circles, own = self.circles()
        n, k = self.n, self._ir_angles.shape[0]
        ir = np.empty((n, k))
        _ir_kernel(self.x, circles, own, self._ir_angles, self._arena, p.body_radius, p.ir_range, ir)  # x: pose first
        z = self.rng.standard_normal((n, k + 4))  # one draw: IR, accel x/y, gyro, compass
        enc = np.empty((n, 2), dtype=np.int64)
        gyro, compass = np.empty(n), np.empty(n)
        acc = np.empty((n, 2))
        dt = max(self.t - self._t_prev, self.dt)
        _readings(self.x, z, ir, self._gyro_acc, span, self.gyro_bias, self.compass_offset, self._v_prev, dt,
                  self._noise, enc, gyro, acc, compass)
        self._t_prev = self.t
        fw = self.fw
        fw.ir[:] = ir
        return SensorBatch(self.t, enc, gyro, acc, compass, ir, self.v_bat.copy(), fw.status.copy(), fw.mode.copy(),
                           fw.last_seq.copy(), fw.speed.copy(), self.tau.copy())


@njit(cache=True)
def _readings(x: np.ndarray, z: np.ndarray, ir: np.ndarray, gyro_acc: np.ndarray, span: int, gyro_bias: np.ndarray,
              compass_offset: np.ndarray, v_prev: np.ndarray, dt: float, c: np.ndarray, enc: np.ndarray,
              gyro: np.ndarray, acc: np.ndarray, compass: np.ndarray) -> None:
    """The readings of one report from the true state and one normal draw ``z`` (N, K + 4): IR
    noise (in place, clipped to the range; none where nothing is seen), accelerometer (forward
    from the speed change since the last report, lateral v·ω), gyro (mean since the last report),
    compass (wrapped), encoder counts (floor).  Resets the gyro accumulator and ``v_prev``.
    ``c`` = [ir_noise, ir_range, gyro_noise, accel_noise, compass_noise, wheel_radius, half_track, cpr]."""
    ir_noise, ir_range, gyro_noise, accel_noise, compass_noise = c[0], c[1], c[2], c[3], c[4]
    r, b, cpr = c[5], c[6], c[7]
    k = ir.shape[1]
    for i in range(x.shape[0]):
        for j in range(k):
            if ir[i, j] < ir_range:
                ir[i, j] = min(max(ir[i, j] + ir_noise * z[i, j], 0.0), ir_range)
        v = r * (x[i, WL] + x[i, WR]) / 2
        w = r * (x[i, WR] - x[i, WL]) / (2 * b)
        acc[i, 0] = (v - v_prev[i]) / dt + accel_noise * z[i, k]
        acc[i, 1] = v * w + accel_noise * z[i, k + 1]
        v_prev[i] = v
        gyro[i] = gyro_acc[i] / span + gyro_bias[i] + (gyro_noise / np.sqrt(span)) * z[i, k + 2]
        gyro_acc[i] = 0.0
        a = x[i, TH] + compass_offset[i] + compass_noise * z[i, k + 3]
        compass[i] = np.pi - np.mod(np.pi - a, 2 * np.pi)
        enc[i, 0] = np.int64(np.floor(x[i, PHL] * (cpr / (2 * np.pi))))
        enc[i, 1] = np.int64(np.floor(x[i, PHR] * (cpr / (2 * np.pi))))
