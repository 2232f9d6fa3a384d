"""Position-based visual controller, static and dynamic case (seed 002 eqs 59–80, REFERENCE §C).

With the ball at p_cb = R_cw (p_wb − p_wc) in the camera frame and the error e = p* − p_cb (59),
the robot only translating gives ė = ṗ* − R_cw (v_b − v_c). Imposing ė = −λ e:

    v_c = v̂_b − R_cwᵀ (ṗ* + λ ê)

— a ball-motion prediction term v̂_b and an error term, both from estimates (66). Static case:
ṗ* = 0 (keep the ball at a fixed relative position). Dynamic case: p*(t) runs to the contact
point with the relative velocity ṗ*_hit wanted at impact, so the paddle meets the ball at the
chosen relative speed and direction. With V = ½ eᵀe, V̇ = −λ eᵀe ≤ 0; an estimation error ε in
v̂_b leaves |e| bounded by |ε|/λ.

λ = 1/(nT): the error vanishes in about n visual periods (67–73); the two-period vision delay is
compensated by the estimator's prediction to the control instant (74). λ is then lowered until no
joint would exceed its velocity limit through θ̇ = J⁻¹ v_c; if even the prediction term alone
would, the whole command is scaled down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mechalab.services.pkm.camera import R_CW


@dataclass
class Command:
    v: np.ndarray  # [m/s] end-effector velocity wanted at the end of the segment
    lam: float  # [1/s] gain actually used
    limited: bool  # λ or the whole command reduced by the joint velocity limit
    error: np.ndarray  # e = p* − p̂_cb, camera frame


Obs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # p_c, p̂_b, v̂_b (world), J at p_c
Ref = tuple[np.ndarray, np.ndarray]  # p*, ṗ* (camera frame)


@dataclass(frozen=True)
class VisualController:
    """The law (:class:`mechalab.protocol.control.Controller`), stateless: its state is ``None``; the
    observation ``(p_c, p̂_b, v̂_b, J)``, the reference ``(p*, ṗ*)``, the command a
    :class:`Command`. The tuning is frozen: a new ``n`` is a new law (``dataclasses.replace``)."""

    T: float = 1.0 / 120.0  # [s] visual period
    n: float = 4.0  # periods for the error to vanish
    dq_max: float = 15.0  # [rad/s]
    margin: float = 0.9  # fraction of dq_max the law may use

    @property
    def lam0(self) -> float:
        return 1.0 / (self.n * self.T)

    def init(self, p: None = None) -> None:
        return None

    def step(self, state: None, obs: Obs, ref: Ref, dt: float) -> tuple[None, Command]:
        p_c, p_b, v_b, J = obs
        p_star, dp_star = ref
        return None, self._command(p_c, p_b, v_b, p_star, dp_star, J)

    def _command(self, p_c: np.ndarray, p_b: np.ndarray, v_b: np.ndarray, p_star: np.ndarray, dp_star: np.ndarray,
                 J: np.ndarray) -> Command:
        e = np.asarray(p_star, float) - R_CW @ (p_b - p_c)
        v_ff = v_b - R_CW.T @ dp_star
        d = -R_CW.T @ e
        lim = self.margin * self.dq_max
        a = np.linalg.solve(J, v_ff)
        b = np.linalg.solve(J, d)
        lam, limited = self.lam0, False
        if np.max(np.abs(a)) > lim:  # the prediction term alone is too fast: scale it, no error term
            return Command(v_ff * lim / float(np.max(np.abs(a))), 0.0, True, e)
        for ak, bk in zip(a, b, strict=True):
            if abs(ak + lam * bk) > lim:  # |a + λ b| ≤ lim on the side b points to
                lam = (np.sign(bk) * lim - ak) / bk
                limited = True
        lam = max(lam, 0.0)
        return Command(v_ff + lam * d, float(lam), limited, e)


def _quintic(c0: np.ndarray, c1: np.ndarray, v1: np.ndarray, D: float) -> np.ndarray:
    """Coefficients (6 × 3, in s = (t − t_w)/D) of the quintic from rest at c0 (zero velocity and
    acceleration) to c1 with velocity v1 and zero acceleration."""
    M = np.array([[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 2, 0, 0, 0],
                  [1, 1, 1, 1, 1, 1], [0, 1, 2, 3, 4, 5], [0, 0, 2, 6, 12, 20]], float)
    rhs = np.vstack([c0, np.zeros(3), np.zeros(3), c1, v1 * D, np.zeros(3)])
    return np.linalg.solve(M, rhs)


@dataclass(frozen=True)
class HitPlan:
    """The dynamic case's reference for one hit.

    The camera (= platform) is to follow c(t): at rest at the wait point c_w until t_w, then a
    quintic to the contact pose c_h = b(t_hit) − R_cwᵀ p*_contact, arriving with the velocity
    ċ_h = v_b(t_hit) − R_cwᵀ ṗ*_hit and zero acceleration. In the seed's terms this is the
    relative reference p*(t) = R_cw (b(t) − c(t)), ṗ*(t) = R_cw (v_b(t) − ċ(t)) along the ball's
    predicted flight b(t): at t_hit it is the contact point with the wanted relative velocity,
    and the law v_c = v̂_b − R_cwᵀ(ṗ* + λe) corrects with every newer ball estimate. The wait
    point is c_h − ċ_h D/2, so the run-up averages half the final velocity."""

    t_hit: float
    contact: np.ndarray  # p* at impact, camera frame
    dp_hit: np.ndarray  # ṗ* at impact, camera frame
    arc_t0: float  # predicted flight b(t): rows (p, v) every arc_h from arc_t0
    arc_h: float
    arc: np.ndarray
    run_up: float = 0.25  # [s] D

    @property
    def t_wait(self) -> float:
        return self.t_hit - self.run_up

    def ball(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """The predicted ball at ``t`` (linear between arc samples)."""
        x = (t - self.arc_t0) / self.arc_h
        i = int(min(max(np.floor(x), 0), len(self.arc) - 2))
        f = min(max(x - i, 0.0), 1.0)
        row = self.arc[i] + f * (self.arc[i + 1] - self.arc[i])
        return row[:3], row[3:]

    def camera_contact(self) -> tuple[np.ndarray, np.ndarray]:
        b, vb = self.ball(self.t_hit)
        return b - R_CW.T @ self.contact, vb - R_CW.T @ self.dp_hit

    def wait_point(self) -> np.ndarray:
        c_h, v_h = self.camera_contact()
        return c_h - v_h * self.run_up / 2.0

    def camera(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """c(t), ċ(t)."""
        c_h, v_h = self.camera_contact()
        c_w = c_h - v_h * self.run_up / 2.0
        if t <= self.t_wait:
            return c_w, np.zeros(3)
        D = self.run_up
        co = _quintic(c_w, c_h, v_h, D)
        s = min((t - self.t_wait) / D, 1.0)
        pw = np.array([1.0, s, s * s, s ** 3, s ** 4, s ** 5])
        dpw = np.array([0.0, 1.0, 2 * s, 3 * s * s, 4 * s ** 3, 5 * s ** 4]) / D
        c, dc = pw @ co, dpw @ co
        if t > self.t_hit:  # past contact: carry on at the contact velocity
            c = c + v_h * (t - self.t_hit)
        return c, dc

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """p*(t), ṗ*(t) in the camera frame."""
        b, vb = self.ball(t)
        c, dc = self.camera(t)
        return R_CW @ (b - c), R_CW @ (vb - dc)
