"""One valid instance of every message type (round trips, fuzzing seeds, bad-input tests)."""

from __future__ import annotations

from mechalab.protocol.messages import (
    MESSAGE_TYPES,
    Ack,
    Body,
    Event,
    GroundTruth,
    HeliCommand,
    HeliReference,
    HeliState,
    LinkStats,
    LoopStats,
    ManipulatorState,
    Message,
    MissCounter,
    PkmCommand,
    PkmState,
    PoseFrame,
    RadioFrame,
    RecorderCommand,
    Reference,
    RerunBatch,
    RobotCommand,
    RobotPose,
    ServiceStats,
    Task,
    Telemetry,
)


def samples() -> dict[str, Message]:
    out: list[Message] = [
        PoseFrame(frame=12, capture_time=100.04, period=0.0399, processing_time=0.004,
                  poses=[RobotPose(id=0, x=0.153, y=-0.563, theta=-0.165),
                         RobotPose(id=3, x=-0.767, y=0.335, theta=1.68)],
                  not_found=[MissCounter(id=1, misses=156367)]),
        GroundTruth(t=3.0, bodies=[Body(robot=3, x=1.0, y=-0.5, theta=0.3, v=0.4, omega=-0.1),
                                   Body(robot=4, x=0.0, y=0.5, theta=0.0, v=0.0, omega=0.0, leds_failed=2)]),
        RobotCommand(cmd_id=5, action="task", targets=[1, 2],
                     task=Task(mode="formation", controller="vfo_apf",
                               reference=Reference(kind="lemniscate", params={"a": 1.2, "period": 40.0},
                                                   offset=[0.3, -0.2], t0=12.5)),
                     offsets={"1": [0.3, 0.0], "2": [-0.3, 0.0]}),
        RobotCommand(cmd_id=6, action="params", gains={"kp": 1.0, "ka": 2.0}, limits={"v_max": 0.8}),
        RobotCommand(cmd_id=7, action="estop"),
        RobotCommand(cmd_id=8, action="joystick", targets=[4], joystick=[0.2, -0.5]),
        Ack(cmd_id=5, robot=1, ok=True, state="RUN"),
        Telemetry(robot=2, state="STALE", mode="trajectory", controller="vfo", pose=[1.0, 2.0, 0.5], pose_age=0.21,
                  reference=[1.1, 2.0, 0.4], error_position=0.1, error_heading=0.1, u=[0.0, 0.0],
                  wheel_speed=[0.0, 0.0], torque=[0.0, 0.0], battery=12.1, ir_min=0.2,
                  link=LinkStats(kind="rs232", tx_frames=10, rx_frames=9, rx_rejected=1, crc_errors=1)),
        ManipulatorState(robot=1, t=3.0, state=[0.0] * 9),
        RadioFrame(channel=3, packet=b"\x05\x02hello\x12\x34"),
        HeliCommand(cmd_id=1, action="reference", reference=HeliReference(kind="sine", amplitude=[0.1, 0.5])),
        HeliState(t=1.0, mode="run", adapt="integral", angles=[0.1, 0.0, 0.2], rates=[0.0, 0.0, 0.0],
                  voltages=[1.7, 1.8], reference=[0.1, 0.2], error=[0.0, 0.0], params=[1.0] * 10),
        PkmCommand(cmd_id=2, action="hit", target=[0.0, 0.0, 0.3], velocity=[0.0, 0.0, 1.0]),
        RecorderCommand(cmd_id=3, action="text_on", directory="/tmp/lab-text"),
        PkmState(t=1.0, mode="track", q=[0.1, 0.2, 0.3], dq=[0.0, 0.0, 0.0], ee=[0.0, 0.0, -0.5],
                 ee_velocity=[0.0, 0.0, 0.0], ball=[0.0, 0.1, 0.4]),
        ServiceStats(service="localizer", instance="0", pid=123, rss_mb=60.0, cpu_percent=12.0, uptime_s=3.0,
                     loops=[LoopStats(name="frame", nominal_hz=25.0, achieved_hz=24.9, jitter_ms=0.4, missed=0)],
                     counters={"rx.poses.rejected": 2}, info={"camera": "uEye"}),
        Event(level="warning", text="robot 3 not found", fields={"robot": 3, "ok": False}),
        RerunBatch(service="robots-1-4", blueprint="fleet", flush_s=1.0, records=b"\x91\x97\x90\xa1e"),
    ]
    by_name = {f"{m.TAG}:{i}": m for i, m in enumerate(out)}
    missing = set(MESSAGE_TYPES) - {m.TAG for m in out}
    assert not missing, f"samples() lacks {missing}"
    return by_name
