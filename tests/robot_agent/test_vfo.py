"""The VFO family: θ̇_a and θ̈_a from the model equal differences along the motion; convergence."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.protocol.gains import GAINS
from mechalab.services.robot_agent import vfo
from mechalab.services.robot_agent.params import MTV3
from mechalab.services.robot_agent.references import make_reference
from mechalab.services.robot_agent.vfo import ControlInput, Scene, Task, VFOLaw, VFOState, VFOTuning


def gains(n: int = 1, **kw: float) -> dict[str, np.ndarray]:
    g = {k: np.full(n, s.default) for k, s in GAINS.items()}
    for k, v in kw.items():
        g[k] = np.full(n, v)
    return g


LIM = {"v_max": np.full(1, 50.0), "w_max": np.full(1, 500.0)}  # no saturation: outputs are the laws
FAST = replace(MTV3, v_max=100.0)  # a model without the wheel speed limit, for the same reason


def step(law: VFOLaw, t: float, pose: np.ndarray, vel: np.ndarray, task: Task, scene: Scene,
         g: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    st_ = VFOState.new(1)
    st_.theta_a[:] = np.nan
    out = law.step(ControlInput(t, pose[None], vel[None]), task, scene, 0.02, g, LIM, st_)
    return out.u[0], law.aux[0].copy()


# the derivative checks need the smooth law: no ±π/2 kick, no saddle rotation, no freezing
SMOOTH = VFOTuning(ea_band=0.0, saddle_cos=-2.0, freeze_error=1e9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.floats(0.0, 30.0),
       st.booleans())
def test_theta_a_dot_equals_the_derivative_along_the_model(x: float, y: float, th: float, t: float,
                                                          with_apf: bool) -> None:
    """Kinematic VFO (+ APF against a moving neighbour and an obstacle): θ̇_a used in u_ω equals
    d/dt θ_a along q̇ = u_v [cos θ, sin θ], the reference and the neighbour's motion."""
    ref = make_reference("circle", {"radius": 0.8, "period": 20.0})
    task = Task(ref, np.zeros((1, 2)))
    law = VFOLaw(apf=with_apf, model=FAST, tuning=SMOOTH)
    g = gains(kp=1.3, ka=4.0)
    nb, nb_v = np.array([x + 0.3, y + 0.1]), np.array([0.1, -0.2])
    obstacles = np.array([[x - 0.05, y - 0.35, 0.05]])

    def scene(dt: float) -> Scene:
        return Scene((nb + nb_v * dt)[None, None], nb_v[None, None], np.ones((1, 1), bool),
                     obstacles if with_apf else np.zeros((0, 3)))

    pose = np.array([x, y, th])
    u, aux = step(law, t, pose, np.zeros(2), task, scene(0.0), g)
    if np.hypot(*(pose[:2] - ref.evaluate(np.array([t]))[0][0])) < 1e-3:
        return  # θ_a undefined at h = 0
    qdot = np.array([np.cos(th) * u[0], np.sin(th) * u[0], u[1]])
    h = 1e-6
    _, hi = step(law, t + h, pose + h * qdot, np.zeros(2), task, scene(h), g)
    _, lo = step(law, t - h, pose - h * qdot, np.zeros(2), task, scene(-h), g)
    fd = vfo.wrap(np.array([hi[0] - lo[0]]))[0] / (2 * h)
    assert aux[1] == pytest.approx(fd, rel=1e-4, abs=1e-4)
    assert u[1] == pytest.approx(4.0 * aux[3] + aux[1])  # u_ω = k_θ e_a + θ̇_a


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.5),
       st.floats(-1.0, 1.0), st.booleans())
def test_theta_a_ddot_equals_the_derivative_of_theta_a_dot(x: float, y: float, th: float, v: float, w: float,
                                                          with_apf: bool) -> None:
    """VFO with dynamics: θ̈_a equals d/dt θ̇_a along the motion with the commanded v̇ and the
    measured ω (what the model predicts the robot does next)."""
    ref = make_reference("lemniscate", {"a": 1.0, "b": 0.5, "period": 30.0})
    task = Task(ref, np.zeros((1, 2)))
    law = VFOLaw(apf=with_apf, dynamic=True, model=FAST, tuning=SMOOTH)
    g = gains(kp=1.0, ka=3.0, k1=10.0)
    scene = Scene(np.array([[[x + 0.35, y]]]), np.zeros((1, 1, 2)), np.ones((1, 1), bool),
                  np.array([[x, y - 0.4, 0.05]]) if with_apf else np.zeros((0, 3)))
    t = 3.0
    pose = np.array([x, y, th])
    vel = np.array([v, w])
    st_ = VFOState.new(1)
    out = law.step(ControlInput(t, pose[None], vel[None]), task, scene, 0.02, g, LIM, st_)
    aux = law.aux[0].copy()
    # the commanded body acceleration: v̇ = u̇_v + k_ω (u_v − v); recover it from the torques
    eta_dot = np.linalg.solve(law.M @ law.T_inv, out.wheels[0] - law.torques_rest(vel))
    qdot = np.array([np.cos(th) * v, np.sin(th) * v, w])
    h = 1e-6

    def theta_dot_at(s: float) -> float:
        p = pose + s * qdot + 0.5 * s * s * np.array([np.cos(th) * eta_dot[0] - np.sin(th) * v * w,
                                                       np.sin(th) * eta_dot[0] + np.cos(th) * v * w, 0.0])
        vv = vel + s * np.array([eta_dot[0], 0.0])
        st2 = VFOState.new(1)
        law.step(ControlInput(t + s, p[None], vv[None]), task, scene, 0.02, g, LIM, st2)
        return law.aux[0, 1]

    fd = (theta_dot_at(h) - theta_dot_at(-h)) / (2 * h)
    assert aux[2] == pytest.approx(fd, rel=2e-3, abs=2e-3)


@settings(max_examples=25, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.2, 1.2), st.floats(-np.pi, np.pi))
def test_vfo_converges_from_random_poses_on_the_unicycle(x: float, y: float, th: float) -> None:
    """The kinematic law alone (exact unicycle, 100 Hz): the error on a circle goes below 1 mm."""
    ref = make_reference("circle", {"radius": 1.0, "period": 20.0})
    law = VFOLaw(tuning=SMOOTH)
    g = gains(kp=1.0, ka=5.0)
    lim = {"v_max": np.full(1, 1.0), "w_max": np.full(1, 8.0)}
    st_ = VFOState.new(1)
    pose = np.array([[x, y, th]])
    dt = 0.01
    for k in range(3000):
        out = law.step(ControlInput(k * dt, pose, np.zeros((1, 2))), Task(ref, np.zeros((1, 2))), Scene(), dt, g,
                       lim, st_)
        v, w = out.u[0]
        # exact integration of the unicycle over dt
        if abs(w) > 1e-9:
            pose[0, 0] += v / w * (np.sin(pose[0, 2] + w * dt) - np.sin(pose[0, 2]))
            pose[0, 1] -= v / w * (np.cos(pose[0, 2] + w * dt) - np.cos(pose[0, 2]))
        else:
            pose[0, :2] += v * dt * np.array([np.cos(pose[0, 2]), np.sin(pose[0, 2])])
        pose[0, 2] += w * dt
    assert out.e_pos[0] < 1e-3
    assert abs(out.e_heading[0]) < 1e-2
