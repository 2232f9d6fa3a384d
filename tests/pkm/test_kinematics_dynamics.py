"""The Delta PKM's kinematics and dynamics: IK∘FK identity over the workspace, the analytic
Jacobian and acceleration bias against finite differences, the condition index and the guard's
safe set, the Lagrange-multiplier inverse dynamics against the virtual-work form and the forward
dynamics, and energy conservation of the plant."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.services.pkm.dynamics import (
    GRAVITY,
    P_IARM,
    P_MPLAT,
    PkmParams,
    forward_dynamics,
    inverse_dynamics,
    rk4_step,
)
from mechalab.services.pkm.kinematics import (
    HOME,
    KAPPA_MIN,
    WS_RADIUS,
    WS_Z,
    accel_bias,
    condition_index,
    fk,
    ik,
    in_workspace,
    jacobian,
    safe,
)

P = PkmParams().pack()
ws_point = st.tuples(st.floats(0.0, WS_RADIUS), st.floats(0.0, 2 * math.pi), st.floats(*WS_Z)).map(
    lambda t: np.array([t[0] * math.cos(t[1]), t[0] * math.sin(t[1]), t[2]]))
vec3 = st.tuples(*[st.floats(-3.0, 3.0)] * 3).map(np.array)


def _ik(p: np.ndarray) -> np.ndarray:
    q = np.empty(3)
    assert ik(p, q), p
    return q


def _fk(q: np.ndarray) -> np.ndarray:
    p = np.empty(3)
    assert fk(q, p), q
    return p


def test_ik_fk_identity_on_a_workspace_grid() -> None:
    worst = 0.0
    n = 0
    for r in np.linspace(0, WS_RADIUS, 6):
        for a in np.linspace(0, 2 * math.pi, 12, endpoint=False):
            for z in np.linspace(*WS_Z, 8):
                p = np.array([r * math.cos(a), r * math.sin(a), z])
                worst = max(worst, float(np.linalg.norm(_fk(_ik(p)) - p)))
                n += 1
    print(f"IK∘FK over {n} workspace points: worst {worst:.2e} m")
    assert worst < 1e-10


@settings(max_examples=200, deadline=None)
@given(ws_point)
def test_fk_ik_round_trip_and_elbows_out(p: np.ndarray) -> None:
    q = _ik(p)
    assert np.allclose(_fk(q), p, atol=1e-10)
    assert np.allclose(_ik(_fk(q)), q, atol=1e-9)
    assert np.all((q > -math.pi / 2) & (q < 0.6 * math.pi))  # the elbows-out branch (the other is near π)


def test_out_of_reach_is_refused() -> None:
    q = np.empty(3)
    assert not ik(np.array([0.0, 0.0, -1.2]), q)  # a + b = 1.0 m: below the reach
    assert not ik(np.array([0.9, 0.0, -0.5]), q)


@settings(max_examples=100, deadline=None)
@given(ws_point)
def test_jacobian_against_finite_differences(p: np.ndarray) -> None:
    q = _ik(p)
    J = np.empty((3, 3))
    assert jacobian(p, q, J)
    h = 1e-6
    Jn = np.column_stack([(_fk(q + h * e) - _fk(q - h * e)) / (2 * h) for e in np.eye(3)])
    assert np.allclose(J, Jn, atol=1e-7 * max(1.0, np.abs(J).max()))


@settings(max_examples=100, deadline=None)
@given(ws_point, vec3)
def test_acceleration_bias_against_finite_differences(p: np.ndarray, dq: np.ndarray) -> None:
    """p̈ = J θ̈ + w: with θ̈ = 0, w is d/dt (J θ̇) along θ(t) = θ + θ̇ t."""
    q = _ik(p)
    J = np.empty((3, 3))
    jacobian(p, q, J)
    w = np.empty(3)
    assert accel_bias(p, q, dq, J @ dq, w)
    h = 1e-5
    pp, pm = _fk(q + h * dq), _fk(q - h * dq)
    w_fd = (pp - 2 * p + pm) / h ** 2
    assert np.allclose(w, w_fd, atol=2e-3 * max(1.0, np.abs(w).max()))


def test_condition_index_and_the_safe_set() -> None:
    k_home = condition_index(HOME)
    assert 0.4 < k_home <= 1.0
    # toward the reach limit (arms and forearms aligned) the index falls to 0
    ks = [condition_index(np.array([0.0, 0.0, z])) for z in (-0.8, -0.9, -0.95, -0.98, -0.988)]
    assert all(a > b for a, b in itertools.pairwise(ks)) and ks[-1] < 0.13  # √ of the distance to full extension
    assert condition_index(np.array([0.0, 0.0, -1.2])) == 0.0  # out of reach
    assert safe(HOME)
    assert not in_workspace(np.array([WS_RADIUS + 0.01, 0.0, -0.7])) and not safe(np.array([0.0, 0.0, -0.5]))
    # inside the cylinder but near the singular lower rim: the guard's index bound refuses it
    rim = np.array([WS_RADIUS, 0.0, WS_Z[0]])
    assert in_workspace(rim) and condition_index(rim) < KAPPA_MIN and not safe(rim)


@settings(max_examples=100, deadline=None)
@given(ws_point, vec3, vec3, vec3)
def test_lagrange_inverse_dynamics_matches_virtual_work_and_forward_dynamics(
        p: np.ndarray, dq: np.ndarray, ddq: np.ndarray, f: np.ndarray) -> None:
    q = _ik(p)
    tau, lam = np.empty(3), np.empty(3)
    assert inverse_dynamics(q, dq, ddq, P, f, tau, lam)
    # virtual work: τ = I θ̈ + G + f_fric + Jᵀ(M (p̈ − g) − F), p̈ = J θ̈ + w
    J = np.empty((3, 3))
    jacobian(p, q, J)
    w = np.empty(3)
    accel_bias(p, q, dq, J @ dq, w)
    ddp = J @ ddq + w
    pp = PkmParams()
    garm = pp.arm_mass * pp.arm_com + 0.5 * pp.forearm_mass * 0.30
    joint = -garm * GRAVITY * np.cos(q) + pp.viscous * dq + pp.coulomb * np.tanh(dq / 0.05)
    vw = P[P_IARM] * ddq + joint + J.T @ (P[P_MPLAT] * (ddp + np.array([0.0, 0.0, GRAVITY])) - f)
    assert np.allclose(tau, vw, rtol=1e-9, atol=1e-9)
    back = np.empty(3)
    assert forward_dynamics(q, dq, tau, P, f, back)
    assert np.allclose(back, ddq, rtol=1e-8, atol=1e-8)


def test_static_holding_by_symmetry() -> None:
    """At the symmetric home pose each leg carries a third of the platform's weight along its
    forearm: λ from the platform equations and τ by hand agree."""
    q = _ik(HOME)
    tau, lam = np.empty(3), np.empty(3)
    inverse_dynamics(q, np.zeros(3), np.zeros(3), P, np.zeros(3), tau, lam)
    assert np.allclose(tau, tau[0]) and np.allclose(lam, lam[0])
    # 2 λ s_z = M g / 3 per leg (s the forearm vector); τ = G + 2λ Bd with Bd = a s·u'
    th = q[0]
    s = HOME + (0.05 - 0.20) * np.array([1.0, 0, 0]) - 0.30 * np.array([math.cos(th), 0, -math.sin(th)])
    lam_hand = P[P_MPLAT] * GRAVITY / 3 / (2 * s[2])
    assert lam[0] == pytest.approx(lam_hand, rel=1e-12)
    bd = 0.30 * (s @ np.array([-math.sin(th), 0, -math.cos(th)]))
    pp = PkmParams()
    g_arm = (pp.arm_mass * pp.arm_com + 0.5 * pp.forearm_mass * 0.30) * GRAVITY
    assert tau[0] == pytest.approx(-g_arm * math.cos(th) + 2 * lam_hand * bd, rel=1e-12)
    print(f"holding torque at home {tau[0]:+.3f} N m per actuator, forearm force {2 * lam[0] * 0.7:+.2f} N")


def test_plant_conserves_energy_without_friction_and_torque() -> None:
    Pf = P.copy()
    Pf[3] = Pf[4] = 0.0
    x = np.r_[_ik(np.array([0.1, -0.05, -0.7])), [1.0, -1.0, 0.5]]

    def energy(x: np.ndarray) -> float:
        p = _fk(x[:3])
        J = np.empty((3, 3))
        jacobian(p, x[:3], J)
        v = J @ x[3:]
        pp = PkmParams()
        garm = pp.arm_mass * pp.arm_com + 0.5 * pp.forearm_mass * 0.30
        return float(0.5 * Pf[P_IARM] * x[3:] @ x[3:] + 0.5 * Pf[P_MPLAT] * v @ v + Pf[P_MPLAT] * GRAVITY * p[2]
                     - garm * GRAVITY * np.sin(x[:3]).sum())

    e0 = energy(x)
    for _ in range(400):  # 0.2 s of free motion at 0.5 ms
        assert rk4_step(x, np.zeros(3), Pf, np.zeros(3), 5e-4)
    drift = abs(energy(x) - e0)
    print(f"energy drift over 0.2 s of free motion: {drift:.1e} J")
    assert drift < 1e-9


@settings(max_examples=40, deadline=None)
@given(ws_point, vec3, vec3, vec3, vec3)
def test_the_joint_law_gives_the_error_dynamics_it_is_tuned_for(p: np.ndarray, dq: np.ndarray, e: np.ndarray,
                                                                 de: np.ndarray, ddq_d: np.ndarray) -> None:
    """The joint loop in the protocol: with the model right, the plant's joint acceleration under
    the law's torque is θ̈_d + K_d ė + K_p e (so ë + K_d ė + K_p e = 0, critically damped at ω_n)."""
    from mechalab.protocol.control import Controller
    from mechalab.services.pkm.dynamics import joint_rates
    from mechalab.services.pkm.joint import JointLaw

    law = JointLaw(P)
    assert isinstance(law, Controller) and law.kp == law.omega_n ** 2 and law.kd == 2 * law.omega_n
    q = _ik(p)
    e, de = 1e-3 * e, 1e-2 * de  # a small error: the reference stays inside the workspace
    state, tau = law.step(law.init(), (q, dq), (q + e, dq + de, ddq_d), 1 / 2000)
    assert state is None
    ddq = joint_rates(0.0, np.concatenate([q, dq]), (tau, np.zeros(3)), P)[3:]
    assert np.allclose(ddq, ddq_d + law.kd * de + law.kp * e, rtol=1e-7, atol=1e-6)
