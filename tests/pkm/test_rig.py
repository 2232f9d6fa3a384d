"""The whole rig in simulated time: static tracking of a carried ball at up to 1 m/s (error in mm),
hit success rate and the paddle velocity at impact over many served balls, the guard keeping the
robot in the safe set whatever the ball does, model error, and the loop rates achieved."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.protocol.messages import PkmCommand
from mechalab.services.pkm.camera import R_CW
from mechalab.services.pkm.dynamics import PkmParams
from mechalab.services.pkm.kinematics import KAPPA_MIN, WS_RADIUS, WS_Z, condition_index
from mechalab.services.pkm.node import command, state_of
from mechalab.services.pkm.rig import CAMERA_HZ, JOINT_DT, PkmRig
from mechalab.services.pkm.study import track


@pytest.mark.parametrize(("speed", "axis", "median", "worst"), [(0.0, "circle", 3.0, 8.0), (0.5, "circle", 3.0, 8.0),
                                                               (1.0, "circle", 5.0, 12.0), (1.0, "x", 5.0, 12.0)])
def test_static_tracking_of_a_carried_ball(speed: float, axis: str, median: float, worst: float) -> None:
    r = track(speed, axis)
    print(f"track {axis} at {speed} m/s: error median {r['median_mm']:.2f} rms {r['rms_mm']:.2f} max "
          f"{r['max_mm']:.2f} mm; joint loop tracks the plan to {r['joint_mm']:.2f} mm")
    assert r["median_mm"] < median and r["max_mm"] < worst
    assert r["joint_mm"] < 1.0 and r["guard"] == 0 and r["saturated"] == 0


def test_tracking_with_a_20_percent_wrong_dynamic_model() -> None:
    r = track(1.0, plant_params=PkmParams().scaled(1.20))
    print(f"plant 20 % heavier than the model: error median {r['median_mm']:.2f} max {r['max_mm']:.2f} mm, "
          f"joint {r['joint_mm']:.2f} mm")
    assert r["median_mm"] < 5.0 and r["joint_mm"] < 1.5


@pytest.mark.parametrize("seed", [0, 1])
def test_hit_rate_and_paddle_velocity_over_served_balls(seed: int) -> None:
    n = 25
    rig = PkmRig(seed=seed)
    rig.step(200)
    rig.set_mode("hit")
    rig.serve(n, 2.2)
    while rig.t < n * 2.2 + 0.5:
        rig.step(40)
    outcomes = [r.outcome for r in rig.records]
    assert len(outcomes) == n and rig.served == n  # one outcome per ball
    hits = [r for r in rig.records if r.outcome == "hit"]
    dv = np.array([np.linalg.norm(r.paddle_velocity - r.desired_paddle_velocity) for r in hits])
    want = np.array([np.linalg.norm(r.desired_paddle_velocity) for r in hits])
    rel = np.array([np.linalg.norm(r.relative - r.desired_relative) for r in hits])
    print(f"seed {seed}: {len(hits)}/{n} hit; |v_paddle − v_wanted| median {np.median(dv):.3f} m/s, p90 "
          f"{np.percentile(dv, 90):.3f}, max {dv.max():.3f} (wanted speed median {np.median(want):.2f} m/s); relative "
          f"velocity error median {np.median(rel):.3f} m/s; offset from the paddle centre median "
          f"{np.median([r.offset for r in hits]) * 1e3:.1f} mm")
    assert len(hits) >= 0.9 * n
    assert np.median(dv) < 0.15 and np.percentile(dv, 90) < 0.5
    assert rig.saturated == 0


def test_hit_with_a_chosen_relative_velocity() -> None:
    """The dynamic case's point: the relative velocity at impact is the one asked for."""
    want = R_CW @ np.array([0.3, 0.0, 1.3])  # ball closing at 1.3 m/s, the paddle 0.3 m/s slower along x
    rig = PkmRig(seed=4)
    rig.step(200)
    rig.set_mode("hit", dp_hit=want)
    rig.serve(8, 2.2)
    while rig.t < 8 * 2.2 + 0.5:
        rig.step(40)
    hits = [r for r in rig.records if r.outcome == "hit"]
    rel = np.array([r.relative for r in hits])
    print(f"{len(hits)}/8 hit ({[r.outcome for r in rig.records]}); relative velocity at impact median "
          f"{np.round(np.median(rel, axis=0), 2)} "
          f"(wanted {np.round(want, 2)}) m/s, camera frame")
    assert len(hits) >= 7
    assert np.linalg.norm(np.median(rel, axis=0) - want) < 0.2


@settings(max_examples=12, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3), st.floats(0.1, 0.45), st.floats(0.3, 1.5),
       st.sampled_from(["circle", "x", "y"]), st.floats(0.2, 0.6))
