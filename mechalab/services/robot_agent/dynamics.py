"""Wheel-level dynamics of a differentially driven robot (REFERENCE §A).

    M̄ ω̇ + C̄(θ̇) ω + D ω + F_c(ω) = τ,      ω = [ω_L, ω_R] wheel speeds, τ wheel torques,

derived from the body dynamics with the centre of mass a distance d ahead of the axle
(Dhaouadi & Hatab 2013, Fierro & Lewis 1997):

    m v̇ − m_c d θ̇² = F,        I θ̈ + m_c d v θ̇ = N,        [v, θ̇] = T ω,   τ = Tᵀ[F, N]

so that M̄ = Tᵀ diag(m, I) T + I_w·1, C̄(θ̇) = Tᵀ [[0, −m_c d θ̇], [m_c d θ̇, 0]] T (skew-symmetric:
C̄ does no work), D viscous friction, F_c a tanh-smoothed Coulomb friction; G = 0 on the flat floor.

State per robot (7): x, y, θ, φ_L, φ_R (wheel angles, for the encoders), ω_L, ω_R.

The right-hand side and the RK4 step are scalar functions compiled with numba: the 1 kHz plant
of a whole fleet runs in one compiled loop (``mechalab/services/robot_agent/firmware.py``); their
``.py_func`` is the same model as plain Python, the per-robot baseline of ``bench/fleet_step.py``.
"""

from __future__ import annotations

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.params import RobotParams

__all__ = ["NX", "WheelDynamics", "pack", "plant_rates", "rates", "rhs", "rk4_step", "unicycle_step"]

NX = 7
X, Y, TH, PHL, PHR, WL, WR = range(NX)

# indices into the packed parameter vector P
(P_R, P_B, P_MI00, P_MI01, P_MI10, P_MI11, P_MCD, P_VISC, P_COUL, P_COULW, P_KT, P_KE, P_RA, P_IMAX,
 P_IEL, P_VFULL, P_VEMPTY, P_CAP, P_RINT, P_NP) = range(20)


def pack(p: RobotParams) -> np.ndarray:
    """The parameters the compiled kernels need, as one float64 vector."""
    T = p.T()
    M = T.T @ np.diag([p.mass, p.inertia]) @ T + p.wheel_inertia * np.eye(2)
    Mi = np.linalg.inv(M)
    P = np.zeros(P_NP)
    P[P_R], P[P_B] = p.wheel_radius, p.half_track
    P[P_MI00], P[P_MI01], P[P_MI10], P[P_MI11] = Mi[0, 0], Mi[0, 1], Mi[1, 0], Mi[1, 1]
    P[P_MCD] = p.body_mass * p.com_offset
    P[P_VISC], P[P_COUL], P[P_COULW] = p.viscous, p.coulomb, p.coulomb_speed
    P[P_KT], P[P_KE], P[P_RA], P[P_IMAX] = p.k_torque, p.k_emf, p.motor_resistance, p.current_limit
    P[P_IEL] = p.electronics_current
    P[P_VFULL], P[P_VEMPTY], P[P_CAP], P[P_RINT] = p.battery_full, p.battery_empty, p.battery_capacity, \
        p.battery_resistance
    return P


@njit(cache=True)
def rates(th: float, wl: float, wr: float, tau_l: float, tau_r: float, P: np.ndarray
          ) -> tuple[float, float, float, float, float, float, float]:
    """ẋ of one robot as a tuple: it depends on θ and the wheel speeds only (scalars, so that the
    RK4 stages stay in registers)."""
    r, b = P[P_R], P[P_B]
    v = r * (wl + wr) * 0.5
    w = r * (wr - wl) / (2.0 * b)
    # C̄ω = Tᵀ [−m_c d θ̇², m_c d v θ̇]
    mcd = P[P_MCD]
    cf = -mcd * w * w
    cn = mcd * v * w
    c_l = r * 0.5 * cf - r / (2.0 * b) * cn
    c_r = r * 0.5 * cf + r / (2.0 * b) * cn
    f_l = P[P_VISC] * wl + P[P_COUL] * np.tanh(wl / P[P_COULW])
    f_r = P[P_VISC] * wr + P[P_COUL] * np.tanh(wr / P[P_COULW])
    a_l = tau_l - c_l - f_l
    a_r = tau_r - c_r - f_r
    return (v * np.cos(th), v * np.sin(th), w, wl, wr, P[P_MI00] * a_l + P[P_MI01] * a_r,
            P[P_MI10] * a_l + P[P_MI11] * a_r)


