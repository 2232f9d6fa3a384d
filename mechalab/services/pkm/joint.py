"""The 2 kHz joint loop: joint references from the planned end-effector motion, computed torque
through the Lagrange-multiplier inverse dynamics, plus PD (seed 002 §3.3: "classical
computed-torque controller plus a PD controller", Santibañez & Kelly 2001).

    θ_d = IK(p_d),  θ̇_d = J⁻¹ ṗ_d,  θ̈_d = J⁻¹ (p̈_d − w(θ_d, θ̇_d))
    τ = ID(θ, θ̇, θ̈_d + K_d (θ̇_d − θ̇) + K_p (θ_d − θ))

with the model's parameters (not the plant's). Gains (:class:`JointLaw`, frozen): ω_n = 2π·25 Hz,
critically damped: the error dynamics are ë + K_d ė + K_p e = 0 where the model is right.

:class:`JointLaw` is the law in the controller protocol (``init``/``step``, stateless); the rig's
2 kHz loop runs its compiled back end inside one call a period (:func:`joint_step`: encoders,
reference, law, plant step), with the law's gains as :meth:`JointLaw.kernel_gains`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.pkm.dynamics import actuated_step, ee_state, inverse_dynamics
from mechalab.services.pkm.kinematics import accel_bias, ik, jacobian, solve3
from mechalab.services.pkm.planner import segment_at

Obs = tuple[np.ndarray, np.ndarray]  # (θ, θ̇) measured
Ref = tuple[np.ndarray, np.ndarray, np.ndarray]  # (θ_d, θ̇_d, θ̈_d)


@dataclass(frozen=True)
class JointLaw:
    """Computed torque + PD on the joints (:class:`mechalab.protocol.control.Controller`),
    stateless: its state is ``None``; the observation (θ, θ̇), the reference (θ_d, θ̇_d, θ̈_d), the
    command the joint torques τ (zero where the model has no inverse dynamics). ``model`` is the
    controller's belief of the robot (``PkmParams.pack()``), not the plant's."""

    model: np.ndarray
    omega_n: float = 2.0 * math.pi * 25.0  # [rad/s] the error dynamics' natural frequency, critically damped

    @property
    def kp(self) -> float:
        return self.omega_n ** 2

    @property
    def kd(self) -> float:
        return 2.0 * self.omega_n

    def kernel_gains(self) -> np.ndarray:
        """(K_p, K_d), as the compiled loop takes them."""
        return np.array([self.kp, self.kd])

    def init(self, p: None = None) -> None:
        return None

    def step(self, state: None, obs: Obs, ref: Ref, dt: float) -> tuple[None, np.ndarray]:
        tau = np.empty(3)
        if not computed_torque(obs[0], obs[1], ref[0], ref[1], ref[2], self.model, self.kernel_gains(), tau):
            tau[:] = 0.0
        return None, tau


@njit(cache=True)
def joint_reference(p: np.ndarray, v: np.ndarray, a: np.ndarray, q: np.ndarray, dq: np.ndarray,
                    ddq: np.ndarray) -> bool:
    """Joint position, velocity, acceleration of the Cartesian reference (p, v, a)."""
    if not ik(p, q):
        return False
    J = np.empty((3, 3))
    if not jacobian(p, q, J):
        return False
    if not solve3(J, v, dq):
        return False
    w = np.empty(3)
    if not accel_bias(p, q, dq, v, w):
        return False
    return solve3(J, a - w, ddq)


@njit(cache=True)
def computed_torque(q: np.ndarray, dq: np.ndarray, qd: np.ndarray, dqd: np.ndarray, ddqd: np.ndarray,
                    model: np.ndarray, gains: np.ndarray, tau: np.ndarray) -> bool:
    ddq_ref = ddqd + gains[1] * (dqd - dq) + gains[0] * (qd - q)
    lam = np.empty(3)
    return inverse_dynamics(q, dq, ddq_ref, model, np.zeros(3), tau, lam)


# the rows of the joint loop's state (7, 3), written in place by joint_step (a packed array, not a
# tuple: numba types a tuple argument in Python, ~2 µs a call at 2 kHz)
L_Q, L_QPREV, L_DQ, L_QD, L_DQD, L_DDQD, L_TAU = range(7)  # encoders, the last, smoothed rate, reference, torque
L_ROWS = 7


@njit(cache=True)
def joint_step(t: float, dt: float, loop: np.ndarray, x: np.ndarray, P: np.ndarray, f_ext: np.ndarray,
               geometry: np.ndarray, drive: np.ndarray, seg: tuple[float, float, np.ndarray, np.ndarray, np.ndarray],
               model: np.ndarray, gains: np.ndarray, ee: np.ndarray) -> int:
    """One period of the joint loop at ``t``, in place: the encoders (resolution ``drive[1]``) of
    the plant's joint state ``x`` into ``loop[L_Q]`` (the last into ``L_QPREV``) and a 2-tap
    smoothed rate ``L_DQ``; the joint reference of the planned segment ``seg`` = (t0, T, p0, v0,
    amax) into ``L_QD``, ``L_DQD``, ``L_DDQD``, kept where the reference has no inverse kinematics;
    :class:`JointLaw`'s computed torque (the model's parameters, the law's ``gains``:
    :meth:`JointLaw.kernel_gains`), saturated at ±``drive[0]`` into ``L_TAU``; one RK4 step of the
    plant (``P``, external force ``f_ext``); the platform's position and velocity after it into
    ``ee`` (2, 3). Returns the flags of :func:`dynamics.actuated_step`. Compiled as one: the 2 kHz
    loop costs a call a period, not twenty."""
    q_meas, q_prev, dq_meas, qd, dqd, ddqd, tau = (loop[L_Q], loop[L_QPREV], loop[L_DQ], loop[L_QD], loop[L_DQD],
                                                   loop[L_DDQD], loop[L_TAU])
    tau_max, enc_res = drive[0], drive[1]
    for k in range(3):
        q_prev[k] = q_meas[k]
    q_meas[:] = np.round(x[:3] / enc_res) * enc_res
    dq_meas[:] = 0.5 * dq_meas + 0.5 * (q_meas - q_prev) / dt
    ref = np.empty((4, 3))
    segment_at(t, seg[0], seg[1], seg[2], seg[3], seg[4], ref)
    q_r, dq_r, ddq_r = np.empty(3), np.empty(3), np.empty(3)
    if joint_reference(ref[0], ref[1], ref[2], q_r, dq_r, ddq_r):
        qd[:] = q_r
        dqd[:] = dq_r
        ddqd[:] = ddq_r
    if not computed_torque(q_meas, dq_meas, qd, dqd, ddqd, model, gains, tau):
        tau[:] = 0.0
    flags = actuated_step(x, tau, tau_max, P, f_ext, dt)
    ee_state(x, geometry, ee[0], ee[1])
    return flags
