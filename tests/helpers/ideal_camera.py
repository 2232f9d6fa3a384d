"""An ideal pose broadcaster for live tests of the robot agent before/without the localizer:
subscribes to every robot's ground truth and broadcasts it as pose frames at 25 Hz.

    python -m tests.helpers.ideal_camera
"""

from __future__ import annotations

import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.messages import GroundTruth, PoseFrame, RobotPose
from mechalab.protocol.node import ServiceNode, setup_logging


def main() -> int:
    setup_logging("ideal_camera")
    node = ServiceNode("ideal_camera", handle_signals=True)
    truth = node.subscriber(keys.truth(node.fleet), GroundTruth, mode="latest_per_key", name="truth")
    pub = node.publisher(keys.poses(node.fleet), PoseFrame)
    for k, t in node.rate_loop("frame", 25.0):
        poses = []
        for e in truth.latest_per_key().values():
            for b in e.body.bodies:
                dt = t - e.body.t  # extrapolate the last truth sample to the capture time
                if not 0 <= dt < 0.5:
                    continue
                th = b.theta + b.omega * dt
                poses.append(RobotPose(id=b.robot, x=b.x + b.v * np.cos(b.theta) * dt,
                                       y=b.y + b.v * np.sin(b.theta) * dt, theta=float(np.angle(np.exp(1j * th)))))
        pub.put(PoseFrame(frame=k, capture_time=t, period=0.04, processing_time=0.0, poses=poses))
    node.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
