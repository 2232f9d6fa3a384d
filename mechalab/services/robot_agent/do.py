"""Do's formation tracking with dynamics (K. D. Do; seed 000 "Do algorithm", REFERENCE §A).

Kinematic virtual controls (robot shape a circle, the only obstacles are the other robots):

    Ω_i  = q_i − q_di + Σ_j β'_ij q_ij                     composite error (β' q_ij = ∇V_a, ``apf.py``)
    u_i  = −k₀ u_di² ψ(Ω_i) + q̇_di                         desired velocity vector
    α_θi = θ_di + arctan(ζ₁/ζ₂) = angle of u_i              (ζ₁, ζ₂ of the seed: u_i = u_di R(θ_di)[ζ₂, ζ₁])
    α_vi = cos α_θ u_ix + sin α_θ u_iy = |u_i|
    θ_ie = θ_i − α_θi,   v_ie = v_i − α_vi,   Δ_1i = α_vi([cos θ, sin θ] − [cos α_θ, sin α_θ])
    α_ωi = −k θ_ie − Ω_iᵀ Δ_1i / θ_ie + α̇_θi

ψ is not defined in the seed: we use ψ(x) = x/√(1 + x²) (smooth, odd, bounded by 1), so that
ζ₂ > 0 whenever k₀ u_di < 1.  α̇_θi is the derivative of α_θ along the model's motion — q̇_i = u_i
+ Δ_1i, the other robots at their estimated velocities, the reference's analytic derivatives —
taken as a central directional difference of the closed-form α_θ (step ``DELTA``; no measured
signal is differenced).

Dynamics in body velocities η = [v, ω] (from ``dynamics.py``): M_b η̇ + C_b(η) η + D_b η = T⁻ᵀ τ,
M_b = diag(m + 2I_w/r², I + 2I_w b²/r²), C_b η = [−m_c d ω², m_c d v ω], D_b = d_w T⁻ᵀT⁻¹, which is
linear in Θ = [M_b,11, M_b,22, m_c d, d_w]:  M_b α̇ + C_b η + D_b η = Φ(α̇, η) Θ.  Torque law:

    τ_i = Tᵀ (Φ_i Θ̂_i − L η_ie − [χ_i, θ_ie]ᵀ),   Θ̂̇_i = −Γ Φ_iᵀ η_ie   (projection keeps Θ̂ > 0)
    χ_i = Ω_iᵀ Δ̄_2i − θ_ie (∂α_θi/∂q_i) Δ̄_2i,   Δ̄_2i = [cos θ_i, sin θ_i]

(the seed's "B̄⁻¹(−Lω_e − ΦΘ − [χ θ_e]ᵀ)" with its sign of ΦΘ absorbed in Φ).  The seed's χ also
has Σ_j (∂α_θj/∂q_ji) θ_je: robot j's heading error θ_je is not observable by robot i from the
camera broadcast, so that cross term is dropped (each robot uses only what it receives).
Do's method needs a moving reference (u_di > 0): a set-point task is refused.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from mechalab.services.robot_agent.apf import pair_gradient
from mechalab.services.robot_agent.params import MTV3, RobotParams
from mechalab.services.robot_agent.vfo import ControlInput, ControlOutput, Gains, Scene, Task, col, wrap

__all__ = ["DoLaw", "DoState", "psi"]

DELTA = 1e-5  # [s] step of the directional differences along the model
MAX_ADAPT_STEP = 0.2  # [s] the adaptation integrates at most this at once (a tick after a stall: the
#                       error it integrates is one sample, not the whole gap's; past 180 ms the robot is STALE)


def psi(x: np.ndarray) -> np.ndarray:
    """Smooth odd bounded function x/√(1+x²) (the seed leaves ψ undefined)."""
    return x / np.sqrt(1.0 + x * x)


@dataclass
class DoState:
    theta_hat: np.ndarray  # (N, 4) parameter estimates Θ̂
    alpha_theta: np.ndarray  # (N,) last α_θ, for continuity (NaN: none)

    @classmethod
    def new(cls, n: int, model: RobotParams = MTV3) -> DoState:
        return cls(np.tile(nominal_theta(model), (n, 1)), np.full(n, np.nan))

    def take(self, idx: np.ndarray) -> DoState:
        return DoState(*(getattr(self, f.name)[idx].copy() for f in fields(self)))

    def put(self, idx: np.ndarray, sub: DoState) -> None:
        for f in fields(self):
            getattr(self, f.name)[idx] = getattr(sub, f.name)

    def reset(self, idx: np.ndarray, model: RobotParams = MTV3) -> None:
        self.theta_hat[idx] = nominal_theta(model)
        self.alpha_theta[idx] = np.nan


def nominal_theta(p: RobotParams) -> np.ndarray:
    r, b = p.wheel_radius, p.half_track
    return np.array([p.mass + 2 * p.wheel_inertia / r**2, p.inertia + 2 * p.wheel_inertia * b**2 / r**2,
                     p.body_mass * p.com_offset, p.viscous])


class DoLaw:
    name = "do"

    def __init__(self, model: RobotParams = MTV3) -> None:
        self.model = model
        self.T = model.T()
        self.theta0 = nominal_theta(model)

    # --- the closed-form kinematic virtual controls -------------------------------------------------
    def omega(self, q: np.ndarray, q_d: np.ndarray, others: np.ndarray, scene: Scene, gains: Gains) -> np.ndarray:
        """Ω_i = q_i − q_di + Σ_j ∇V_a(q_i − q_j)."""
        Om = q - q_d
        if others.shape[1]:
            d = q[:, None, :] - others
            r = np.where(scene.mask, gains["r"][:, None], 0.0)
            R = np.where(scene.mask, gains["R"][:, None], 0.0)
            z = np.zeros_like(d)
            g, _, _, _ = pair_gradient(d, z, z, r, R, 0)
            Om = Om + g.sum(axis=1)
        return Om

    def alpha(self, q: np.ndarray, q_d: np.ndarray, dq_d: np.ndarray, others: np.ndarray, scene: Scene,
              gains: Gains) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """α_θ (raw atan2), α_v, u_i, Ω_i."""
        Om = self.omega(q, q_d, others, scene, gains)
        u_d2 = np.sum(dq_d * dq_d, axis=1)
        u = -col(gains["k1"] * u_d2) * psi(Om) + dq_d
        a_th = np.arctan2(u[:, 1], u[:, 0])
        a_v = np.linalg.norm(u, axis=1)
        return a_th, a_v, u, Om

    def alpha_omega(self, q: np.ndarray, th: np.ndarray, refs: tuple[np.ndarray, ...], others: np.ndarray,
                    others_vel: np.ndarray, scene: Scene, gains: Gains, a_th_prev: np.ndarray
                    ) -> tuple[np.ndarray, ...]:
        """α_ω and what it is built of, at one state."""
        q_d, dq_d, ddq_d, _ = refs
        a_th_raw, a_v, u, Om = self.alpha(q, q_d, dq_d, others, scene, gains)
        a_th = a_th_prev + wrap(a_th_raw - a_th_prev)
        th_e = wrap(th - a_th)
        c, s = np.cos(th), np.sin(th)
        ca, sa = np.cos(a_th), np.sin(a_th)
        delta1 = col(a_v) * (np.column_stack([c, s]) - np.column_stack([ca, sa]))
        # Δ_1/θ_e, regular at θ_e = 0
        with np.errstate(invalid="ignore", divide="ignore"):
            sinc = np.where(np.abs(th_e) > 1e-6, np.sin(th_e) / th_e, 1.0 - th_e**2 / 6)
            cosc = np.where(np.abs(th_e) > 1e-6, (np.cos(th_e) - 1.0) / th_e, -th_e / 2)
        d1_over = col(a_v) * np.column_stack([cosc * ca - sinc * sa, sinc * ca + cosc * sa])
        # α̇_θ along q̇_i = u_i + Δ_1i, neighbours at their velocities, the reference's derivatives
        qdot_model = u + delta1
        hi = self.alpha(q + DELTA * qdot_model, q_d + DELTA * dq_d, dq_d + DELTA * ddq_d,
                        others + DELTA * others_vel, scene, gains)[0]
        lo = self.alpha(q - DELTA * qdot_model, q_d - DELTA * dq_d, dq_d - DELTA * ddq_d,
                        others - DELTA * others_vel, scene, gains)[0]
        a_th_dot = wrap(hi - lo) / (2 * DELTA)
        a_w = -gains["ka"] * th_e - np.sum(Om * d1_over, axis=1) + a_th_dot
        return a_w, a_th, a_v, th_e, Om

    # --- one control step ------------------------------------------------------------------------------
    def step(self, inp: ControlInput, task: Task, scene: Scene, dt: float, gains: Gains, limits: Gains,
             st: DoState) -> ControlOutput:
        n = inp.pose.shape[0]
        p = self.model
        q, th = inp.pose[:, :2], inp.pose[:, 2]
        v, w = inp.vel[:, 0], inp.vel[:, 1]
        s_ref = np.full(n, inp.t - task.t0)
        p_d, dp_d, ddp_d, d3p_d = task.reference.evaluate(s_ref)
        q_d = p_d + task.offsets
        refs = (q_d, dp_d, ddp_d, d3p_d)
        a_prev = np.where(np.isnan(st.alpha_theta), np.arctan2(dp_d[:, 1], dp_d[:, 0]), st.alpha_theta)
        a_w, a_th, a_v, th_e, Om = self.alpha_omega(q, th, refs, scene.others, scene.others_vel, scene, gains, a_prev)
        st.alpha_theta = a_th

        # α̇_v, α̇_ω along the measured motion (q̇ = v[cos θ, sin θ], θ̇ = ω)
        qdot = col(v) * np.column_stack([np.cos(th), np.sin(th)])

        def shifted(sign: float) -> tuple[np.ndarray, np.ndarray]:
            dlt = sign * DELTA
            rs = (q_d + dlt * dp_d, dp_d + dlt * ddp_d, ddp_d + dlt * d3p_d, d3p_d)
            aw, _, av, _, _ = self.alpha_omega(q + dlt * qdot, th + dlt * w, rs, scene.others + dlt * scene.others_vel,
                                               scene.others_vel, scene, gains, a_th)
            return av, aw

        (av_hi, aw_hi), (av_lo, aw_lo) = shifted(+1.0), shifted(-1.0)
        a_v_dot = (av_hi - av_lo) / (2 * DELTA)
        a_w_dot = (aw_hi - aw_lo) / (2 * DELTA)

        # χ_i = Ω_iᵀ Δ̄_2 − θ_e (∂α_θ/∂q_i) Δ̄_2
        d2 = np.column_stack([np.cos(th), np.sin(th)])
        hi = self.alpha(q + DELTA * d2, q_d, dp_d, scene.others, scene, gains)[0]
        lo = self.alpha(q - DELTA * d2, q_d, dp_d, scene.others, scene, gains)[0]
        dath_dq = wrap(hi - lo) / (2 * DELTA)
        chi = np.sum(Om * d2, axis=1) - th_e * dath_dq

        # torque law with adaptive compensation
        r, b = p.wheel_radius, p.half_track
        eta_e = np.column_stack([v - a_v, w - a_w])
        Phi = np.zeros((n, 2, 4))
        Phi[:, 0, 0] = a_v_dot
        Phi[:, 0, 2] = -w * w
        Phi[:, 0, 3] = 2 * v / r**2
        Phi[:, 1, 1] = a_w_dot
        Phi[:, 1, 2] = v * w
        Phi[:, 1, 3] = 2 * b**2 * w / r**2
        L = np.column_stack([gains["k2"] * self.theta0[0], gains["k2"] * self.theta0[1]])
        body = np.einsum("nij,nj->ni", Phi, st.theta_hat) - L * eta_e - np.column_stack([chi, th_e])
        tau = body @ self.T  # Tᵀ applied row-wise
        gamma = gains["k3"][:, None] * self.theta0[None, :] ** 2
        st.theta_hat = np.maximum(st.theta_hat - min(dt, MAX_ADAPT_STEP) * gamma * np.einsum("nij,ni->nj", Phi, eta_e),
                                  0.05 * self.theta0[None, :])

        theta_d = np.arctan2(dp_d[:, 1], dp_d[:, 0])
        e = q_d - q
        z = np.zeros(n, dtype=bool)
        return ControlOutput("torque", tau, np.column_stack([a_v, a_w]), np.column_stack([q_d, theta_d]),
                             np.linalg.norm(e, axis=1), wrap(theta_d - th), z, z, z)
