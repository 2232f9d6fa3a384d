"""A plain PID heading tracker: steer towards a point ``lookahead`` ahead of the reference point
(along the reference's direction), speed from the reference's own speed plus the error along it.

    controller: {use: "heading_pid:HeadingPID", params: {kp: 4.0, ki: 0.5, kd: 0.1}}

t = ṗ_d/|ṗ_d| (a set-point: towards it), a = p_d + L t,  ψ = atan2(a_y − y, a_x − x),
e = wrap(ψ − θ);  ω = k_p e + k_i ∫e dt + k_d ė;  v = max(|ṗ_d| + k_v (p_d − p)·t, 0) max(cos e, 0).
The integral and the last error are the law's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mechalab.controllers import Observation, Target, Velocity, param


@dataclass(frozen=True)
class PIDState:
    integral: float = 0.0  # [rad s]
    last: float | None = None  # [rad] the last heading error (None: first step)


@dataclass(frozen=True)
class HeadingPID:
    kp: float = param(4.0, 0.0, 50.0, "1/s", "proportional gain on the heading error")
    ki: float = param(0.5, 0.0, 20.0, "1/s^2", "integral gain")
    kd: float = param(0.1, 0.0, 5.0, "-", "derivative gain")
    kv: float = param(1.0, 0.0, 10.0, "1/s", "speed per metre of error along the reference's direction")
    lookahead: float = param(0.15, 0.0, 1.0, "m", "the point steered at, ahead of the reference point")
    windup: float = param(1.0, 0.0, 10.0, "rad s", "bound of the integral")

    def init(self, p: object) -> PIDState:
        return PIDState()

    def step(self, state: PIDState, obs: Observation, ref: Target, dt: float) -> tuple[PIDState, Velocity]:
        x, y, th = obs.pose
        dx, dy = ref.point[0] - x, ref.point[1] - y
        speed = math.hypot(*ref.velocity)
        if speed > 1e-6:
            tx, ty, reach = ref.velocity[0] / speed, ref.velocity[1] / speed, self.lookahead
        else:  # a set-point (or a reference at rest): straight at it
            dist = math.hypot(dx, dy)
            tx, ty, reach = (dx / dist, dy / dist, 0.0) if dist > 1e-9 else (math.cos(th), math.sin(th), 0.0)
        psi = math.atan2(dy + reach * ty, dx + reach * tx)
        e = math.remainder(psi - th, math.tau)
        integral = max(-self.windup, min(self.windup, state.integral + e * dt))
        de = 0.0 if state.last is None or dt <= 0 else math.remainder(e - state.last, math.tau) / dt
        w = self.kp * e + self.ki * integral + self.kd * de
        v = max(speed + self.kv * (dx * tx + dy * ty), 0.0) * max(math.cos(e), 0.0)
        return PIDState(integral, e), Velocity(v, w)
