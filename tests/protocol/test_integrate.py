"""The one integrator (``mechalab.protocol.integrate``): its order, its two state kinds, its step control,
and the compiled back ends of the robots', the pkm's and the swarm's plants against it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.protocol.integrate import BarrierCrossedError, StepControlled, rk4
from mechalab.services.heli.model import HeliPlant, RigParams, rates, stops
from mechalab.services.pkm.dynamics import PkmParams, joint_rates
from mechalab.services.pkm.dynamics import rk4_step as pkm_rk4_step
from mechalab.services.pkm.kinematics import ik
from mechalab.services.robot_agent.dynamics import pack, plant_rates
from mechalab.services.robot_agent.dynamics import rk4_step as robot_rk4_step
from mechalab.services.robot_agent.params import MTV3


def _oscillator(t: float, x, u, p):  # noqa: ANN001, ANN202  (array or tuple, as the state is)
    """ẍ = −ω² x + u sin t: time-varying, so a stage evaluated at the wrong time shows."""
    return (x[1], -p * p * x[0] + u * math.sin(t)) if isinstance(x, tuple) else \
        np.array([x[1], -p * p * x[0] + u * math.sin(t)])


def _exact(t: float, w: float = 2.0, u: float = 0.5) -> float:
    """x(t) of the oscillator from x(0) = 1, ẋ(0) = 0 (undetermined coefficients)."""
    a = u / (w * w - 1.0)
    return math.cos(w * t) + a * (math.sin(t) - math.sin(w * t) / w)


def _run(dt: float, tuple_state: bool) -> float:
    x = (1.0, 0.0) if tuple_state else np.array([1.0, 0.0])
    n = round(2.0 / dt)
    for k in range(n):
        x = rk4(_oscillator, k * dt, x, 0.5, 2.0, dt)
    return float(x[0])


def test_rk4_is_fourth_order_on_a_driven_oscillator() -> None:
    errs = [abs(_run(dt, False) - _exact(2.0)) for dt in (0.04, 0.02, 0.01)]
    ratios = [errs[0] / errs[1], errs[1] / errs[2]]
    assert all(14.0 < r < 18.0 for r in ratios), (errs, ratios)  # 2⁴ = 16


def test_a_tuple_state_takes_the_same_arithmetic_as_an_array() -> None:
    for dt in (0.04, 0.013):
        assert _run(dt, True) == _run(dt, False)  # bit for bit


def test_step_control_halves_a_step_that_would_collapse_a_margin() -> None:
    """ẋ = −k x, the margin x itself, k dt = 1: one nominal RK4 step takes x to 0.375 x (below half:
    rejected), so the steps are halved, grown back by 1.25 while accepted, and the state decays
    as the exponential does, every margin positive along the way."""
    k, dt = 10.0, 0.1
    f = lambda t, x, u, p: -p * x  # noqa: E731
    fixed = rk4(f, 0.0, np.array([1.0]), None, k, dt)
    assert fixed[0] < 0.5
    seen: list[float] = []

    def margins(x: np.ndarray) -> np.ndarray:
        seen.append(float(x[0]))
        return x.copy()

    sc = StepControlled(step=lambda x, h: rk4(f, 0.0, x, None, k, h), margins=margins, names=("x",), dt=dt)
    x = sc.advance(np.array([1.0]), 0.5)
    assert sc.rejected > 0 and sc.min_h < dt and sc.steps > 5
    assert min(seen) > 0 and x[0] == pytest.approx(math.exp(-k * 0.5), rel=2e-2)


def test_step_control_names_the_barrier_it_cannot_keep() -> None:
    """ẋ = −1 towards the barrier x > 0 at 0.1 m from it: every step that would cross it is halved,
    down to the floor, and the error names it."""
    sc = StepControlled(step=lambda x, h: x - h, margins=lambda x: np.array([1.0, x[0]]), names=("far", "wall"),
                        dt=0.05)
    with pytest.raises(BarrierCrossedError) as exc:
        sc.advance(np.array([0.1]), 1.0)
    assert exc.value.function == "wall" and 0.0 < exc.value.t < 0.1


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=7, max_size=7), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))
def test_the_robots_compiled_step_is_rk4_on_its_rates(x0: list[float], tau_l: float, tau_r: float) -> None:
    P = pack(MTV3)
    x = np.array(x0) * np.array([1.0, 1.0, math.pi, 10.0, 10.0, 30.0, 30.0])
    ref = rk4(plant_rates, 0.0, x, (tau_l, tau_r), P, 1e-3)
    robot_rk4_step(x, tau_l, tau_r, 1e-3, P)
    assert np.abs(x - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


def test_the_pkms_compiled_step_is_rk4_on_its_rates() -> None:
    P = PkmParams().pack()
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = np.empty(3)
        assert ik(rng.uniform([-0.1, -0.1, -0.75], [0.1, 0.1, -0.6]), q)
        x = np.r_[q, rng.uniform(-1.0, 1.0, 3)]
        tau, f_ext = rng.uniform(-2.0, 2.0, 3), rng.uniform(-1.0, 1.0, 3)
        ref = rk4(joint_rates, 0.0, x, (tau, f_ext), P, 5e-4)
        assert pkm_rk4_step(x, tau, P, f_ext, 5e-4)
        assert np.abs(x - ref).max() <= 1e-12 * max(1.0, np.abs(ref).max())


def test_the_heli_plant_is_rk4_on_its_rates_then_the_stops() -> None:
    plant = HeliPlant(coulomb_travel=0.05, gust=0.2)
    rp = RigParams.of(plant.physics, 0.05)
    x = plant.state.copy()
    for vf, vb in ((20.0, 5.0), (24.0, -3.0), (0.0, 0.0)):
        plant.step(vf, vb)
        x = stops(np.array(rk4(rates, 0.0, tuple(x.tolist()), (vf + vb, vf - vb, 0.2), rp, 1e-3)))
        assert np.array_equal(plant.state, x)
