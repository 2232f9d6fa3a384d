"""50 ms ± 20 ms (normal) delay on the pose broadcast at the robots: frames arrive out of order;
an older frame is never used over a newer one (the subscription drops it, the estimator would
too), and latency compensation keeps the formation on track."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.faults.harness import IDS, chaos, report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]


def test_delayed_reordered_poses_are_never_used_over_newer_ones(tmp_path: Path) -> None:
    faults = {"seed": 9, "rules": [{"key": "lab/*/poses", "receiver": "robot_agent.*", "delay_ms": 50,
                                    "jitter_ms": 20, "distribution": "normal"}]}
    run = chaos(tmp_path, faults, duration=14.0)
    assert run.result.code == 0, run.output[-3000:]
    s = run.summary
    figures: dict[str, object] = {}
    for r in IDS:
        c = run.instance_counters("robot_agent", str(r))
        delayed = c.get("rx.poses.fault.delay.delayed", 0)
        refused_old = c.get("rx.poses.stale", 0)  # arrived after a newer frame: dropped on arrival
        used = c.get("est.camera_used", 0)
        assert delayed > 300, c
        # two frames 40 ms apart swap when their delays differ by > 40 ms: P = P(N(0, 28 ms) > 40) = 8 %
        assert 0.03 < refused_old / delayed < 0.15, c
        assert c.get("est.older_ignored", 0) == 0, c  # nothing older ever reached the estimator
        assert used + refused_old <= delayed + 5, c
        figures[str(r)] = {"delayed": delayed, "arrived_late_dropped": refused_old, "used": used}
    assert s["converged"] and not s["collision"], s["robots"]
    figures["rms_mm"] = max(m["rms_position_error_m"] for m in s["robots"].values()) * 1e3
    figures["max_mm"] = max(m["max_position_error_m"] for m in s["robots"].values()) * 1e3
    report("pose_delay_50_20", figures)