@njit(cache=True)
def rhs(x: np.ndarray, tau_l: float, tau_r: float, P: np.ndarray, out: np.ndarray) -> None:
    """ẋ of one robot (7 states) under wheel torques ``tau_l``, ``tau_r``; written into ``out``."""
    k = rates(x[TH], x[WL], x[WR], tau_l, tau_r, P)
    for j in range(NX):
        out[j] = k[j]


def plant_rates(t: float, x: np.ndarray, u: tuple[float, float], P: np.ndarray) -> np.ndarray:
    """ẋ of one robot in the one convention ``f(t, x, u, p)`` (:mod:`mechalab.protocol.integrate`): ``x`` its
    7 states, ``u = (τ_L, τ_R)`` [N m], ``P`` the packed parameters. The 1 kHz loops run the
    compiled :func:`rk4_step`, its private back end (checked against ``mechalab.protocol.integrate.rk4`` on
    this function)."""
    out = np.empty(NX)
    rhs(np.ascontiguousarray(x, float), float(u[0]), float(u[1]), P, out)
    return out


@njit(cache=True)
def rk4_step(x: np.ndarray, tau_l: float, tau_r: float, dt: float, P: np.ndarray) -> None:
    """One RK4 step of one robot in place, torques held over ``dt``.  The stages need only θ and
    the wheel speeds (the right-hand side depends on nothing else); the arithmetic is the textbook
    step's, term for term."""
    th, wl, wr = x[TH], x[WL], x[WR]
    k1 = rates(th, wl, wr, tau_l, tau_r, P)
    h = 0.5 * dt
    k2 = rates(th + h * k1[TH], wl + h * k1[WL], wr + h * k1[WR], tau_l, tau_r, P)
    k3 = rates(th + h * k2[TH], wl + h * k2[WL], wr + h * k2[WR], tau_l, tau_r, P)
    k4 = rates(th + dt * k3[TH], wl + dt * k3[WL], wr + dt * k3[WR], tau_l, tau_r, P)
    c = dt / 6.0
    for j in range(NX):
        x[j] += c * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@njit(cache=True)
def unicycle_step(x: np.ndarray, dt: float, P: np.ndarray) -> None:
    """The kinematic body: the wheels at their speeds x[WL], x[WR] for ``dt``, the pose moved
    exactly along the arc of the unicycle ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω (v, ω constant)."""
    r, b = P[P_R], P[P_B]
    wl, wr = x[WL], x[WR]
    v = r * (wl + wr) * 0.5
    w = r * (wr - wl) / (2.0 * b)
    th = x[TH]
    if abs(w * dt) < 1e-9:
        x[X] += v * dt * np.cos(th + 0.5 * w * dt)
        x[Y] += v * dt * np.sin(th + 0.5 * w * dt)
    else:
        x[X] += v / w * (np.sin(th + w * dt) - np.sin(th))
        x[Y] -= v / w * (np.cos(th + w * dt) - np.cos(th))
    x[TH] = th + w * dt
    x[PHL] += wl * dt
    x[PHR] += wr * dt


class WheelDynamics:
    """The model's matrices and a vectorized ``f`` / ``rk4`` for tests and analysis."""

    def __init__(self, p: RobotParams) -> None:
        self.p = p
        self.T = p.T()
        self.M = self.T.T @ np.diag([p.mass, p.inertia]) @ self.T + p.wheel_inertia * np.eye(2)
        self.P = pack(p)

    def coriolis_matrix(self, theta_dot: float) -> np.ndarray:
        """C̄(θ̇), skew-symmetric."""
        a = self.p.body_mass * self.p.com_offset * theta_dot
        return self.T.T @ np.array([[0.0, -a], [a, 0.0]]) @ self.T

    def f(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """ẋ for states (N, 7) and wheel torques (N, 2)."""
        x = np.atleast_2d(x)
        tau = np.atleast_2d(tau)
        out = np.empty_like(x)
        for i in range(x.shape[0]):
            rhs(x[i], tau[i, 0], tau[i, 1], self.P, out[i])
        return out

    def rk4(self, x: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        x = np.array(np.atleast_2d(x), dtype=float)
        tau = np.atleast_2d(tau)
        for i in range(x.shape[0]):
            rk4_step(x[i], tau[i, 0], tau[i, 1], dt, self.P)
        return x

    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        om = np.atleast_2d(x)[:, WL:WR + 1]
        return 0.5 * np.einsum("ni,ij,nj->n", om, self.M, om)
