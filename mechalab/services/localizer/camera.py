"""The overhead camera: uEye UI-1240SE-C (1280 x 1024, 5.3 µm pixels) with a PENTAX C418DX 4.8 mm
lens, looking down on the 4 x 3.2 m scene (seed 000, REFERENCE §A).

A 4.8 mm lens on a 6.78 x 5.43 mm sensor sees 70.5° x 59.0°; to cover 4 x 3.2 m it hangs ~2.85 m
above the floor.  The "true" camera below — its small mounting tilt, off-centre principal point
and the wide-angle lens's barrel distortion — is what the renderer images the world with.  The
detector never reads it: it uses the parameters the calibration (``calibration.py``) recovers
from rendered views of a checkerboard.

Frames: world (lab) x right, y up, z up from the floor; camera x right, y down, z forward
(OpenCV).  A world point P maps to the camera as P_c = R (P − C), C the camera centre.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

__all__ = ["MARKER_HEIGHT", "TRUE_CAMERA", "CameraModel", "look_down_rotation"]

MARKER_HEIGHT = 0.072  # [m] the LED board on top of the MTV3 (65 mm body + board)


def look_down_rotation(yaw: float = 0.0, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    """World -> camera rotation of a camera looking straight down (image x = world x, image y =
    −world y), then tilted by small yaw/pitch/roll angles [rad]."""
    base = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    tilt, _ = cv2.Rodrigues(np.array([pitch, roll, yaw], dtype=float))
    return tilt @ base


@dataclass(frozen=True)
class CameraModel:
    width: int = 1280
    height: int = 1024
    K: np.ndarray = field(default_factory=lambda: np.eye(3))  # intrinsics [px]
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))  # k1 k2 p1 p2 k3 (OpenCV)
    R: np.ndarray = field(default_factory=lambda: np.eye(3))  # world -> camera
    C: np.ndarray = field(default_factory=lambda: np.zeros(3))  # camera centre in the world [m]

    @property
    def rvec(self) -> np.ndarray:
        return cv2.Rodrigues(self.R)[0].ravel()

    @property
    def tvec(self) -> np.ndarray:
        return -self.R @ self.C

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> pixels (N, 2), with lens distortion."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 1, 3)
        if pts.shape[0] == 0:
            return np.zeros((0, 2))
        px, _ = cv2.projectPoints(pts, self.rvec, self.tvec, self.K, self.dist)
        return px.reshape(-1, 2)

    def in_front(self, points: np.ndarray) -> np.ndarray:
        return ((np.asarray(points) - self.C) @ self.R.T)[:, 2] > 0

    def pixel_rays(self, pixels: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> unit ray directions in the world (N, 3) (distortion removed)."""
        norm = cv2.undistortPoints(np.ascontiguousarray(pixels, np.float64).reshape(-1, 1, 2), self.K, self.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))
        d = np.concatenate([norm.reshape(-1, 2), np.ones((norm.shape[0], 1))], axis=1) @ self.R  # R^T d_c
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def plane_homography(self, z: float) -> np.ndarray:
        """Homography from undistorted normalized image coordinates to the world plane at height z:
        [x, y, 1] ~ H [u, v, 1]."""
        # a point (x, y, z) on the plane: P_c = R [x, y, z]^T + t = [r1 r2 (z r3 + t)] [x y 1]^T
        t = self.tvec
        M = np.column_stack([self.R[:, 0], self.R[:, 1], z * self.R[:, 2] + t])
        return np.linalg.inv(M)

    def footprint(self, z: float = 0.0) -> np.ndarray:
        """World (x, y) of the image corners on the plane at height z."""
        corners = np.array([[0, 0], [self.width - 1, 0], [self.width - 1, self.height - 1], [0, self.height - 1]],
                           float)
        rays = self.pixel_rays(corners)
        s = (z - self.C[2]) / rays[:, 2]
        return (self.C + s[:, None] * rays)[:, :2]


def _true_camera() -> CameraModel:
    f = 4.8e-3 / 5.3e-6  # [px] 905.7: focal length / pixel pitch
    K = np.array([[f * 1.0008, 0.0, 646.3], [0.0, f, 508.9], [0.0, 0.0, 1.0]])
    dist = np.array([-0.262, 0.091, 4.0e-4, -2.5e-4, -0.014])  # barrel distortion of a 4.8 mm C-mount lens
    R = look_down_rotation(yaw=np.deg2rad(0.6), pitch=np.deg2rad(-0.9), roll=np.deg2rad(0.5))
    return CameraModel(1280, 1024, K, dist, R, np.array([0.012, -0.018, 2.86]))


TRUE_CAMERA = _true_camera()
