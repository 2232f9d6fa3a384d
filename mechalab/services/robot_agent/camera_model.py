"""Pose sources for ``lab sim``: what the localizer would broadcast, without rendering pixels.

``ideal`` returns the true poses at the capture time; ``noisy`` adds Gaussian noise (position σ,
heading σ) and misses a robot now and then.  The ``rendered`` source (the real renderer and
detector of ``mechalab/services/localizer``) is supplied by the console, which composes the services' cores.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Capture", "IdealCamera", "NoisyCamera", "PoseSource"]


@dataclass(frozen=True)
class Capture:
    ids: np.ndarray  # (K,) robots found
    poses: np.ndarray  # (K, 3) x, y, θ
    processing_time: float  # [s] capture -> poses


class PoseSource(Protocol):
    def capture(self, t: float, ids: np.ndarray, truth: np.ndarray, velocity: np.ndarray) -> Capture: ...


class IdealCamera:
    processing_time = 0.004  # [s]

    def capture(self, t: float, ids: np.ndarray, truth: np.ndarray, velocity: np.ndarray) -> Capture:
        return Capture(ids.copy(), truth.copy(), self.processing_time)


class NoisyCamera:
    def __init__(self, sigma_xy: float = 0.002, sigma_theta: float = 0.005, miss: float = 0.01, seed: int = 0) -> None:
        self.sigma_xy = sigma_xy
        self.sigma_theta = sigma_theta
        self.miss = miss
        self.rng = np.random.default_rng([seed, 0xCA3])
        self.processing_time = 0.005

    def capture(self, t: float, ids: np.ndarray, truth: np.ndarray, velocity: np.ndarray) -> Capture:
        n = ids.size
        keep = self.rng.random(n) >= self.miss
        noise = np.column_stack([self.rng.normal(0, self.sigma_xy, (n, 2)), self.rng.normal(0, self.sigma_theta, n)])
        poses = truth + noise
        poses[:, 2] = np.angle(np.exp(1j * poses[:, 2]))
        return Capture(ids[keep], poses[keep], self.processing_time)
