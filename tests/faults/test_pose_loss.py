"""Pose loss on the camera broadcast (at the robots' receive side): the formation converges and
keeps clear under 10 % and 30 % Bernoulli loss and Gilbert–Elliott bursts (mean 5 frames); a
1 s blackout stops every robot (STALE) within 200 ms and it resumes when poses return."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults.harness import IDS, chaos, report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]

POSES = "lab/*/poses"
# Gilbert–Elliott: p (good->bad) and r (bad->good) per frame, every frame lost while bad (1-h = 100 %):
# mean burst 1/r = 5 frames, long-run loss p/(p+r) = 10 %
GE = {"p": 0.0222, "r": 0.2}


@pytest.mark.parametrize(("name", "rule", "expected_loss"), [
    ("bernoulli_10", {"loss": "10%"}, 0.10),
    ("bernoulli_30", {"loss": "30%"}, 0.30),
    ("gilbert_elliott_burst5", {"gemodel": [GE["p"], GE["r"]]}, GE["p"] / (GE["p"] + GE["r"])),
])
def test_formation_converges_under_pose_loss(tmp_path: Path, name: str, rule: dict, expected_loss: float) -> None:
    run = chaos(tmp_path, {"seed": 11, "rules": [{"key": POSES, "receiver": "robot_agent.*", **rule}]},
                duration=14.0)
    s = run.summary
    assert run.result.code == 0, run.output[-3000:]
    c = run.counters()
    packets = c.get("poses.fault.packets", 0)
    dropped = c.get("poses.fault.loss.dropped", 0) + c.get("poses.fault.gemodel.dropped", 0)
    assert packets > 3 * 300, c  # three robots, ~14 s at 25 Hz
    rate = dropped / packets
    assert abs(rate - expected_loss) < 0.05, (rate, c)
    assert s["converged"], s["robots"]
    assert not s["collision"] and s["min_robot_distance_m"] > 0.4
    worst_max = max(m["max_position_error_m"] for m in s["robots"].values())
    worst_rms = max(m["rms_position_error_m"] for m in s["robots"].values())
    assert worst_max < 0.05, s["robots"]  # the bound: 5 cm after the 4 s settling
    report(f"pose_loss_{name}", {"measured_loss": rate, "rms_mm": worst_rms * 1e3, "max_mm": worst_max * 1e3,
                                 "min_distance_m": s["min_robot_distance_m"],
                                 "stale_entered": {r: m["entered"].get("STALE", 0) for r, m in s["robots"].items()}})


def test_a_one_second_blackout_stops_every_robot_then_they_resume(tmp_path: Path) -> None:
    # [s lab] the fleet's clock starts at launch; the task is sent once every service is live and the
    # camera sees every robot: 3-6 s on an idle 2-core machine, up to ~11 s on a slow one (CI: 10.7)
    start = 18.0
    run = chaos(tmp_path, {"rules": [{"key": POSES, "receiver": "robot_agent.*", "loss": "100%",
                                      "window_s": [start, start + 1.0]}]}, duration=22.0)
    assert run.result.code == 0, run.output[-3000:]
    assert run.result.t_task < start - 4.0, "the task must be running before the blackout"
    figures = {}
    for r in IDS:
        # before the blackout a robot goes STALE only when the machine held its poses back past the
        # stale limit (the safe stop working: measured once, a 0.42 s stall of the whole machine
        # 0.45 s before the blackout, every robot STALE for 20 ms) -- never for another reason
        assert [e for e in run.unexplained_stale(r, after=run.result.t_task) if e[0] < start] == [], run.transitions()
        before = [tr for tr in run.transitions() if tr[1] == r and tr[0] < start]
        stale_at_start = bool(before) and before[-1][3] == "STALE"  # a stall's STALE the blackout prolongs
        t_stale = before[-1][0] if stale_at_start else run.entered(r, "STALE", after=start)
        assert t_stale is not None, run.transitions()
        t_stop = run.stopped_at(r, after=t_stale)
        t_run = run.entered(r, "RUN", after=t_stale)
        assert t_stop is not None and t_run is not None, run.transitions()
        # STALE once the pose in use is older than 180 ms, at the next 20 ms control tick: within
        # 200 ms of the blackout's start whatever the phase of the camera — plus however long the
        # machine kept the robot's loops from running then (the lag its heartbeats reported)
        lag = run.loop_lag_s("robot_agent", (str(r),), start)
        assert stale_at_start or start <= t_stale <= start + 0.200 + lag, (r, t_stale - start, lag)
        assert t_stop - t_stale < 0.25, (r, t_stop - t_stale)  # the body stands still (ground truth)
        assert start + 1.0 <= t_run <= start + 1.0 + 0.15 + lag, (r, t_run - start - 1.0, lag)  # on the first frames
        figures[r] = {"stale_after_ms": (t_stale - start) * 1e3, "loop_lag_ms": lag * 1e3,
                      "standstill_after_stale_ms": (t_stop - t_stale) * 1e3,
                      "resumed_after_ms": (t_run - start - 1.0) * 1e3}
    s = run.summary
    assert s["converged"] and not s["collision"], s["robots"]
    report("pose_blackout_1s", figures)


@pytest.mark.soak
@pytest.mark.timeout(400)
def test_soak_formation_holds_for_two_minutes_under_burst_loss_and_jitter(tmp_path: Path) -> None:
    """The long version (make soak): 120 s of Gilbert-Elliott bursts plus 50 +- 20 ms jitter."""
    faults = {"seed": 5, "rules": [{"key": POSES, "receiver": "robot_agent.*",
                                    "gemodel": [GE["p"], GE["r"]], "delay_ms": 50, "jitter_ms": 20,
                                    "distribution": "normal"}]}
    run = chaos(tmp_path, faults, duration=120.0)
    s = run.summary
    assert run.result.code == 0, run.output[-3000:]
    assert s["converged"] and not s["collision"], s["robots"]
    worst_max = max(m["max_position_error_m"] for m in s["robots"].values())
    # 3000 frames see bursts far longer than the mean 5: a robot that goes STALE stops while its
    # reference moves on (0.15 m/s), so the worst excursion grows with the longest burst (measured
    # 61 mm over 120 s, against < 5 cm in the 14 s runs); the median stays at ~1.5 mm
    assert worst_max < 0.1, s["robots"]
    assert max(m["median_position_error_m"] for m in s["robots"].values()) < 0.005, s["robots"]
    report("soak_pose_burst_jitter_120s", {"max_mm": worst_max * 1e3, "min_distance_m": s["min_robot_distance_m"]})
