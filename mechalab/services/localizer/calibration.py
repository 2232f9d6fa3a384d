"""Camera calibration the real way: OpenCV on rendered views of checkerboards.

* **Intrinsics** (K and the distortion k1 k2 p1 p2 k3): a 9 x 7 checkerboard of 80 mm squares
  held at twenty poses under the camera — 1 to 2.5 m away, tilted up to ~40°, spread so that
  corners reach the image borders where the distortion is strongest — imaged by the true camera,
  its inner corners found with ``findChessboardCorners`` + ``cornerSubPix`` and fed to
  ``calibrateCamera``.
* **Extrinsics** (camera pose in the lab frame): a surveyed 12 x 10 floor checkerboard of 250 mm
  squares (the lab's reference mat, corner positions known in the world) found in one view and
  solved with ``solvePnP`` using the intrinsics just estimated.

The renderer of the views is exact for a plane: every pixel's ray (the true lens, inverted) is
intersected with the board, and each square edge is anti-aliased over the pixel's footprint.
The result is cached as JSON (``LAB_CALIBRATION``, default ``~/.cache/mechalab``) with its RMS
reprojection error; ``python -m mechalab.services.localizer calibrate`` recomputes it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from mechalab.services.localizer.camera import TRUE_CAMERA, CameraModel

__all__ = ["Calibration", "calibrate", "load_or_calibrate", "render_board"]

log = logging.getLogger("mechalab.calibration")

BOARD = (8, 6)  # inner corners of the hand-held board (9 x 7 squares)
BOARD_SQUARE = 0.080  # [m]
FLOOR_BOARD = (11, 9)  # inner corners of the floor mat (12 x 10 squares)
FLOOR_SQUARE = 0.250  # [m]
FLOOR_ORIGIN = np.array([-1.5, -1.25])  # [m] world position of the mat's first inner corner


@dataclass(frozen=True)
class Calibration:
    camera: CameraModel  # as estimated (the detector uses this)
    rms_px: float  # intrinsic calibration: RMS reprojection error
    extrinsic_rms_px: float
    views: int

    def to_json(self) -> dict:
        c = self.camera
        return {"width": c.width, "height": c.height, "K": c.K.tolist(), "dist": c.dist.tolist(), "R": c.R.tolist(),
                "C": c.C.tolist(), "rms_px": self.rms_px, "extrinsic_rms_px": self.extrinsic_rms_px,
                "views": self.views}

    @classmethod
    def from_json(cls, d: dict) -> Calibration:
        cam = CameraModel(int(d["width"]), int(d["height"]), np.array(d["K"]), np.array(d["dist"]), np.array(d["R"]),
                          np.array(d["C"]))
        return cls(cam, float(d["rms_px"]), float(d["extrinsic_rms_px"]), int(d["views"]))


class _Rays:
    """Every pixel's ray through the true lens (computed once)."""

    def __init__(self, cam: CameraModel) -> None:
        h, w = cam.height, cam.width
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
        px = np.column_stack([xx.ravel(), yy.ravel()])
        norm = cv2.undistortPoints(px.reshape(-1, 1, 2), cam.K, cam.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-9))
        self.uv = norm.reshape(h, w, 2)  # undistorted normalized camera coordinates
        self.cam = cam


