"""The kinematic body (the seed's unicycle) and payloads: exact kinematics, the same safety functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.protocol.errors import ScenarioError
from mechalab.protocol.scenario import parse_scenario
from mechalab.services.robot_agent.do import nominal_theta
from mechalab.services.robot_agent.firmware import Mode, Status
from mechalab.services.robot_agent.params import MTV3
from mechalab.services.robot_agent.plant import FleetPlant

ARENA = (-20.0, -20.0, 20.0, 20.0)


@settings(max_examples=30, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-math.pi, math.pi))
def test_the_body_moves_along_the_arc_of_the_commanded_wheel_speeds(wl: float, wr: float, th0: float) -> None:
    """Constant wheel speeds for 0.5 s: the pose is the unicycle's closed-form arc (to rounding)."""
    pl = FleetPlant(np.array([[0.0, 0.0, th0]]), ARENA, kinematic=True)
    for k in range(50):  # a command every 10 ms, ahead of the 200 ms watchdog
        pl.fw.command(0, k + 1, Mode.VELOCITY, wl, wr, pl.t)
        pl.advance(10)
    r, b = MTV3.wheel_radius, MTV3.half_track
    v, w = r * (wl + wr) / 2, r * (wr - wl) / (2 * b)
    T = 0.5
    if abs(w) > 1e-9:
        x, y = v / w * (math.sin(th0 + w * T) - math.sin(th0)), -v / w * (math.cos(th0 + w * T) - math.cos(th0))
    else:
        x, y = v * T * math.cos(th0), v * T * math.sin(th0)
    assert pl.x[0, 0] == pytest.approx(x, abs=1e-9) and pl.x[0, 1] == pytest.approx(y, abs=1e-9)
    assert pl.x[0, 2] == pytest.approx(th0 + w * T, abs=1e-9)
    assert pl.body_velocity()[0] == pytest.approx([v, w], abs=1e-12)  # no spin-up: velocities are the commands


def test_the_watchdog_and_torque_commands_stop_a_kinematic_body_at_once() -> None:
    pl = FleetPlant(np.array([[0.0, 0.0, 0.0]]), ARENA, kinematic=True)
    pl.fw.command(0, 1, Mode.VELOCITY, 20.0, 20.0, pl.t)
    pl.advance(100)
    assert pl.body_velocity()[0, 0] == pytest.approx(0.5)
    pl.advance(150)  # 250 ms after the command: the 200 ms watchdog braked
    assert pl.body_velocity()[0, 0] == 0.0 and pl.fw.status[0] & Status.WATCHDOG
    x = pl.x[0, 0]
    pl.fw.command(0, 2, Mode.TORQUE, 0.1, 0.1, pl.t)  # no torque input on a unicycle
    pl.advance(50)
    assert pl.x[0, 0] == x and np.all(pl.tau == 0.0)


def test_a_payload_changes_the_true_body_and_keeps_the_offset_moment() -> None:
    heavy = MTV3.with_payload(0.8)
    assert heavy.mass == pytest.approx(MTV3.mass + 0.8)
    assert heavy.body_mass * heavy.com_offset == pytest.approx(MTV3.body_mass * MTV3.com_offset)
    assert heavy.inertia == pytest.approx(MTV3.inertia + 0.5 * 0.8 * MTV3.PAYLOAD_RADIUS**2)
    assert nominal_theta(heavy)[0] > nominal_theta(MTV3)[0]
    with pytest.raises(ValueError, match="payload"):
        MTV3.with_payload(-1.0)
    # the same torque accelerates the heavier robot less
    pls = FleetPlant(np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), ARENA, payload=[0.0, 0.8])
    pls.fw.command([0, 1], 1, Mode.TORQUE, 0.05, 0.05, pls.t)
    pls.advance(50)
    v = pls.body_velocity()[:, 0]
    assert v[1] < v[0] * 0.75


def test_torque_controllers_are_refused_on_kinematic_bodies() -> None:
    base = {"name": "k", "duration": 5, "plant": "kinematic", "reference": {"kind": "circle"}}
    for ctl in ("vfo_dyn", "do"):
        with pytest.raises(ScenarioError, match=f"controller {ctl} commands wheel torques"):
            parse_scenario({**base, "robots": [{"id": 1, "pose": [0, 0, 0], "controller": ctl}]})
    parse_scenario({**base, "robots": [{"id": 1, "pose": [0, 0, 0], "controller": "vfo_apf"}]})
