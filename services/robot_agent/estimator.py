"""Pose estimation on the high-level controller: camera poses + odometry, vectorized over robots.

The camera pose of a robot is the truth at its *capture* time, which arrives tens of ms later.
Between frames the robot dead-reckons from its encoders and gyro (100 Hz from the low-level
board).  The estimate now is the camera pose composed with the odometry motion since the capture
time — latency compensated, and exact when the odometry is.  Heading increments blend gyro and
wheel odometry (``gyro_weight``).  A pose older than ``stale_after`` is stale (REFERENCE §A, issue 3:
the controller then commands zero).
"""

from __future__ import annotations

import numpy as np

from services.robot_agent.params import MTV3, RobotParams

__all__ = ["NeighborViews", "PoseEstimator", "se2_between", "se2_compose"]


def se2_compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊕ b for poses (..., 3)."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     a[..., 2] + b[..., 2]], axis=-1)


def se2_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a⁻¹ ⊕ b: the motion from pose a to pose b, in a's frame."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, b[..., 2] - a[..., 2]], axis=-1)


class PoseEstimator:
    HISTORY = 64  # odometry samples kept (0.64 s at 100 Hz) for latency compensation

    def __init__(self, n: int, p: RobotParams = MTV3, gyro_weight: float = 0.3, stale_after: float = 0.2) -> None:
        self.n = n
        self.p = p
        self.gyro_weight = gyro_weight
        self.stale_after = stale_after
        self.odo = np.zeros((n, 3))  # odometry pose in its own (drifting) frame
        self.last_enc = np.zeros((n, 2), dtype=np.int64)
        self.have_enc = np.zeros(n, dtype=bool)
        self.t_odo = np.full(n, -np.inf)
        self.hist = np.full((n, self.HISTORY, 4), np.nan)  # t, x, y, θ of the odometry pose
        self.k = np.zeros(n, dtype=np.int64)
        self.cam = np.zeros((n, 3))  # last camera pose
        self.t_cam = np.full(n, -np.inf)  # its capture time
        self.odo_at_cam = np.zeros((n, 3))
        self.vel = np.zeros((n, 2))  # measured v, ω from the wheels

    def on_odometry(self, idx: np.ndarray, t: float, enc: np.ndarray, gyro: np.ndarray, speed: np.ndarray) -> None:
        """Low-level reports of robots ``idx`` (K,) at time ``t``: encoders (K, 2; 32-bit wrapping),
        gyro (K,) [rad/s], wheel speeds (K, 2) [rad/s]."""
        p = self.p
        idx = np.asarray(idx)
        e = np.asarray(enc, dtype=np.int64)
        had = self.have_enc[idx]
        d = (e - self.last_enc[idx] + 2**31) % 2**32 - 2**31
        dphi = np.where(had[:, None], d, 0) * (2 * np.pi / p.encoder_counts)
        ds = p.wheel_radius * (dphi[:, 0] + dphi[:, 1]) / 2
        dth_enc = p.wheel_radius * (dphi[:, 1] - dphi[:, 0]) / (2 * p.half_track)
        dt = t - self.t_odo[idx]
        use_gyro = np.isfinite(dt) & (dt > 0) & (dt <= 0.1)
        dth = np.where(use_gyro, (1 - self.gyro_weight) * dth_enc + self.gyro_weight * np.asarray(gyro) *
                       np.where(use_gyro, dt, 0.0), dth_enc)
        mid = self.odo[idx, 2] + dth / 2
        self.odo[idx] += np.column_stack([ds * np.cos(mid), ds * np.sin(mid), dth])
        self.last_enc[idx] = e
        self.have_enc[idx] = True
        self.t_odo[idx] = t
        slot = self.k[idx] % self.HISTORY
        self.hist[idx, slot, 0] = t
        self.hist[idx, slot, 1:] = self.odo[idx]
        self.k[idx] += 1
        r, b = p.wheel_radius, p.half_track
        sp = np.asarray(speed, float)
        self.vel[idx] = np.column_stack([r * (sp[:, 0] + sp[:, 1]) / 2, r * (sp[:, 1] - sp[:, 0]) / (2 * b)])

    def _odo_at(self, idx: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Odometry poses of robots ``idx`` at times ``t`` (K,), interpolated in their histories."""
        h = self.hist[idx]  # (K, H, 4)
        ts = h[:, :, 0]
        valid = np.isfinite(ts)
        out = self.odo[idx].copy()
        if not valid.any():
            return out
        tt = t[:, None]
        before = np.where(valid & (ts <= tt), ts, -np.inf)
        after = np.where(valid & (ts > tt), ts, np.inf)
        j0 = np.argmax(before, axis=1)
        j1 = np.argmin(after, axis=1)
        k = np.arange(len(idx))
        t0, t1 = before[k, j0], after[k, j1]
        p0, p1 = h[k, j0, 1:], h[k, j1, 1:]
        has0, has1 = np.isfinite(t0), np.isfinite(t1)
        w = np.where(has0 & has1, (t - t0) / np.where(has0 & has1, t1 - t0, 1.0), 0.0)
        interp = p0 + w[:, None] * (p1 - p0)
        out = np.where((has0 & has1)[:, None], interp, np.where(has0[:, None], p0, np.where(has1[:, None], p1, out)))
        return out

    def on_camera(self, idx: np.ndarray, t_capture: np.ndarray | float, poses: np.ndarray) -> np.ndarray:
        """Camera poses (K, 3) of robots ``idx``; older than the one in use are ignored.  Returns
        which were taken."""
        idx = np.asarray(idx)
        tc = np.broadcast_to(np.asarray(t_capture, float), idx.shape)
        newer = tc > self.t_cam[idx]
        if newer.any():
            j = idx[newer]
            self.cam[j] = np.asarray(poses, float)[newer]
            self.t_cam[j] = tc[newer]
            self.odo_at_cam[j] = self._odo_at(j, tc[newer])
        return newer

    def pose(self) -> np.ndarray:
        """(N, 3) current estimate: camera pose ⊕ odometry motion since its capture."""
        return se2_compose(self.cam, se2_between(self.odo_at_cam, self.odo))

    def age(self, t: float) -> np.ndarray:
        """Seconds since the capture of the camera pose in use (inf: none yet)."""
        return t - self.t_cam

    def stale(self, t: float) -> np.ndarray:
        return self.age(t) > self.stale_after


class NeighborViews:
    """What each ego robot knows of the other robots, from its own pose subscription.

    Positions and α-β-filtered velocities per (ego, robot id); a robot not seen for
    ``forget_after`` seconds is forgotten.
    """

    def __init__(self, egos: list[int], beta: float = 0.3, forget_after: float = 1.0) -> None:
        self.egos = list(egos)
        self.n = len(egos)
        self.pos = np.zeros((self.n, 255, 2))
        self.vel = np.zeros((self.n, 255, 2))
        self.t = np.full((self.n, 255), -np.inf)
        self.beta = beta
        self.forget_after = forget_after

    def update(self, egos: np.ndarray, t_capture: float, ids: np.ndarray, xy: np.ndarray) -> None:
        """Egos ``egos`` (E,) saw robots ``ids`` (K,) at positions ``xy`` (K, 2) captured at ``t_capture``."""
        if ids.size == 0:
            return
        e = np.asarray(egos)[:, None]
        j = np.asarray(ids)[None, :]
        dt = t_capture - self.t[e, j]  # (E, K)
        fresh = (dt > 1e-6) & (dt < 0.5)
        new_v = (xy[None] - self.pos[e, j]) / np.where(fresh, dt, 1.0)[..., None]
        old_v = self.vel[e, j]
        vel = np.where(fresh[..., None], (1 - self.beta) * old_v + self.beta * new_v,
                       np.where((dt >= 0.5)[..., None], 0.0, old_v))
        newer = dt > 0
        self.vel[e, j] = np.where(newer[..., None], vel, old_v)
        self.pos[e, j] = np.where(newer[..., None], xy[None], self.pos[e, j])
        self.t[e, j] = np.where(newer, t_capture, self.t[e, j])

    def scene_arrays(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """others (N, K, 2), velocities (N, K, 2) extrapolated to ``t``, mask (N, K)."""
        known = (t - self.t) < self.forget_after
        for i, ego in enumerate(self.egos):
            known[i, ego] = False
        cols = np.flatnonzero(known.any(axis=0))
        dt = np.clip(t - self.t[:, cols], 0.0, self.forget_after)[..., None]
        vel = self.vel[:, cols]
        pos = self.pos[:, cols] + vel * np.where(np.isfinite(dt), dt, 0.0)
        return pos, vel, known[:, cols]