def render_board(rays: _Rays, R_board: np.ndarray, t_board: np.ndarray, inner: tuple[int, int], square: float,
                 rng: np.random.Generator, light: float = 1.0) -> np.ndarray:
    """The view of a checkerboard whose frame (x, y in its plane, origin at the first inner corner)
    is at R_board, t_board in camera coordinates; white margin of one square around it."""
    # plane: X_c = R_b [u, v, 0] + t_b ; a ray X_c = s [x_n, y_n, 1]; solve for (u, v, s) per pixel
    H = np.column_stack([R_board[:, 0], R_board[:, 1], t_board])  # [x_n, y_n, 1] ~ H [u, v, 1]
    Hi = np.linalg.inv(H)
    uv1 = np.concatenate([rays.uv, np.ones((*rays.uv.shape[:2], 1))], axis=2) @ Hi.T
    front = uv1[..., 2] > 0
    u = uv1[..., 0] / uv1[..., 2] / square
    v = uv1[..., 1] / uv1[..., 2] / square
    # anti-aliasing: a square edge ramps over the pixel's footprint (in squares)
    du = np.abs(np.gradient(u, axis=1)) + np.abs(np.gradient(u, axis=0)) + 1e-6
    dv = np.abs(np.gradient(v, axis=1)) + np.abs(np.gradient(v, axis=0)) + 1e-6
    su = np.clip(np.sin(np.pi * u) / (np.pi * du), -1, 1)
    sv = np.clip(np.sin(np.pi * v) / (np.pi * dv), -1, 1)
    checker = 0.5 - 0.5 * su * sv  # squares alternate; the first inner corner at (0, 0)
    nx, ny = inner
    on_squares = (u > -1) & (u < nx) & (v > -1) & (v < ny)
    on_board = (u > -2) & (u < nx + 1) & (v > -2) & (v < ny + 1) & front
    img = np.full(u.shape, 55.0)  # floor
    img = np.where(on_board, 225.0, img)  # white margin
    img = np.where(on_squares & front, 35.0 + 190.0 * (1 - checker), img)
    img = cv2.GaussianBlur((img * light).astype(np.float32), (0, 0), 0.7)
    img += rng.normal(0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def _board_points(inner: tuple[int, int], square: float) -> np.ndarray:
    nx, ny = inner
    g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2).astype(np.float64) * square
    return np.column_stack([g, np.zeros(len(g))]).astype(np.float32)


