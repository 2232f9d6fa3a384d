"""Rigid-body dynamics of the Delta PKM by Lagrange multipliers (seed 002 eqs 44–51, REFERENCE §C).

Generalised coordinates (p, θ) ∈ R⁶ with the three closure constraints Γ_k = s_k·s_k − b² = 0
(``kinematics``). As in the seed, each forearm pair is lumped half at the elbow, half at the
platform; the arm carries the motor's reflected inertia. The Lagrange equations with
multipliers λ_k are

    platform (j = 1..3):   M_p (p̈ − g) − F = Σ_k λ_k ∂Γ_k/∂p = 2 Σ_k λ_k s_k          (50)
    actuators (k = 1..3):  I θ̈_k + G_k(θ_k) + f_k(θ̇_k) = τ_k + λ_k ∂Γ_k/∂θ_k,
                           ∂Γ_k/∂θ_k = −2a s_k·u_k' = −2 Bd_k                            (51)

so inverse dynamics solves (50) for λ (a 3×3 system, Aᵀ 2λ = M_p(p̈ − g) − F) and then reads τ
from (51). Eliminating λ with p̈ = J θ̈ + w gives the joint-space form the plant integrates:

    (I + M_p JᵀJ) θ̈ = τ − G − f − Jᵀ(M_p (w − g) − F),

and the test checks that both agree (they are the same equations, solved two ways).

Masses (the seed gives none; plausible for a carbon-arm Delta): arm 0.40 kg with its centre at
0.15 m, motor + gearbox reflected inertia 0.015 kg m², forearm pair 0.20 kg, platform with
paddle and camera 0.60 kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.pkm.calibration import ee_geom
from mechalab.services.pkm.kinematics import ARM, accel_bias, constraint_terms, fk, jacobian, matvec3, solve3

GRAVITY = 9.81  # [m/s²]
# packed parameter vector
P_IARM, P_GARM, P_MPLAT, P_VISC, P_COUL, P_N = range(6)
COULOMB_SPEED = 0.05  # [rad/s] tanh smoothing of Coulomb friction


@dataclass(frozen=True)
class PkmParams:
    arm_mass: float = 0.40  # [kg]
    arm_com: float = 0.15  # [m] arm centre of mass from the actuator axis
    motor_inertia: float = 0.015  # [kg m²] rotor + gearbox, reflected to the joint
    forearm_mass: float = 0.20  # [kg] one parallelogram (half at the elbow, half at the platform)
    platform_mass: float = 0.60  # [kg] platform, paddle, camera
    viscous: float = 0.02  # [N m s/rad]
    coulomb: float = 0.15  # [N m]
    tau_max: float = 40.0  # [N m] actuator limit
    dq_max: float = 15.0  # [rad/s] joint velocity limit

    def pack(self) -> np.ndarray:
        m_e = 0.5 * self.forearm_mass
        P = np.zeros(P_N)
        P[P_IARM] = self.motor_inertia + self.arm_mass * ARM ** 2 / 12.0 + self.arm_mass * self.arm_com ** 2 \
            + m_e * ARM ** 2
        P[P_GARM] = self.arm_mass * self.arm_com + m_e * ARM
        P[P_MPLAT] = self.platform_mass + 3.0 * m_e
        P[P_VISC], P[P_COUL] = self.viscous, self.coulomb
        return P

    def scaled(self, factor: float) -> PkmParams:
        """The same robot with every inertial parameter off by ``factor`` (a model-error case)."""
        return PkmParams(self.arm_mass * factor, self.arm_com, self.motor_inertia * factor, self.forearm_mass * factor,
                         self.platform_mass * factor, self.viscous, self.coulomb, self.tau_max, self.dq_max)


@njit(cache=True)
def _joint_terms(q: np.ndarray, dq: np.ndarray, P: np.ndarray, k: int) -> float:
    """G_k + f_k: gravity on the arm (V = −g_arm g sinθ) and friction."""
    return -P[P_GARM] * GRAVITY * math.cos(q[k]) + P[P_VISC] * dq[k] + P[P_COUL] * math.tanh(dq[k] / COULOMB_SPEED)


@njit(cache=True)
def _platform(q: np.ndarray, dq: np.ndarray, p: np.ndarray, J: np.ndarray, w: np.ndarray) -> bool:
    """Platform position p, Jacobian J and acceleration bias w at (q, dq) — both dynamics need them."""
    if not fk(q, p) or not jacobian(p, q, J):
        return False
    dp = np.empty(3)
    matvec3(J, dq, dp)
    return accel_bias(p, q, dq, dp, w)


@njit(cache=True)
def inverse_dynamics(q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, P: np.ndarray, f_ext: np.ndarray,
                     tau: np.ndarray, lam: np.ndarray) -> bool:
    """τ for joint accelerations ``ddq`` at state (q, dq), by the Lagrange multipliers ``lam``
    (written out too: they are the forearm forces /2b)."""
    p, J, w = np.empty(3), np.empty((3, 3)), np.empty(3)
    if not _platform(q, dq, p, J, w):
        return False
    ddp = np.empty(3)
    matvec3(J, ddq, ddp)
    ddp += w
    A = np.empty((3, 3))
    Bd = np.empty(3)
    constraint_terms(p, q, A, Bd)
    m = P[P_MPLAT]
    rhs = np.empty(3)
    rhs[0] = m * ddp[0] - f_ext[0]
    rhs[1] = m * ddp[1] - f_ext[1]
    rhs[2] = m * (ddp[2] + GRAVITY) - f_ext[2]
    two_lam = np.empty(3)
    if not solve3(A.T.copy(), rhs, two_lam):
        return False
    for k in range(3):
        lam[k] = 0.5 * two_lam[k]
        # τ_k = I θ̈_k + G_k + f_k − λ_k ∂Γ_k/∂θ_k = … + 2 λ_k Bd_k
        tau[k] = P[P_IARM] * ddq[k] + _joint_terms(q, dq, P, k) + two_lam[k] * Bd[k]
    return True


@njit(cache=True)
def forward_dynamics(q: np.ndarray, dq: np.ndarray, tau: np.ndarray, P: np.ndarray, f_ext: np.ndarray,
                     ddq: np.ndarray) -> bool:
    """θ̈ under torques ``tau`` (joint-space form of the same equations)."""
    p, J, w = np.empty(3), np.empty((3, 3)), np.empty(3)
    if not _platform(q, dq, p, J, w):
        return False
    m = P[P_MPLAT]
    Mj = np.empty((3, 3))  # m JᵀJ + I_arm
    for i in range(3):
        for j in range(3):
            Mj[i, j] = m * (J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j])
        Mj[i, i] += P[P_IARM]
    fp = np.empty(3)
    fp[0] = m * w[0] - f_ext[0]
    fp[1] = m * w[1] - f_ext[1]
    fp[2] = m * (w[2] + GRAVITY) - f_ext[2]
    jt = np.empty(3)
    matvec3(J, fp, jt, True)
    rhs = np.empty(3)
    for k in range(3):
        rhs[k] = tau[k] - _joint_terms(q, dq, P, k) - jt[k]
    return solve3(Mj, rhs, ddq)


def joint_rates(t: float, x: np.ndarray, u: tuple[np.ndarray, np.ndarray], P: np.ndarray) -> np.ndarray:
    """ẋ of the joint state ``x = (θ, θ̇)`` in the one convention ``f(t, x, u, p)``
    (:mod:`mechalab.protocol.integrate`): ``u = (τ, f_ext)``, the joint torques and the external force on
    the platform, ``P`` the packed parameters; NaN where the kinematics has no solution. The rig
    runs the compiled :func:`rk4_step`, its private back end (checked against
    ``mechalab.protocol.integrate.rk4`` on this function)."""
    tau, f_ext = u
    ddq = np.empty(3)
    if not forward_dynamics(x[:3].copy(), x[3:].copy(), np.asarray(tau, float), P, np.asarray(f_ext, float), ddq):
        return np.full(6, np.nan)
    return np.concatenate([x[3:], ddq])


@njit(cache=True)
def rk4_step(x: np.ndarray, tau: np.ndarray, P: np.ndarray, f_ext: np.ndarray, dt: float) -> bool:
    """One RK4 step of the joint state x = (θ, θ̇) in place, torques held over the step."""
    k1 = np.empty(6)
    k2 = np.empty(6)
    k3 = np.empty(6)
    k4 = np.empty(6)
    xs = np.empty(6)
    ddq = np.empty(3)
    ok = True
    for stage in range(4):
        if stage == 0:
            xs[:] = x
        elif stage == 1:
            xs[:] = x + 0.5 * dt * k1
        elif stage == 2:
            xs[:] = x + 0.5 * dt * k2
        else:
            xs[:] = x + dt * k3
        ok = ok and forward_dynamics(xs[:3], xs[3:], tau, P, f_ext, ddq)
        kk = k1 if stage == 0 else k2 if stage == 1 else k3 if stage == 2 else k4
        kk[:3] = xs[3:]
        kk[3:] = ddq
    if not ok:
        return False
    x += dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return True


SATURATED, BROKEN = 1, 2  # the flags of :func:`actuated_step`


@njit(cache=True)
def actuated_step(x: np.ndarray, tau: np.ndarray, tau_max: float, P: np.ndarray, f_ext: np.ndarray,
                  dt: float) -> int:
    """The actuators saturate ``tau`` at ±``tau_max`` (in place: it is then what they apply) and
    the joint state ``x`` takes one RK4 step under it. Returns the flags SATURATED (an actuator
    at its limit) and BROKEN (the forward kinematics failed: a singular configuration)."""
    flags = 0
    for k in range(3):
        tau[k] = min(max(tau[k], -tau_max), tau_max)
        if abs(tau[k]) >= tau_max:
            flags |= SATURATED
    if not rk4_step(x, tau, P, f_ext, dt):
        flags |= BROKEN
    return flags


@njit(cache=True)
def ee_state(x: np.ndarray, geometry: np.ndarray, p: np.ndarray, v: np.ndarray) -> bool:
    """Platform position ``p`` and velocity ``v`` (world frame) of the joint state x = (θ, θ̇): of
    the robot as built (``geometry``, calibration's parameters) or, when it is empty, as drawn."""
    if geometry.size:
        return ee_geom(x[:3], x[3:], geometry, p, v)
    ok = fk(x[:3], p)
    J = np.empty((3, 3))
    ok = jacobian(p, x[:3], J) and ok
    matvec3(J, x[3:], v)
    return ok


class PkmPlant:
    """The simulated robot: joint state (integrated at 0.5 ms with the torques its actuators
    saturate, :func:`actuated_step`), parameters, the robot as built, the external force."""

    def __init__(self, params: PkmParams | None = None, q0: np.ndarray | None = None,
                 geometry: np.ndarray | None = None) -> None:
        from mechalab.services.pkm.kinematics import HOME, ik

        self.params = params or PkmParams()
        self.geometry = geometry  # the robot as built (``calibration.Geometry.g``); None: the nominal one
        self.geometry_array = np.empty((0, 3)) if geometry is None else np.ascontiguousarray(geometry, float)
        self.P = self.params.pack()
        self.x = np.zeros(6)
        if q0 is None:
            q0 = np.empty(3)
            ik(HOME, q0)
        self.x[:3] = q0
        self.f_ext = np.zeros(3)
        self.t = 0.0
        self.broken = False  # forward kinematics failed (a singular configuration was reached)

    @property
    def q(self) -> np.ndarray:
        return self.x[:3]

    @property
    def dq(self) -> np.ndarray:
        return self.x[3:]

    def ee(self) -> tuple[np.ndarray, np.ndarray]:
        """Platform position and velocity (world frame), of the robot as built."""
        p, v = np.empty(3), np.empty(3)
        ee_state(self.x, self.geometry_array, p, v)
        return p, v

