"""The high level: estimation with latency compensation, staleness, commands executed once."""

from __future__ import annotations

import numpy as np
import pytest

from mechalab.protocol.messages import PoseFrame, Reference, RobotCommand, RobotPose, Task
from mechalab.services.robot_agent.commands import from_wire, pose_arrays
from mechalab.services.robot_agent.estimator import PoseEstimator, se2_between, se2_compose
from mechalab.services.robot_agent.highlevel import HighLevel
from mechalab.services.robot_agent.params import MTV3


def test_se2_compose_and_between_are_inverse() -> None:
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(2, 50, 3))
    assert np.allclose(se2_compose(a, se2_between(a, b)), b)


def _counts(phi: np.ndarray) -> np.ndarray:
    return np.floor(phi * MTV3.encoder_counts / (2 * np.pi)).astype(np.int64)


def test_camera_latency_is_compensated_with_odometry() -> None:
    """A robot drives a circle; the camera pose arrives 60 ms after its capture.  The estimate at
    arrival equals the truth now (odometry since the capture), not the truth 60 ms ago."""
    est = PoseEstimator(1)
    r, b = MTV3.wheel_radius, MTV3.half_track
    v, w = 0.4, 0.8
    wl, wr = (v - b * w) / r, (v + b * w) / r
    truth = {}
    for k in range(200):
        t = k * 0.01
        x = np.array([v / w * np.sin(w * t), v / w * (1 - np.cos(w * t)), w * t])
        truth[k] = x
        est.on_odometry(np.array([0]), t, np.array([[_counts(wl * t), _counts(wr * t)]]), np.array([w]),
                        np.array([[wl, wr]]))
    k_cap, k_now = 194, 199
    assert est.on_camera(np.array([0]), k_cap * 0.01, truth[k_cap][None])[0]
    p = est.pose()[0]
    assert np.linalg.norm(p[:2] - truth[k_now][:2]) < 1e-3
    assert abs(p[2] - truth[k_now][2]) < 1e-3
    stale = np.linalg.norm(truth[k_cap][:2] - truth[k_now][:2])
    assert stale > 0.015  # what using the raw camera pose would have cost
    assert not est.on_camera(np.array([0]), k_cap * 0.01 - 0.04, truth[0][None])[0]  # older: ignored
    assert est.age(k_now * 0.01)[0] == pytest.approx(0.05)
    assert not est.stale(k_now * 0.01)[0] and est.stale(k_cap * 0.01 + 0.21)[0]


def command(hl: HighLevel, i: int, cmd: RobotCommand, t: float) -> tuple[bool, str]:
    """``cmd`` to robot index ``i`` as its node delivers it (translated to the core's command)."""
    return hl.on_command(i, cmd.cmd_id, from_wire(cmd, hl.ids[i]), t)


def poses(hl: HighLevel, i: int, frame: PoseFrame) -> None:
    hl.on_poses(np.array([i]), *pose_arrays(frame))


def frame(t: float, poses: dict[int, tuple[float, float, float]]) -> PoseFrame:
    return PoseFrame(frame=int(t * 25), capture_time=t, period=0.04, processing_time=0.0,
                     poses=[RobotPose(id=i, x=x, y=y, theta=th) for i, (x, y, th) in poses.items()])


def task_cmd(cmd_id: int, **kw: object) -> RobotCommand:
    ref = Reference(kind="circle", params={"radius": 0.5, "period": 20.0})
    return RobotCommand(cmd_id=cmd_id, action="task", task=Task(mode="trajectory", reference=ref, **kw))


def test_state_machine_stale_estop_release_and_commands_once() -> None:
    hl = HighLevel([3])
    assert hl.states(0.0) == ["IDLE"]
    ok, _ = command(hl, 0, task_cmd(1, controller="vfo"), 0.0)
    assert ok and hl.states(0.0) == ["STALE"]  # a task but no camera pose yet
    out = hl.step(0.0, 0.02)
    assert np.all(out.wheels == 0)
    poses(hl, 0, frame(0.0, {3: (0.0, 0.0, 0.0), 5: (1.0, 1.0, 0.0)}))
    assert hl.states(0.01) == ["RUN"]
    assert np.any(hl.step(0.01, 0.02).wheels != 0)
    assert hl.states(0.17) == ["RUN"]
    assert hl.states(0.19) == ["STALE"]  # > 180 ms without a pose: STALE within 200 ms at the control tick
    assert np.all(hl.step(0.25, 0.02).wheels == 0)
    poses(hl, 0, frame(0.26, {3: (0.0, 0.0, 0.0)}))
    assert hl.states(0.27) == ["RUN"]  # resumes by itself
    ok, _ = command(hl, 0, RobotCommand(cmd_id=2, action="estop"), 0.3)
    assert ok and hl.states(0.3) == ["ESTOP"] and np.all(hl.step(0.3, 0.02).wheels == 0)
    ok, reason = command(hl, 0, task_cmd(3), 0.31)
    assert not ok and "e-stopped" in reason
    ok, reason = command(hl, 0, RobotCommand(cmd_id=2, action="estop"), 0.32)
    assert ok and "duplicate" in reason  # acknowledged again, not executed twice
    command(hl, 0, RobotCommand(cmd_id=4, action="release"), 0.33)
    poses(hl, 0, frame(0.33, {3: (0.0, 0.0, 0.0)}))
    assert hl.states(0.34) == ["RUN"]