def _hand_held_poses(rng: np.random.Generator, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Board poses in camera coordinates: centred over a spread of image positions, tilted."""
    out = []
    size = np.array([(BOARD[0] - 1) * BOARD_SQUARE, (BOARD[1] - 1) * BOARD_SQUARE])
    grid = [(gx, gy) for gx in (-0.75, -0.25, 0.25, 0.75) for gy in (-0.7, 0.0, 0.7)]
    for k in range(n):
        depth = rng.uniform(1.0, 2.4)
        gx, gy = grid[k % len(grid)]
        cx = gx * depth * 0.62  # keep the board roughly inside the 70° x 59° view
        cy = gy * depth * 0.50
        tilt = rng.uniform(-0.65, 0.65, 3) * np.array([1.0, 1.0, 1.5])
        R, _ = cv2.Rodrigues(tilt)
        t = np.array([cx, cy, depth]) - R @ np.array([size[0] / 2, size[1] / 2, 0.0])
        out.append((R, t))
    return out


def calibrate(camera: CameraModel = TRUE_CAMERA, views: int = 24, seed: int = 0) -> Calibration:
    """Estimate the camera from rendered checkerboard views (see the module docstring)."""
    rng = np.random.default_rng(seed)
    rays = _Rays(camera)
    obj = _board_points(BOARD, BOARD_SQUARE)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_MAX_ITER, 60, 1e-4)
    obj_pts, img_pts = [], []
    for R, t in _hand_held_poses(rng, views):
        img = render_board(rays, R, t, BOARD, BOARD_SQUARE, rng, light=rng.uniform(0.8, 1.1))
        ok, corners = cv2.findChessboardCorners(img, BOARD, flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
        if not ok:
            continue
        corners = cv2.cornerSubPix(img, corners, (7, 7), (-1, -1), crit)
        obj_pts.append(obj)
        img_pts.append(corners)
    if len(obj_pts) < 8:
        raise RuntimeError(f"only {len(obj_pts)} calibration views found their checkerboard (need 8)")
    rms, K, dist, _, _ = cv2.calibrateCamera(obj_pts, img_pts, (camera.width, camera.height), None, None)
    dist = dist.ravel()[:5]
    # extrinsics: the surveyed floor mat (world z = 0)
    mat = _board_points(FLOOR_BOARD, FLOOR_SQUARE)
    world = mat.astype(np.float64) + np.array([FLOOR_ORIGIN[0], FLOOR_ORIGIN[1], 0.0])
    # its frame in camera coordinates: render with the true pose (this is the photograph)
    R_mat = camera.R
    t_mat = camera.R @ (np.array([FLOOR_ORIGIN[0], FLOOR_ORIGIN[1], 0.0]) - camera.C)
    img = render_board(rays, R_mat, t_mat, FLOOR_BOARD, FLOOR_SQUARE, rng)
    ok, corners = cv2.findChessboardCorners(img, FLOOR_BOARD, flags=cv2.CALIB_CB_ADAPTIVE_THRESH)
    if not ok:
        raise RuntimeError("the floor mat was not found in the camera view")
    corners = cv2.cornerSubPix(img, corners, (9, 9), (-1, -1), crit)
    # findChessboardCorners may return the grid from any corner and in either direction: put it
    # in the mat's order — its origin corner is the one marked at the lab's lower left (world −x,
    # −y), which the camera (image y down) sees at the bottom left, with the mat's x along image x
    g = corners.reshape(FLOOR_BOARD[1], FLOOR_BOARD[0], 2)
    if g[0, 0, 0] > g[0, -1, 0]:
        g = g[:, ::-1]
    if g[0, 0, 1] < g[-1, 0, 1]:
        g = g[::-1]
    corners = np.ascontiguousarray(g.reshape(-1, 1, 2))
    ok, rvec, tvec = cv2.solvePnP(world, corners, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    R, _ = cv2.Rodrigues(rvec)
    C = (-R.T @ tvec).ravel()
    reproj, _ = cv2.projectPoints(world, rvec, tvec, K, dist)
    ext_rms = float(np.sqrt(np.mean(np.sum((reproj.reshape(-1, 2) - corners.reshape(-1, 2)) ** 2, axis=1))))
    est = CameraModel(camera.width, camera.height, K, dist, R, C)
    return Calibration(est, float(rms), ext_rms, len(obj_pts))


def default_path(camera: CameraModel = TRUE_CAMERA, env: Mapping[str, str] | None = None) -> Path:
    env = os.environ if env is None else env
    key = hashlib.sha1(np.concatenate([camera.K.ravel(), camera.dist, camera.R.ravel(), camera.C]).tobytes())
    base = Path(env.get("LAB_CALIBRATION_DIR") or Path.home() / ".cache" / "mechalab")
    return base / f"calibration-{key.hexdigest()[:12]}.json"


def calibration_path(env: Mapping[str, str] | None = None, camera: CameraModel = TRUE_CAMERA) -> Path:
    """Where a localizer started with ``env`` finds its calibration ($LAB_CALIBRATION, else the cache)."""
    env = os.environ if env is None else env
    return Path(env.get("LAB_CALIBRATION") or default_path(camera, env))


def load_or_calibrate(path: str | Path | None = None, camera: CameraModel = TRUE_CAMERA, force: bool = False
                      ) -> Calibration:
    """The cached calibration of ``camera``, computing (and caching) it if there is none."""
    p = Path(path) if path else calibration_path(camera=camera)
    if p.is_file() and not force:
        try:
            return Calibration.from_json(json.loads(p.read_text()))
        except (ValueError, KeyError) as exc:
            log.warning("calibration file %s unreadable (%s); recalibrating", p, exc)
    log.info("calibrating the camera from rendered checkerboard views ...")
    cal = calibrate(camera)
    log.info("calibration: %d views, RMS %.3f px (extrinsic %.3f px)", cal.views, cal.rms_px, cal.extrinsic_rms_px)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f"{p.name}.{os.getpid()}.tmp")  # two calibrating at once (a test suite's warm-up
    # and a launcher) each replace the file whole with its own: never one half-written by the other
    tmp.write_text(json.dumps(cal.to_json(), indent=1))
    tmp.replace(p)
    return cal
