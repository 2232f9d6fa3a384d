"""The jerk-limited planner (eqs 52–58) against its limits over random targets, the seed's Fig. 9
behaviour, the camera + detector's 3-D accuracy, the ball filter across the vision delay, and the
visual law's gain and joint-velocity limit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.services.pkm.ball import Ball, flight_path
from mechalab.services.pkm.camera import Camera, detect, to_camera
from mechalab.services.pkm.estimator import BallFilter
from mechalab.services.pkm.kinematics import HOME, ik, jacobian
from mechalab.services.pkm.planner import MAS, MJS, MVS, Planner
from mechalab.services.pkm.visual import Command, VisualController

T = 1.0 / 120.0
vec = st.tuples(*[st.floats(-1.0, 1.0)] * 3).map(np.array)


def _check_segment(seg, n: int = 64) -> tuple[float, float, float]:  # noqa: ANN001
    vmax = amax = jmax = 0.0
    for tau in np.linspace(0.0, 1.0, n):
        _p, v, a, j = seg.eval(seg.t0 + tau * seg.T)
        vmax, amax, jmax = max(vmax, float(np.linalg.norm(v))), max(amax, float(np.linalg.norm(a))), \
            max(jmax, float(np.linalg.norm(j)))
    return vmax, amax, jmax


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(vec, st.floats(0.0, 1.0)), min_size=1, max_size=12))
def test_planner_never_exceeds_mvs_mas_mjs(steps: list[tuple[np.ndarray, float]]) -> None:
    """Random targets up to 1 m away each period: speed, acceleration and jerk stay within the
    limits everywhere in every segment; acceleration and jerk are zero at both ends; position
    and velocity are continuous across segments."""
    pl = Planner()
    pl.reset(HOME, 0.0)
    t = 0.0
    prev_end = None
    for d, scale in steps:
        seg = pl.plan(t, HOME + d * scale, T)
        p0, v0, a0, j0 = seg.eval(t)
        if prev_end is not None:
            assert np.allclose(p0, prev_end[0], atol=1e-12) and np.allclose(v0, prev_end[1], atol=1e-12)
        assert np.allclose(a0, 0.0) and np.allclose(j0, 0.0)
        vmax, amax, jmax = _check_segment(seg)
        assert vmax <= MVS * (1 + 1e-9) and amax <= MAS * (1 + 1e-9) and jmax <= MJS * (1 + 1e-9)
        p1, v1, a1, j1 = seg.eval(t + T)
        assert np.allclose(a1, 0.0) and np.allclose(j1, 0.0)
        assert np.allclose(p1, seg.p_final) and np.allclose(v1, seg.v_final)  # eqs (57), (58)
        prev_end = (p1, v1)
        t += T


@settings(max_examples=100, deadline=None)
@given(vec, vec)
def test_planner_reaches_a_reachable_target_exactly(d: np.ndarray, v: np.ndarray) -> None:
    pl = Planner()
    pl.reset(HOME, 0.0)
    target = HOME + d * 0.004  # within MAS·T²/4 = 0.87 mm per axis... scaled into reach
    seg = pl.plan(0.0, target, T)
    if not seg.clipped:
        assert np.allclose(seg.p_final, target, atol=1e-12)


def test_fig9_a_target_beyond_the_limits_is_not_reached_but_the_limits_hold() -> None:
    """The seed's Fig. 9: a sequence of targets, the one that needs more than MAS is not reached
    in its segment; the next segments catch up; the limits are never exceeded."""
    pl = Planner()
    pl.reset(HOME, 0.0)
    steps = [0.0005, 0.001, 0.0015, 0.002, 0.008, 0.002, 0.001]  # [m] per period along x
    target = HOME.copy()
    reached = []
    for k, dx in enumerate(steps):
        target = target + np.array([dx, 0.0, 0.0])
        seg = pl.plan(k * T, target, T)
        vmax, amax, jmax = _check_segment(seg)
        assert vmax <= MVS and amax <= MAS * (1 + 1e-12) and jmax <= MJS * (1 + 1e-12)
        reached.append(not seg.clipped)
    print("targets reached per segment:", reached)
    assert reached[:4] == [True] * 4 and reached[4] is False


def test_camera_detection_accuracy() -> None:
    cam = Camera(seed=3)
    rng = np.random.default_rng(0)
    errs = {0.2: [], 0.35: [], 0.6: []}
    for z in errs:
        for _ in range(60):
            p = np.array([rng.uniform(-0.25, 0.25) * z, rng.uniform(-0.2, 0.2) * z, z])
            d = detect(cam.render(p))
            assert d is not None
            errs[z].append(d.p_cb - p)
    for z, e in errs.items():
        e = np.array(e)
        rms = np.sqrt((e ** 2).mean(axis=0)) * 1e3
        print(f"depth {z:.2f} m: RMS error x {rms[0]:.2f} y {rms[1]:.2f} z {rms[2]:.2f} mm")
        assert rms[:2].max() < 0.3 * z * 10 and rms[2] < 8.0 * (z / 0.35) ** 2  # lateral ≪ depth; depth ∝ z²
    assert detect(cam.render(None)) is None
    assert detect(cam.render(np.array([0.5, 0.0, 0.3]))) is None  # out of the field


def test_filter_predicts_across_the_vision_delay() -> None:
    """A ball in flight seen at 120 Hz with the detector's noise: after 10 frames the estimate
    predicted two frames ahead is within a few millimetres of the truth."""
    rng = np.random.default_rng(1)
    out = np.empty((121, 6))
    flight_path(np.array([-0.4, 0.0, -1.0]), np.array([2.0, 0.1, 1.5]), T, 120, out)
    f = BallFilter(ballistic=True)
    R = np.diag([1e-6, 1e-6, 1.6e-5])
    errs = []
    for k in range(40):
        f.update(k * T, out[k, :3] + rng.normal(0, [1e-3, 1e-3, 4e-3]), R)
        if k >= 10:
            p, _v = f.at((k + 2) * T)
            errs.append(np.linalg.norm(p - out[k + 2, :3]))
    print(f"2-frame prediction error: median {np.median(errs) * 1e3:.2f} mm, max {np.max(errs) * 1e3:.2f} mm")
    assert np.median(errs) < 3.5e-3 and np.max(errs) < 10e-3


def test_ball_bounces_like_the_ittf_drop() -> None:
    """Dropped from 305 mm the ball rises to ≈ 0.88² × 305 ≈ 236 mm (minus drag)."""
    from mechalab.services.pkm.ball import BALL_RADIUS, TABLE_Z

    b = Ball()
    b.serve(np.array([0.0, 0.0, TABLE_Z + BALL_RADIUS + 0.305]), np.zeros(3))
    top = -1.0
    bounced = False
    for _ in range(1600):
        b.step(5e-4, np.array([5.0, 5.0, 5.0]), np.zeros(3))
        bounced = bounced or b.bounces > 0
        if bounced:
            top = max(top, b.p[2] - TABLE_Z - BALL_RADIUS)
    print(f"bounce height from 305 mm: {top * 1e3:.0f} mm")
    assert 0.215 < top < 0.236


def _law(ctrl: VisualController, p_c: np.ndarray, p_b: np.ndarray, v_b: np.ndarray, p_star: np.ndarray,
         dp_star: np.ndarray, J: np.ndarray) -> Command:
    """The law's command for one visual period (its state is ``None``: it has none)."""
    state, cmd = ctrl.step(ctrl.init(), (p_c, p_b, v_b, J), (p_star, dp_star), ctrl.T)
    assert state is None
    return cmd


