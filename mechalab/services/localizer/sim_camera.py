"""The rendered camera as a pose source for ``lab sim``: pixels in, poses out, as live.

It satisfies the robot agent's ``PoseSource`` protocol structurally (``capture`` returning an
object with ``ids``, ``poses``, ``processing_time``), without importing the robot agent: the
console, which runs ``lab sim``, is where the two cores meet.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np

from mechalab.services.localizer.calibration import load_or_calibrate
from mechalab.services.localizer.detect import Detector
from mechalab.services.localizer.render import Body, Renderer

__all__ = ["Frame", "RenderedCamera"]


class Frame(NamedTuple):
    ids: np.ndarray  # (K,) robots found
    poses: np.ndarray  # (K, 3)
    processing_time: float  # [s]


class RenderedCamera:
    """Renders the true poses with the true camera; detects with the calibrated one."""

    def __init__(self, scenario: Any = None, seed: int = 0) -> None:
        self.renderer = Renderer(seed=seed)
        self.detector = Detector(load_or_calibrate().camera)
        self.processing = []  # [s] render + detect per frame (wall)

    def capture(self, t: float, ids: np.ndarray, truth: np.ndarray, velocity: np.ndarray) -> Frame:
        t0 = time.perf_counter()
        bodies = [Body(int(i), float(p[0]), float(p[1]), float(p[2]), float(v[0]), float(v[1]))
                  for i, p, v in zip(ids, truth, velocity, strict=True)]
        dets = self.detector.detect(self.renderer.render(bodies), valid_ids={int(i) for i in ids})
        self.processing.append(time.perf_counter() - t0)
        found = np.array([d.robot for d in dets], dtype=np.int64)
        poses = np.array([(d.x, d.y, d.theta) for d in dets]).reshape(-1, 3)
        return Frame(found, poses, 0.006)  # the live pipeline's processing time at 16 robots