def test_guard_keeps_the_robot_in_the_safe_set(cx: float, cy: float, radius: float, speed: float, axis: str,
                                               depth: float) -> None:
    """Whatever path the ball takes — far out of the workspace included — the end effector never
    leaves the bounded workspace and never gets near a singularity."""
    rig = PkmRig(seed=2)
    rig.step(100)
    rig.set_mode("track")
    rig.carry(speed, radius, axis, depth)
    rig.ball.path["cx"] += cx
    rig.ball.path["cy"] += cy
    worst_r, worst_z, worst_k = 0.0, 0.0, 1.0
    while rig.t < 2.5:
        rig.step(20)
        p, _ = rig.ee()
        worst_r = max(worst_r, float(np.hypot(p[0], p[1])) - WS_RADIUS)
        worst_z = max(worst_z, WS_Z[0] - p[2], p[2] - WS_Z[1])
        worst_k = min(worst_k, condition_index(p))
    assert worst_r < 0.005 and worst_z < 0.005 and worst_k > KAPPA_MIN - 0.03, (worst_r, worst_z, worst_k)


def test_loop_rates_achieved() -> None:
    rig = PkmRig()
    rig.step(round(3.0 / JOINT_DT))
    assert rig.ticks / rig.t == pytest.approx(1 / JOINT_DT, rel=1e-9)
    assert rig.visual_ticks / rig.t == pytest.approx(CAMERA_HZ, rel=0.005)
    assert rig.frames == rig.visual_ticks
    st_ = state_of(rig)
    print(f"rates in rig time: joint {st_.joint_hz:.1f} Hz, visual {st_.visual_hz:.2f} Hz")


def test_console_commands_on_the_rig() -> None:
    rig = PkmRig()
    assert command(rig, PkmCommand(cmd_id=1, action="serve", params={"path": 1, "speed": 0.5})) == (True, "")
    assert rig.ball.mode == "path"
    assert command(rig, PkmCommand(cmd_id=2, action="track", target=[0.0, 0.0, 0.3], params={"n": 6}))[0]
    assert rig.mode == "track" and rig.ctrl.n == 6 and np.allclose(rig.target, [0, 0, 0.3])
    assert command(rig, PkmCommand(cmd_id=16, action="track", params={"estimator": 1.0}))[0]
    assert rig.estimator == "linear" and type(rig.filter).__name__ == "LinearPredictor"
    assert command(rig, PkmCommand(cmd_id=17, action="track", params={"estimator": 2.0})) == (
        False, "estimator = 2: 0 (kalman) or 1 (linear), with track or hit")
    assert command(rig, PkmCommand(cmd_id=18, action="home", params={"estimator": 0.0})) == (
        False, "estimator: only with track or hit, not home")
    refused = command(rig, PkmCommand(cmd_id=3, action="track", params={"n": 0.1}))
    assert refused == (False, "n = 0.1 outside [1, 100] periods")
    assert command(rig, PkmCommand(cmd_id=4, action="serve", params={"count": 0}))[0] is False
    assert command(rig, PkmCommand(cmd_id=5, action="hit", velocity=[0.0, 0.0, -2.0]))[0]
    assert rig.mode == "hit" and np.allclose(rig.dp_hit, [0, 0, -2.0])
    assert command(rig, PkmCommand(cmd_id=6, action="stop"))[0] and rig.mode == "stopped"
    rig.step(2000)
    _p0, v0 = rig.ee()
    assert np.linalg.norm(v0) < 1e-3  # stopped: it holds still
    assert command(rig, PkmCommand(cmd_id=7, action="home"))[0] and rig.mode == "home"


def test_the_services_idle_rig_brakes_and_costs_nothing_until_asked() -> None:
    """Idle, no ball: after BRAKE_AFTER settled the service's rig brakes (joints held, loops off);
    any command that needs motion releases it, and it serves and hits as an unbraked rig does."""
    from mechalab.services.pkm.rig import BRAKE_AFTER

    rig = PkmRig(brake_when_idle=True)
    per_tick = round(1.0 / (50 * JOINT_DT))
    while not rig.braked:
        rig.step(per_tick)
        assert rig.t < BRAKE_AFTER + 1.0, "settled at home, it must brake"
    assert rig.t >= BRAKE_AFTER and not rig.plant.dq.any()
    q, ticks, frames = rig.plant.q.copy(), rig.ticks, rig.frames
    rig.step(round(5.0 / JOINT_DT))
    assert np.array_equal(rig.plant.q, q) and (rig.ticks, rig.frames) == (ticks, frames)  # nothing ran
    assert state_of(rig).mode == "braked"
    assert command(rig, PkmCommand(cmd_id=1, action="hit", velocity=[0.0, 0.0, -2.0]))[0]
    assert command(rig, PkmCommand(cmd_id=2, action="serve", params={"count": 1}))[0]
    rig.step(per_tick)
    assert not rig.braked and rig.ticks > ticks
    while not rig.records:
        rig.step(per_tick)
        assert rig.t < 20.0
    assert rig.records[-1].outcome == "hit"
    assert not PkmRig().braked  # offline rigs never brake by themselves
