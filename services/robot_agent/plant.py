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

from services.robot_agent.dynamics import NX, PHL, PHR, TH, WL, WR
from services.robot_agent.firmware import Firmware, FirmwareParams
from services.robot_agent.params import MTV3, RobotParams
from services.robot_agent.sensors import encoder_counts, ir_ranges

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
        self.t = 0.0
        self.used_mah = np.zeros(self.n)
        self.v_bat = np.full(self.n, p.battery_full)
        self.tau = np.zeros((self.n, 2))
        self._gyro_acc = np.zeros(self.n)
        self._since_sense = 0
        self.rng = np.random.default_rng([seed, 0xB0A2D])
        self.gyro_bias = self.rng.normal(0.0, p.gyro_bias, self.n)
        self.compass_offset = self.rng.normal(0.0, p.compass_offset, self.n)
        self._v_prev = np.zeros(self.n)
        self._t_prev = 0.0

    # --- geometry ------------------------------------------------------------------------------
    @property
    def poses(self) -> np.ndarray:
        return self.x[:, :3].copy()

    def body_velocity(self) -> np.ndarray:
        """(N, 2) true v [m/s], ω [rad/s]."""
        r, b = self.p.wheel_radius, self.p.half_track
        wl, wr = self.x[:, WL], self.x[:, WR]
        return np.column_stack([r * (wl + wr) / 2, r * (wr - wl) / (2 * b)])

    def circles(self) -> tuple[np.ndarray, np.ndarray]:
        """Every body an IR sensor can see (x, y, radius), and the row of each own robot."""
        own = np.column_stack([self.x[:, :2], np.full(self.n, self.p.body_radius)])
        return np.vstack([own, self.obstacles, self.others]), np.arange(self.n)

    # --- stepping ------------------------------------------------------------------------------
    def advance(self, n_sub: int) -> None:
        """Run ``n_sub`` 1 ms substeps (commands given to ``fw.command`` apply from now on)."""
        if n_sub > 0:
            self.t = self.fw.run(n_sub, self.t, self.x, self.tau, self.used_mah, self.v_bat, self._gyro_acc)
            self._since_sense += n_sub

    def step(self) -> SensorBatch:
        """Advance one tick and return the telemetry at its end."""
        self.advance(self.substeps)
        return self.sense()

    def sense(self) -> SensorBatch:
        """Sample every sensor now (gyro and accelerometer are means since the previous call)."""
        p = self.p
        span = max(self._since_sense, 1)
        gyro_mean = self._gyro_acc / span
        self._gyro_acc[:] = 0.0
        self._since_sense = 0
        circles, own = self.circles()
        ir = ir_ranges(self.x[:, :3], circles, self.arena, p, own)
        k = ir.shape[1]
        z = self.rng.standard_normal((self.n, k + 4))  # one draw: IR, accel x/y, gyro, compass
        ir = np.clip(ir + p.ir_noise * z[:, :k] * (ir < p.ir_range), 0.0, p.ir_range)
        self.fw.ir[:] = ir
        vw = self.body_velocity()
        dt = max(self.t - self._t_prev, self.dt)
        acc = np.column_stack([(vw[:, 0] - self._v_prev) / dt, vw[:, 0] * vw[:, 1]]) + p.accel_noise * z[:, k:k + 2]
        self._v_prev = vw[:, 0].copy()
        self._t_prev = self.t
        gyro = gyro_mean + self.gyro_bias + (p.gyro_noise / np.sqrt(span)) * z[:, k + 2]
        compass = np.angle(np.exp(1j * (self.x[:, TH] + self.compass_offset + p.compass_noise * z[:, k + 3])))
        fw = self.fw
        return SensorBatch(self.t, encoder_counts(self.x[:, PHL:PHR + 1], p), gyro, acc, compass, ir, self.v_bat.copy(),
                           fw.status.copy(), fw.mode.copy(), fw.last_seq.copy(), fw.speed.copy(), self.tau.copy())