def test_visual_law_gain_and_joint_velocity_limit() -> None:
    q = np.empty(3)
    ik(HOME, q)
    J = np.empty((3, 3))
    jacobian(HOME, q, J)
    ctrl = VisualController(n=4.0)
    assert ctrl.lam0 == pytest.approx(1 / (4 * T))
    p_b = to_camera(np.zeros(3), np.zeros(3))  # placeholder, replaced below
    p_b = HOME + np.array([0.0, 0.0, -0.35])
    target = to_camera(p_b, HOME)
    # small error: full gain, v_c = v_b − λ Rᵀ e
    cmd = _law(ctrl, HOME, p_b + np.array([0.01, 0.0, 0.0]), np.array([0.3, 0, 0]), target, np.zeros(3), J)
    assert cmd.lam == pytest.approx(ctrl.lam0) and not cmd.limited
    assert np.allclose(cmd.v, [0.3 + ctrl.lam0 * 0.01, 0, 0])
    # large error: λ lowered so that no joint exceeds its velocity limit
    cmd = _law(ctrl, HOME, p_b + np.array([0.4, 0.3, 0.0]), np.zeros(3), target, np.zeros(3), J)
    dq = np.linalg.solve(J, cmd.v)
    assert cmd.limited and cmd.lam < ctrl.lam0 and np.abs(dq).max() <= ctrl.margin * ctrl.dq_max + 1e-9
    # a kinematic closed loop with the full gain: the error falls as e^{−λt}
    p_c, e0 = HOME.copy(), None
    for _ in range(12):
        c = _law(ctrl, p_c, p_b, np.zeros(3), target + np.array([0.02, 0.0, 0.0]), np.zeros(3), J)
        e0 = e0 if e0 is not None else np.linalg.norm(c.error)
        p_c = p_c + c.v * T
    ratio = np.linalg.norm(c.error) / e0
    assert ratio == pytest.approx((1 - ctrl.lam0 * T) ** 11, rel=1e-6)
    assert (1 - ctrl.lam0 * T) ** 4 == pytest.approx(math.pow(0.75, 4))
