"""Plant, motor and firmware of the MTV3: physics checks and the low-level safety functions."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.services.robot_agent.dynamics import WheelDynamics
from mechalab.services.robot_agent.firmware import Mode, Status
from mechalab.services.robot_agent.params import MTV3
from mechalab.services.robot_agent.plant import FleetPlant
from mechalab.services.robot_agent.sensors import ir_ranges

ARENA = (-2.0, -1.6, 2.0, 1.6)


def test_coriolis_is_skew_symmetric_and_energy_is_conserved_without_friction() -> None:
    p = replace(MTV3, viscous=0.0, coulomb=0.0)
    dyn = WheelDynamics(p)
    C = dyn.coriolis_matrix(1.7)
    assert np.allclose(C, -C.T)
    x = np.zeros((1, 7))
    x[0, 5:] = [12.0, 30.0]  # turning: the Coriolis term is active
    e0 = dyn.kinetic_energy(x)[0]
    for _ in range(2000):
        x = dyn.rk4(x, np.zeros((1, 2)), 1e-3)
    assert dyn.kinetic_energy(x)[0] == pytest.approx(e0, rel=1e-8)


def test_rk4_is_fourth_order() -> None:
    dyn = WheelDynamics(MTV3)
    x0 = np.array([[0.1, -0.2, 0.3, 0.0, 0.0, 10.0, 25.0]])
    tau = np.array([[0.05, -0.03]])

    def run(dt: float) -> np.ndarray:
        x = x0.copy()
        for _ in range(round(0.2 / dt)):
            x = dyn.rk4(x, tau, dt)
        return x

    ref = run(1e-4)
    e1, e2 = np.abs(run(4e-3) - ref).max(), np.abs(run(2e-3) - ref).max()
    assert 10 < e1 / e2 < 24  # 2^4 = 16


def test_reaches_top_speed_within_the_battery_and_current_limits() -> None:
    """Commanded to 1 m/s, the robot gets there (the 12 V battery has the headroom) in well under 1 s."""
    pl = FleetPlant(np.array([[-1.8, 0.0, 0.0]]), ARENA)
    w = MTV3.wheel_speed_max
    t_reach = None
    for k in range(150):
        pl.fw.command(0, k + 1, Mode.VELOCITY, w, w, pl.t)
        pl.step()
        if t_reach is None and pl.body_velocity()[0, 0] > 0.99 * MTV3.v_max:
            t_reach = pl.t
    v = pl.body_velocity()[0, 0]
    assert v == pytest.approx(MTV3.v_max, rel=0.01)
    assert t_reach is not None and 0.1 < t_reach < 0.6  # current-limited acceleration ~5 m/s²
    assert 11.5 < pl.v_bat[0] < MTV3.battery_full  # under load, not empty


def test_velocity_loop_tracks_a_turn() -> None:
    pl = FleetPlant(np.zeros((1, 3)), ARENA)
    target = np.array([0.3, 1.0])  # v [m/s], ω [rad/s]
    wheels = MTV3.T_inv() @ target
    for k in range(100):
        pl.fw.command(0, k + 1, Mode.VELOCITY, wheels[0], wheels[1], pl.t)
        pl.step()
    assert pl.body_velocity()[0] == pytest.approx(target, abs=2e-3)


def test_watchdog_stops_the_robot_200ms_after_the_last_command() -> None:
    pl = FleetPlant(np.zeros((1, 3)), ARENA)
    w = 0.5 / MTV3.wheel_radius
    for k in range(100):
        t_last = pl.t  # the time of the last valid command
        pl.fw.command(0, k + 1, Mode.VELOCITY, w, w, pl.t)
        pl.step()
    tripped_at = None
    stopped_at = None
    while pl.t < t_last + 1.0:
        pl.advance(1)
        if tripped_at is None and pl.fw.status[0] & Status.WATCHDOG:
            tripped_at = pl.t - 1e-3  # the substep in which the brake acted started 1 ms earlier
        if stopped_at is None and abs(pl.body_velocity()[0, 0]) < 0.01:
            stopped_at = pl.t
    assert tripped_at - t_last == pytest.approx(0.200, abs=5e-4)
    assert pl.fw.watchdog_trips[0] == 1
    assert stopped_at - t_last < 0.200 + 0.25  # brakes from 0.5 m/s in well under 0.25 s


def test_watchdog_ignores_commands_whose_sequence_does_not_advance() -> None:
    pl = FleetPlant(np.zeros((1, 3)), ARENA)
    w = 0.3 / MTV3.wheel_radius
    assert pl.fw.command(0, 100, Mode.VELOCITY, w, w, pl.t)[0]
    t0 = pl.t
    while pl.t < t0 + 0.5:  # a replayed (stale or duplicated) command must not feed the watchdog
        pl.fw.command(0, 100, Mode.VELOCITY, w, w, pl.t)
        pl.fw.command(0, 99, Mode.VELOCITY, w, w, pl.t)
        pl.step()
    assert pl.fw.status[0] & Status.WATCHDOG
    assert pl.fw.stale[0] > 50
    assert pl.fw.command(0, 101, Mode.VELOCITY, w, w, pl.t)[0]  # the next one does
    assert not pl.fw.command(0, 3, Mode.VELOCITY, w, w, pl.t)[0]  # 101 -> 3: behind by 98, refused
    for seq in (30000, 50000):
        assert pl.fw.command(0, seq, Mode.VELOCITY, w, w, pl.t)[0]
    assert pl.fw.command(0, 65530, Mode.VELOCITY, w, w, pl.t)[0]
    assert pl.fw.command(0, 2, Mode.VELOCITY, w, w, pl.t)[0]  # 16-bit wrap: 65530 -> 2 is 8 ahead
    assert not pl.fw.command(0, 65531, Mode.VELOCITY, w, w, pl.t)[0]  # and 65531 is now behind
    assert not pl.fw.command(0, 3, Mode.VELOCITY, np.nan, w, pl.t)[0]  # non-finite set-point refused


def test_ir_proximity_stop_blocks_motion_towards_an_obstacle_but_allows_turning() -> None:
    pl = FleetPlant(np.array([[0.0, 0.0, 0.0]]), ARENA, obstacles=np.array([[0.4, 0.0, 0.1]]))
    w = 0.3 / MTV3.wheel_radius
    for k in range(300):
        pl.fw.command(0, k + 1, Mode.VELOCITY, w, w, pl.t)
        pl.step()
    x = pl.x[0, 0]
    gap = 0.4 - 0.1 - MTV3.body_radius - x
    assert pl.fw.status[0] & Status.PROXIMITY
    assert 0.0 < gap < MTV3.ir_stop + 0.01  # stopped short of the obstacle
    for k in range(300, 400):  # turning on the spot stays possible
        pl.fw.command(0, k + 1, Mode.VELOCITY, -w, w, pl.t)
        pl.step()
    assert abs(pl.x[0, 2]) > 1.0


def test_ir_ranges_geometry() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, np.pi]])
    circles = np.array([[0.0, 0.0, MTV3.body_radius], [0.3, 0.0, MTV3.body_radius]])
    r = ir_ranges(poses, circles, ARENA, MTV3, np.array([0, 1]))
    gap = 0.3 - 2 * MTV3.body_radius
    assert r[0, 0] == pytest.approx(gap) and r[1, 0] == pytest.approx(gap)  # facing each other
    assert np.all(r[:, 1:] == MTV3.ir_range)
    wall = ir_ranges(np.array([[1.85, 0.0, 0.0]]), np.zeros((0, 3)), ARENA, MTV3)
    assert wall[0, 0] == pytest.approx(2.0 - 1.85 - MTV3.body_radius)


@settings(max_examples=30, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.2, 1.2), st.floats(-3.1, 3.1))
def test_ir_never_reads_beyond_range_or_negative(x: float, y: float, th: float) -> None:
    rng = np.random.default_rng(0)
    circles = np.column_stack([rng.uniform(-2, 2, (10, 2)), rng.uniform(0.05, 0.2, 10)])
    r = ir_ranges(np.array([[x, y, th]]), circles, ARENA, MTV3)
    assert np.all((r >= 0) & (r <= MTV3.ir_range))


def test_battery_drains_with_use() -> None:
    pl = FleetPlant(np.zeros((1, 3)), ARENA)
    v0 = pl.v_bat[0]
    w = 0.8 / MTV3.wheel_radius
    for k in range(500):
        pl.fw.command(0, k + 1, Mode.VELOCITY, w, -w, pl.t)
        pl.step()
    assert pl.used_mah[0] > 0 and pl.v_bat[0] < v0


def _ray_reference(poses: np.ndarray, circles: np.ndarray, own: np.ndarray) -> np.ndarray:
    """IR readings by brute force: every ray against every circle but its own (no walls in reach)."""
    p = MTV3
    out = np.full((len(poses), len(p.ir_angles)), p.ir_range)
    for n, (x, y, th) in enumerate(poses):
        for k, a in enumerate(p.ir_angles):
            u = np.array([np.cos(th + a), np.sin(th + a)])
            o = np.array([x, y]) + p.body_radius * u
            for m, (cx, cy, rho) in enumerate(circles):
                if m == own[n]:
                    continue
                d = o - (cx, cy)
                b, c = u @ d, d @ d - rho**2
                if c <= 0:
                    out[n, k] = 0.0
                elif b * b >= c and -b - np.sqrt(b * b - c) >= 0:
                    out[n, k] = min(out[n, k], -b - np.sqrt(b * b - c))
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_ir_rays_in_a_crowd_match_a_brute_force_reference(seed: int) -> None:
    """The kernel tests only the bodies in reach of a robot: what it skips must never be seen."""
    rng = np.random.default_rng(seed)
    n = 24
    poses = np.column_stack([rng.uniform(-0.8, 0.8, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    obstacles = np.column_stack([rng.uniform(-0.8, 0.8, (4, 2)), rng.uniform(0.02, 0.3, 4)])
    circles = np.vstack([np.column_stack([poses[:, :2], np.full(n, MTV3.body_radius)]), obstacles])
    got = ir_ranges(poses, circles, ARENA, MTV3, np.arange(n))
    assert np.allclose(got, _ray_reference(poses, circles, np.arange(n)), rtol=0, atol=1e-12)
    assert (got < MTV3.ir_range).any()  # the crowd is dense enough that some rays see something


def test_the_compiled_loops_take_their_state_in_the_named_tuples_order() -> None:
    """The boards' and the odometry's kernels take their state spread (``*boards``): their
    parameters after the leading ones must be the named tuple's fields, in its order — a field
    added or moved in one place and not the other would hand a kernel the wrong array."""
    import inspect

    from mechalab.services.robot_agent import estimator, firmware

    def params(fn: object) -> list[str]:
        return list(inspect.signature(fn.py_func).parameters)  # type: ignore[attr-defined]

    boards = list(firmware.Boards._fields)
    assert params(firmware.board_substeps)[6:6 + len(boards)] == boards
    assert params(firmware._accept)[8:] == ["mode_now", *boards[1:]]  # its own ``mode`` is the command's
    assert params(estimator._odometry)[6:] == list(estimator.Odometry._fields)
