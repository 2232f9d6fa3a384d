"""The 2 kHz joint loop: joint references from the planned end-effector motion, computed torque
through the Lagrange-multiplier inverse dynamics, plus PD (seed 002 §3.3: "classical
computed-torque controller plus a PD controller", Santibañez & Kelly 2001).

    θ_d = IK(p_d),  θ̇_d = J⁻¹ ṗ_d,  θ̈_d = J⁻¹ (p̈_d − w(θ_d, θ̇_d))
    τ = ID(θ, θ̇, θ̈_d + K_d (θ̇_d − θ̇) + K_p (θ_d − θ))

with the model's parameters (not the plant's). Gains: ω_n = 2π·25 Hz, critically damped: the
error dynamics are ë + K_d ė + K_p e = 0 where the model is right.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.pkm.dynamics import inverse_dynamics
from services.pkm.kinematics import accel_bias, ik, jacobian, solve3

OMEGA_N = 2.0 * math.pi * 25.0  # [rad/s]
KP = OMEGA_N ** 2
KD = 2.0 * OMEGA_N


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
                    model: np.ndarray, tau: np.ndarray) -> bool:
    ddq_ref = ddqd + KD * (dqd - dq) + KP * (qd - q)
    lam = np.empty(3)
    return inverse_dynamics(q, dq, ddq_ref, model, np.zeros(3), tau, lam)
