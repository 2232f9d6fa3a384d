"""Sensor models of the MTV3 low-level board: IR proximity ranging and encoders.

Ground truth in, readings out (the high-level controller never sees ground truth).  IR sensors
are rays from the body edge; a reading is the distance to the nearest other body (circle) or
arena wall along the ray, or the sensor's range when nothing is within it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.params import RobotParams

__all__ = ["encoder_counts", "ir_ranges"]


def encoder_counts(wheel_angles: np.ndarray, p: RobotParams) -> np.ndarray:
    """Quadrature counts of wheel angles [rad] (floor, like a counter)."""
    return np.floor(wheel_angles * (p.encoder_counts / (2 * np.pi))).astype(np.int64)


@njit(cache=True)
def _ir_kernel(poses: np.ndarray, circles: np.ndarray, self_index: np.ndarray, angles: np.ndarray,
               arena: np.ndarray, body_r: float, rng: float, out: np.ndarray) -> None:
    xmin, ymin, xmax, ymax = arena[0], arena[1], arena[2], arena[3]
    near = np.empty(circles.shape[0], dtype=np.int64)
    for n in range(poses.shape[0]):
        px, py, th = poses[n, 0], poses[n, 1], poses[n, 2]
        reach = body_r + rng
        # the bodies a ray from this robot's edge can reach (centre within body + range + radius)
        k_near = 0
        for m in range(circles.shape[0]):
            lim = reach + circles[m, 2]
            dx, dy = px - circles[m, 0], py - circles[m, 1]
            if m != self_index[n] and abs(dx) <= lim and abs(dy) <= lim and dx * dx + dy * dy <= lim * lim:
                near[k_near] = m
                k_near += 1
        near_wall = (px - xmin < reach) or (xmax - px < reach) or (py - ymin < reach) or (ymax - py < reach)
        for k in range(angles.shape[0]):
            ux, uy = np.cos(th + angles[k]), np.sin(th + angles[k])
            ox, oy = px + body_r * ux, py + body_r * uy
            best = rng
            if near_wall:
                if ux > 0:
                    best = min(best, (xmax - ox) / ux)
                elif ux < 0:
                    best = min(best, (xmin - ox) / ux)
                if uy > 0:
                    best = min(best, (ymax - oy) / uy)
                elif uy < 0:
                    best = min(best, (ymin - oy) / uy)
                best = max(best, 0.0)
            for q in range(k_near):
                m = near[q]
                dx, dy = ox - circles[m, 0], oy - circles[m, 1]
                rho = circles[m, 2]
                if abs(dx) > rng + rho or abs(dy) > rng + rho:
                    continue
                b = ux * dx + uy * dy
                c = dx * dx + dy * dy - rho * rho
                if c <= 0.0:
                    best = 0.0
                    continue
                disc = b * b - c
                if disc < 0.0:
                    continue
                t = -b - np.sqrt(disc)
                if t >= 0.0 and t < best:
                    best = t
            out[n, k] = best


def ir_ranges(
    poses: np.ndarray,
    circles: np.ndarray,
    arena: tuple[float, float, float, float],
    p: RobotParams,
    self_index: np.ndarray | None = None,
) -> np.ndarray:
    """Distance from the body edge along each IR ray to the nearest circle or arena wall.

    poses (N, 3); circles (M, 3) rows x, y, radius (other robots and obstacles); ``self_index``
    (N,) the row of ``circles`` that is robot n itself (-1 if none).  Returns (N, K) in metres,
    ``p.ir_range`` where nothing is within range.
    """
    n = poses.shape[0]
    out = np.empty((n, len(p.ir_angles)))
    own = np.full(n, -1, dtype=np.int64) if self_index is None else np.asarray(self_index, dtype=np.int64)
    _ir_kernel(np.ascontiguousarray(poses, float), np.ascontiguousarray(circles, float).reshape(-1, 3), own,
               _angles(p.ir_angles), np.array(arena, float), p.body_radius, p.ir_range, out)
    return out


@lru_cache(maxsize=8)
def _angles(angles: tuple[float, ...]) -> np.ndarray:
    """The sensors' directions as an array, made once per parameter set (read-only)."""
    a = np.asarray(angles, float)
    a.flags.writeable = False
    return a
