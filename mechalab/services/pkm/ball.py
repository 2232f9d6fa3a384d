"""The ping-pong ball: flight under gravity and quadratic drag, bounces off the table, impacts on
the paddle; or carried along a path (a ball on a stick moved by an operator, for tracking tests).

Ball: 40 mm, 2.7 g, drag coefficient 0.5 in air of 1.2 kg/m³, so ṽ = g − k|v|v with
k = ρ C_d A / 2m = 0.140 1/m. Table restitution 0.88 (ITTF: a ball dropped from 305 mm bounces
to about 230 mm: 0.87), tangential 0.95; paddle restitution 0.80 on the relative normal velocity.
The paddle is a 75 mm radius disc below the platform, face down; the ball's 2.7 g does not move
the robot (the impulse of a 5 m/s hit changes a 0.9 kg platform's speed by 1.5 cm/s) and is
left out of the robot's dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mechalab.protocol.compiled import njit

BALL_RADIUS = 0.020  # [m]
BALL_MASS = 0.0027  # [kg]
DRAG_K = 1.2 * 0.5 * math.pi * BALL_RADIUS ** 2 / (2 * BALL_MASS)  # [1/m]
GRAVITY = 9.81  # [m/s²]
TABLE_Z = -1.30  # [m] table top in the world (base) frame
TABLE_X = (-1.80, 0.60)  # [m] table extent along x (the robot stands over its near end)
TABLE_Y = (-0.76, 0.76)
E_TABLE, MU_TABLE = 0.88, 0.95
E_PADDLE = 0.80
PADDLE_OFFSET = 0.10  # [m] paddle face below the platform centre (= the camera centre)
PADDLE_RADIUS = 0.075  # [m]


@njit(cache=True)
def flight_path(p0: np.ndarray, v0: np.ndarray, h: float, n: int, out: np.ndarray) -> None:
    """``n`` RK2 steps of ``h`` of the ball's flight (the model of :class:`Ball` and of the
    estimator's prediction, table bounce included); row i of ``out`` (n+1 × 6) is (p, v) after i steps."""
    out[0, :3] = p0
    out[0, 3:] = v0
    px, py, pz = p0[0], p0[1], p0[2]
    vx, vy, vz = v0[0], v0[1], v0[2]
    for i in range(1, n + 1):
        s = math.sqrt(vx * vx + vy * vy + vz * vz)
        mx = vx + 0.5 * h * (-DRAG_K * s * vx)
        my = vy + 0.5 * h * (-DRAG_K * s * vy)
        mz = vz + 0.5 * h * (-GRAVITY - DRAG_K * s * vz)
        px += h * mx
        py += h * my
        pz += h * mz
        sm = math.sqrt(mx * mx + my * my + mz * mz)
        vx += h * (-DRAG_K * sm * mx)
        vy += h * (-DRAG_K * sm * my)
        vz += h * (-GRAVITY - DRAG_K * sm * mz)
        on_table = TABLE_X[0] <= px <= TABLE_X[1] and TABLE_Y[0] <= py <= TABLE_Y[1]
        if on_table and pz - BALL_RADIUS < TABLE_Z and vz < 0.0:
            pz = 2.0 * (TABLE_Z + BALL_RADIUS) - pz
            vz = -E_TABLE * vz
            vx *= MU_TABLE
            vy *= MU_TABLE
        out[i, 0], out[i, 1], out[i, 2] = px, py, pz
        out[i, 3], out[i, 4], out[i, 5] = vx, vy, vz


@dataclass
class Impact:
    t: float
    ball_velocity: np.ndarray  # before
    paddle_velocity: np.ndarray
    offset: float  # [m] from the paddle centre


@dataclass
class Ball:
    """Ball state in the world frame; ``mode`` is 'flight', 'path' (carried) or 'off' (none)."""

    p: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, TABLE_Z + BALL_RADIUS]))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mode: str = "off"
    t: float = 0.0
    bounces: int = 0
    path: dict[str, float] = field(default_factory=dict)
    impacts: list[Impact] = field(default_factory=list)
    _out: np.ndarray = field(default_factory=lambda: np.empty((2, 6)), repr=False)

    def serve(self, p0: np.ndarray, v0: np.ndarray) -> None:
        self.p, self.v, self.mode, self.bounces = np.asarray(p0, float).copy(), np.asarray(v0, float).copy(), \
            "flight", 0
        self.impacts = []

    def carry(self, centre: np.ndarray, radius: float, speed: float, axis: str = "circle") -> None:
        """Move along a horizontal circle (or a line, ``axis`` 'x' / 'y') at ``speed``."""
        self.mode = "path"
        self.path = {"cx": float(centre[0]), "cy": float(centre[1]), "cz": float(centre[2]), "r": radius,
                     "speed": speed, "t0": self.t, "kind": {"circle": 0.0, "x": 1.0, "y": 2.0}[axis]}
        self._path_state(self.t)

    def _path_state(self, t: float) -> None:
        q = self.path
        r, s = q["r"], q["speed"]
        tt = t - q["t0"]
        if q["kind"] == 0.0:
            w = s / r
            self.p = np.array([q["cx"] + r * math.cos(w * tt), q["cy"] + r * math.sin(w * tt), q["cz"]])
            self.v = np.array([-s * math.sin(w * tt), s * math.cos(w * tt), 0.0])
        else:  # back and forth, sinusoidal, peak speed s
            w = s / r
            d = np.array([1.0, 0.0, 0.0]) if q["kind"] == 1.0 else np.array([0.0, 1.0, 0.0])
            self.p = np.array([q["cx"], q["cy"], q["cz"]]) + d * r * math.sin(w * tt)
            self.v = d * s * math.cos(w * tt)

    def step(self, dt: float, paddle_p: np.ndarray, paddle_v: np.ndarray) -> Impact | None:
        """Advance ``dt`` (RK2 flight); bounce on the table; return the paddle impact if one occurred."""
        self.t += dt
        if self.mode == "path":
            self._path_state(self.t)
            return None
        if self.mode != "flight":
            return None
        vz = self.v[2]
        flight_path(self.p, self.v, dt, 1, self._out)
        self.p, self.v = self._out[1, :3].copy(), self._out[1, 3:].copy()
        if vz < 0.0 < self.v[2]:
            self.bounces += 1
        if self.p[2] < TABLE_Z - 1.0:  # fell off the table onto the floor: gone
            self.mode = "off"
        return self._paddle(paddle_p, paddle_v)

    def _paddle(self, pp: np.ndarray, pv: np.ndarray) -> Impact | None:
        face = pp[2] - PADDLE_OFFSET
        gap = face - self.p[2]  # ball centre below the face by gap
        off = math.hypot(self.p[0] - pp[0], self.p[1] - pp[1])
        rel_n = self.v[2] - pv[2]  # > 0: ball closing on the face from below
        if 0.0 <= gap < BALL_RADIUS and off <= PADDLE_RADIUS and rel_n > 0.0:
            imp = Impact(self.t, self.v.copy(), pv.copy(), off)
            self.v[2] = pv[2] - E_PADDLE * rel_n
            self.p[2] = face - BALL_RADIUS
            self.impacts.append(imp)
            return imp
        return None
