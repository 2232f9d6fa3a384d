"""Robot agents and the localizer over Zenoh: the robots see themselves only through the camera."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol import keys
from mechalab.protocol.bus import BusSettings, Presence, Publisher, Subscriber, close_session, open_session
from mechalab.protocol.clock import LabClock
from mechalab.protocol.messages import GroundTruth, PoseFrame, Reference, RobotCommand, ServiceStats, Task
from mechalab.protocol.priority import can_run_realtime
from mechalab.services.robot_agent.references import make_reference
from tests.conftest import Procs, Router

pytestmark = pytest.mark.live


def test_formation_controlled_from_broadcast_poses_only(procs: Procs, router: Router, calibration_dir: Path,
                                                       calibration: object) -> None:
    env = router.env(LAB_CALIBRATION_DIR=str(calibration_dir))
    procs.python("-m", "mechalab.services.robot_agent", "--robots", "1-2", env=env)
    procs.python("-m", "mechalab.services.localizer", env=dict(env, LAB_RT_PRIORITY="10"))
    s = open_session(BusSettings(mode="client", connect=(router.endpoint,), fleet=router.fleet))
    try:
        presence = Presence(s, keys.alive(router.fleet))
        assert presence.wait_until(lambda a: any("/robots/" in k for k in a) and any("/localizer/" in k for k in a),
                                   60)
        clock = LabClock()
        poses = Subscriber(s, keys.poses(router.fleet), PoseFrame, receiver="t", clock=clock, mode="queue")
        truth = Subscriber(s, keys.truth(router.fleet), GroundTruth, receiver="t", clock=clock, mode="latest")
        stats = Subscriber(s, keys.stats(router.fleet, "localizer"), ServiceStats, receiver="t", clock=clock)
        cmd = Publisher(s, keys.robot_cmd(router.fleet, "all"), RobotCommand, sender="console.test", clock=clock)
        params = {"radius": 0.6, "period": 25.0}
        offsets = {"1": [0.0, 0.0], "2": [0.0, 0.0]}
        t0 = clock.now() + 1.0
        ref = make_reference("circle", params)
        # robot 2 runs the same circle half a lap behind: a phase offset through its own offset
        offsets["2"] = list(ref.evaluate(np.array([12.5]))[0][0] - ref.evaluate(np.array([0.0]))[0][0])
        cmd.put(RobotCommand(cmd_id=1, action="task", offsets=offsets, task=Task(
            mode="formation", controller="vfo", reference=Reference(kind="circle", params=params, t0=t0))))
        frames = []
        errors: dict[int, list[float]] = {1: [], 2: []}

        def converged() -> bool:  # the last 20 truth samples of each robot within 10 mm of its reference
            return all(len(e) >= 20 and max(e[-20:]) < 0.01 for e in errors.values())

        # judged on ground truth (the robots only ever saw pixels), from 20 s after the start until
        # converged: a stall of the machine past the 180 ms stale limit stops the robots (as it must),
        # so the test waits, with a deadline, for them to close the gap rather than judging a fixed window
        deadline = time.monotonic() + 80
        while not converged() and time.monotonic() < deadline:
            env_ = poses.get(timeout=1.0)
            assert env_ is not None, "no pose frames"
            frames.append(env_.body)
            tr = truth.latest()
            if tr is None or clock.now() < t0 + 20:
                continue
            for b in tr.body.bodies:
                q = ref.evaluate(np.array([tr.body.t - t0]))[0][0] + np.array(offsets[str(b.robot)])
                errors[b.robot].append(math.hypot(b.x - q[0], b.y - q[1]))
        assert converged(), {rid: (len(e), max(e[-20:], default=None)) for rid, e in errors.items()}
        found = np.mean([len(f.poses) for f in frames[-100:]])
        assert found == pytest.approx(2.0)
        seq = [f.frame for f in frames]
        assert seq == sorted(seq)
        periods = np.array([f.period for f in frames[-100:]])
        assert np.median(periods) == pytest.approx(0.04, abs=2e-3)
        st = stats.latest()
        assert st is not None and float(st.body.info["processing_ms_p50"]) < 40
        # the camera under SCHED_RR once live, where this machine lets it (else it says why not)
        assert st.body.info["sched"] == "rr:10" if can_run_realtime(10) else st.body.info["sched"].startswith("other (")
        loop = {lp.name: lp for lp in st.body.loops}["frame"]
        assert loop.achieved_hz == pytest.approx(25, rel=0.05)
    finally:
        close_session(s)
