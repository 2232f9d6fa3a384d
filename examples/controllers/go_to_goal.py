"""Go to the goal, never closer to another robot or an obstacle than a safety distance: a
proportional law for a single integrator, made safe by barrier certificates (Robotarium's
``si_barrier_cert``, decentralized: each robot solves its own small QP and takes half of each
robot-robot constraint), then mapped to the unicycle through a point ahead of the axle.

    controller: {use: "go_to_goal:GoToGoal", params: {k: 1.0, safety: 0.3}}

For the point p a distance l ahead of the axle's centre c: u* = k (p_d − c) + ṗ_d, capped at
``speed`` (at rest p = p_d + l·(cos θ, sin θ), so the centre is on the goal); then
    u = argmin ‖u − u*‖²  s.t.  −2 (p − p_j)ᵀ u ≤ γ h_j³ / 2   (each neighbour j),
                               −2 (p − c_k)ᵀ u ≤ γ h_k³       (each obstacle k),
with h_j = ‖p − p_j‖² − D², h_k = ‖p − c_k‖² − (r_k + D/2)² (where a constraint acts, u* is
first turned right by ``keep_right``: symmetric encounters would otherwise deadlock); and
    v = cos θ u_x + sin θ u_y,   ω = (−sin θ u_x + cos θ u_y) / l.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from mechalab.controllers import Observation, Target, Velocity, param


@dataclass(frozen=True)
class GoToGoal:
    k: float = param(1.0, 0.0, 10.0, "1/s", "pull towards the goal")
    speed: float = param(0.3, 0.0, 1.0, "m/s", "largest single-integrator speed")
    safety: float = param(0.3, 0.17, 1.0, "m", "least distance between robot centres")
    gamma: float = param(100.0, 1.0, 1e4, "1/m^4/s", "barrier gain: how early the certificate acts")
    ahead: float = param(0.05, 0.01, 0.2, "m", "distance of the controlled point ahead of the axle")
    keep_right: float = param(0.6, 0.0, 1.5, "rad", "where a certificate acts, the wish turned right by this")

    def init(self, p: object) -> None:
        return None  # a static law: nothing to remember

    def step(self, state: None, obs: Observation, ref: Target, dt: float) -> tuple[None, Velocity]:
        x, y, th = obs.pose
        c, s = math.cos(th), math.sin(th)
        p = np.array([x + self.ahead * c, y + self.ahead * s])
        # the wish pulls the axle's centre (not the point) to the goal: the point then rests a
        # distance ``ahead`` beyond it, the centre on it
        want = self.k * (np.asarray(ref.point) - np.array([x, y])) + np.asarray(ref.velocity)
        norm = float(np.linalg.norm(want))
        if norm > self.speed:
            want *= self.speed / norm
        a, b = self._constraints(p, obs)
        if len(b) and not np.all(a @ want <= b):
            # symmetric encounters deadlock a barrier certificate (each waits for the other): all
            # turning their wish the same way (right) makes them pass each other instead
            cr, sr = math.cos(self.keep_right), math.sin(self.keep_right)
            want = self._closest(np.array([cr * want[0] + sr * want[1], -sr * want[0] + cr * want[1]]), a, b)
        u = want
        return state, Velocity(c * u[0] + s * u[1], (-s * u[0] + c * u[1]) / self.ahead)

    def _constraints(self, p: np.ndarray, obs: Observation) -> tuple[np.ndarray, np.ndarray]:
        rows, rhs = [], []
        for q in obs.neighbours:
            d = p - q
            h = float(d @ d) - self.safety**2
            rows.append(-2.0 * d)
            rhs.append(0.5 * self.gamma * h**3)
        for cx, cy, r in obs.obstacles:
            d = p - np.array([cx, cy])
            h = float(d @ d) - (r + self.safety / 2) ** 2
            rows.append(-2.0 * d)
            rhs.append(self.gamma * h**3)
        return np.array(rows).reshape(-1, 2), np.array(rhs)

    @staticmethod
    def _closest(want: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The velocity nearest ``want`` that keeps every certificate (a 2-variable QP)."""
        res = minimize(lambda u: float((u - want) @ (u - want)), want, jac=lambda u: 2.0 * (u - want),
                       constraints=[{"type": "ineq", "fun": lambda u: b - a @ u, "jac": lambda u: -a}],
                       method="SLSQP")
        return res.x if res.success else np.zeros(2)  # no safe velocity found: stand still