def test_params_are_validated_per_controller() -> None:
    hl = HighLevel([1], controllers=["vfo_apf"])
    ok, _ = command(hl, 0, RobotCommand(cmd_id=1, action="params", gains={"kp": 2.0, "R": 0.6}), 0.0)
    assert ok and hl.gains["kp"][0] == 2.0 and hl.gains["R"][0] == 0.6
    ok, reason = command(hl, 0, RobotCommand(cmd_id=2, action="params", gains={"kp": 99.0}), 0.0)
    assert not ok and "kp=99.0 outside [0, 20]" in reason
    ok, reason = command(hl, 0, RobotCommand(cmd_id=3, action="params", gains={"k2": 1.0}), 0.0)
    assert not ok and "not used by this controller" in reason
    ok, reason = command(hl, 0, RobotCommand(cmd_id=4, action="params", limits={"v_max": 2.0}), 0.0)
    assert not ok and "v_max" in reason
    assert hl.gains["kp"][0] == 2.0  # refused commands change nothing


def test_do_refuses_a_setpoint() -> None:
    hl = HighLevel([1])
    ref = Reference(kind="setpoint", target=[1.0, 0.0])
    ok, reason = command(hl, 0, RobotCommand(cmd_id=1, action="task",
                                               task=Task(mode="setpoint", controller="do", reference=ref)), 0.0)
    assert not ok and "moving reference" in reason


def test_joystick_has_a_deadman() -> None:
    hl = HighLevel([1])
    poses(hl, 0, frame(0.0, {1: (0.0, 0.0, 0.0)}))
    command(hl, 0, RobotCommand(cmd_id=1, action="joystick", joystick=[0.3, 0.5]), 0.0)
    assert np.any(hl.step(0.1, 0.02).wheels != 0)
    assert np.all(hl.step(0.7, 0.02).wheels == 0)  # no refresh for 0.5 s: stop


def test_joystick_option_2_turns_to_the_heading_and_drives_as_it_lines_up() -> None:
    """Option 2 ("heading"): [speed, heading]; u_ω = k_θ·(heading − θ), u_v = speed·max(cos, 0)."""
    hl = HighLevel([1])
    poses(hl, 0, PoseFrame(frame=1, capture_time=0.0, period=0.04, processing_time=0.0,
                                  poses=[RobotPose(id=1, x=0.0, y=0.0, theta=0.0)]))
    hl.ll_status[:] = 0
    ok, _ = command(hl, 0, RobotCommand(cmd_id=1, action="task", task=Task(mode="joystick")), 0.0)
    assert ok
    for heading, want_v in ((0.5, 0.3 * np.cos(0.5)), (2.0, 0.0)):
        ok, _ = command(hl, 0, RobotCommand(cmd_id=int(10 * heading) + 2, action="joystick", joystick=[0.3, heading],
                                              joystick_mode="heading"), 0.01)
        assert ok
        hl.step(0.02, 0.02)
        assert hl.u[0, 0] == pytest.approx(want_v, abs=1e-9)
        assert hl.u_raw[0, 1] == pytest.approx(hl.gains["ka"][0] * heading, rel=1e-6)
        assert abs(hl.u[0, 1]) <= hl.limits["w_max"][0]


def test_the_node_translates_a_formation_broadcast_into_each_robots_own_task() -> None:
    """The wire's one command for a formation becomes, for each robot, its own slot; a set-point
    without a target is refused (and, by its id, refused again, not re-run); the high level itself
    takes only the core's commands."""
    from mechalab.services.robot_agent.commands import Refused, StartTask

    ref = Reference(kind="circle", params={"radius": 0.5, "period": 20.0}, offset=[0.1, 0.0], t0=3.0)
    cmd = RobotCommand(cmd_id=7, action="task", task=Task(mode="formation", reference=ref),
                       offsets={"2": [0.0, -0.3]})
    own, default = from_wire(cmd, 2), from_wire(cmd, 5)
    assert isinstance(own, StartTask) and own.offset == (0.0, -0.3) and own.t0 == 3.0 and own.kind == "circle"
    assert isinstance(default, StartTask) and default.offset == (0.1, 0.0) and default.trajectory == own.trajectory
    sp = RobotCommand(cmd_id=8, action="task", task=Task(mode="setpoint", reference=Reference(kind="setpoint")),
                      offsets={"2": [1.0, 1.0]})
    target = from_wire(sp, 2)
    assert isinstance(target, StartTask) and (target.mode, target.offset) == ("setpoint", (1.0, 1.0))
    refused = from_wire(sp, 5)
    assert refused == Refused("set-point task for robot 5 has no target")
    hl = HighLevel([5])
    assert hl.on_command(0, 8, refused, 0.0) == (False, "set-point task for robot 5 has no target")
    ok, why = hl.on_command(0, 8, refused, 0.1)
    assert not ok and why.endswith("duplicate, executed once") and hl.cmd_counts["refused"][0] == 1
