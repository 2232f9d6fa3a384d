"""Pose estimation on the high-level controller: camera poses + odometry, vectorized over robots.

The camera pose of a robot is the truth at its *capture* time, which arrives tens of ms later.
Between frames the robot dead-reckons from its encoders and gyro (100 Hz from the low-level
board).  The estimate now is the camera pose composed with the odometry motion since the capture
time — latency compensated, and exact when the odometry is.  Heading increments blend gyro and
wheel odometry (``gyro_weight``).  A pose older than ``stale_after`` (180 ms) is stale
(REFERENCE §A, issue 3: the controller then commands zero): 180 ms, not 200, so that with the
control tick (20 ms) a robot whose poses stop is STALE within 200 ms of the last one.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.params import MTV3, RobotParams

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


class Odometry(NamedTuple):
    """The dead reckoning of N robots, written in place by :func:`_odometry`."""

    odo: np.ndarray  # (N, 3) the odometry pose in its own (drifting) frame
    last_enc: np.ndarray  # (N, 2) the last encoder counts
    have_enc: np.ndarray  # (N,) whether there are any
    t_odo: np.ndarray  # (N,) [s] their time
    hist: np.ndarray  # (N, H, 4) ring of (t, x, y, θ)
    k: np.ndarray  # (N,) the ring's write index
    vel: np.ndarray  # (N, 2) v [m/s], ω [rad/s] measured from the wheels


@njit(cache=True)
def _odometry(idx: np.ndarray, t: np.ndarray, enc: np.ndarray, gyro: np.ndarray, speed: np.ndarray, wheels: np.ndarray,
              odo: np.ndarray, last_enc: np.ndarray, have_enc: np.ndarray, t_odo: np.ndarray, hist: np.ndarray,
              k: np.ndarray, vel: np.ndarray) -> None:
    """Dead reckoning: midpoint integration of the encoder increments, heading blended with the gyro
    (``wheels`` = wheel radius, half track, encoder counts per turn, gyro weight; then the fields
    of :class:`Odometry`, spread: numba types each array in C, a named tuple in Python)."""
    r, b, cpr, gw = wheels[0], wheels[1], wheels[2], wheels[3]
    nh = hist.shape[1]
    for j in range(idx.size):
        i = idx[j]
        ds = dth = 0.0
        if have_enc[i]:
            dl = (enc[j, 0] - last_enc[i, 0] + 2**31) % 2**32 - 2**31
            dr = (enc[j, 1] - last_enc[i, 1] + 2**31) % 2**32 - 2**31
            phl, phr = dl * (2 * np.pi / cpr), dr * (2 * np.pi / cpr)
            ds = r * (phl + phr) / 2
            dth = r * (phr - phl) / (2 * b)
            dt = t[j] - t_odo[i]
            if np.isfinite(dt) and 0.0 < dt <= 0.1:
                dth = (1 - gw) * dth + gw * gyro[j] * dt
        mid = odo[i, 2] + dth / 2
        odo[i, 0] += ds * np.cos(mid)
        odo[i, 1] += ds * np.sin(mid)
        odo[i, 2] += dth
        last_enc[i, 0], last_enc[i, 1] = enc[j, 0], enc[j, 1]
        have_enc[i] = True
        t_odo[i] = t[j]
        slot = k[i] % nh
        hist[i, slot, 0] = t[j]
        hist[i, slot, 1], hist[i, slot, 2], hist[i, slot, 3] = odo[i, 0], odo[i, 1], odo[i, 2]
        k[i] += 1
        vel[i, 0] = r * (speed[j, 0] + speed[j, 1]) / 2
        vel[i, 1] = r * (speed[j, 1] - speed[j, 0]) / (2 * b)


@njit(cache=True)
def _odo_at(idx: np.ndarray, t: np.ndarray, hist: np.ndarray, odo: np.ndarray, out: np.ndarray) -> None:
    """Odometry poses at times ``t``: linear interpolation in each robot's history (clamped at its ends)."""
    for j in range(idx.size):
        i = idx[j]
        t0, t1 = -np.inf, np.inf
        j0 = j1 = -1
        for s in range(hist.shape[1]):
            ts = hist[i, s, 0]
            if not np.isfinite(ts):
                continue
            if ts <= t[j] and ts > t0:
                t0, j0 = ts, s
            elif ts > t[j] and ts < t1:
                t1, j1 = ts, s
        for c in range(3):
            if j0 >= 0 and j1 >= 0:
                w = (t[j] - t0) / (t1 - t0)
                out[j, c] = hist[i, j0, c + 1] + w * (hist[i, j1, c + 1] - hist[i, j0, c + 1])
            elif j0 >= 0:
                out[j, c] = hist[i, j0, c + 1]
            elif j1 >= 0:
                out[j, c] = hist[i, j1, c + 1]
            else:
                out[j, c] = odo[i, c]


@njit(cache=True)
def _take_camera(idx: np.ndarray, tc: np.ndarray, poses: np.ndarray, emax: float, cam: np.ndarray, t_cam: np.ndarray,
                 odo_at_cam: np.ndarray, used: np.ndarray, ignored: np.ndarray, hist: np.ndarray, odo: np.ndarray,
                 vel: np.ndarray, t_odo: np.ndarray, newer: np.ndarray) -> None:
    """PoseEstimator.on_camera in one pass: per robot, a pose newer than the one in use is taken
    with the odometry pose at its capture (interpolated in the history, or dead-reckoned past the
    newest sample at the measured wheel speeds, midpoint heading, at most ``emax``: a camera frame
    can arrive before the report that follows its capture; held at the newest sample, the estimate
    led the body by v·(t − t_odo) — 0.75 mm on the 0.25 m/s circle when the board's reports fell
    7 ms after the camera's captures, none when they fell before them)."""
    one_i = np.empty(1, dtype=np.int64)
    one_t = np.empty(1)
    at = np.empty((1, 3))
    for a in range(idx.size):
        i = idx[a]
        newer[a] = tc[a] > t_cam[i]
        if not newer[a]:
            ignored[i] += 1
            continue
        used[i] += 1
        cam[i, 0], cam[i, 1], cam[i, 2] = poses[a, 0], poses[a, 1], poses[a, 2]
        t_cam[i] = tc[a]
        one_i[0], one_t[0] = i, tc[a]
        _odo_at(one_i, one_t, hist, odo, at)
        if tc[a] > t_odo[i]:
            dt = tc[a] - t_odo[i]
            dt = min(max(dt if np.isfinite(dt) else 0.0, 0.0), emax)
            mid = odo[i, 2] + 0.5 * vel[i, 1] * dt
            ds = vel[i, 0] * dt
            at[0, 0], at[0, 1] = odo[i, 0] + ds * np.cos(mid), odo[i, 1] + ds * np.sin(mid)
            at[0, 2] = odo[i, 2] + vel[i, 1] * dt
        odo_at_cam[i, 0], odo_at_cam[i, 1], odo_at_cam[i, 2] = at[0, 0], at[0, 1], at[0, 2]


@njit(cache=True)
def _pose_now(cam: np.ndarray, odo_at_cam: np.ndarray, odo: np.ndarray, vel: np.ndarray, t_odo: np.ndarray,
              t: float, emax: float, out: np.ndarray) -> None:
    """cam ⊕ (odo_at_cam⁻¹ ⊕ odo(t)) per robot, odo(t) dead-reckoned from the last report (NaN t:
    at the last report) — ``se2_compose(cam, se2_between(odo_at_cam, odo))`` in one pass."""
    for i in range(cam.shape[0]):
        ox, oy, oth = odo[i, 0], odo[i, 1], odo[i, 2]
        if not np.isnan(t):
            dt = t - t_odo[i]
            dt = min(max(dt if np.isfinite(dt) else 0.0, 0.0), emax)
            mid = oth + 0.5 * vel[i, 1] * dt
            ds = vel[i, 0] * dt
            ox, oy, oth = ox + ds * np.cos(mid), oy + ds * np.sin(mid), oth + vel[i, 1] * dt
        c, s = np.cos(odo_at_cam[i, 2]), np.sin(odo_at_cam[i, 2])
        dx, dy = ox - odo_at_cam[i, 0], oy - odo_at_cam[i, 1]
        bx, by, bth = c * dx + s * dy, -s * dx + c * dy, oth - odo_at_cam[i, 2]
        c, s = np.cos(cam[i, 2]), np.sin(cam[i, 2])
        out[i, 0] = cam[i, 0] + c * bx - s * by
        out[i, 1] = cam[i, 1] + s * bx + c * by
        out[i, 2] = cam[i, 2] + bth


@njit(cache=True)
def _views_update(egos: np.ndarray, t_capture: float, ids: np.ndarray, xy: np.ndarray, pos: np.ndarray,
                  vel: np.ndarray, tt: np.ndarray, beta: float) -> None:
    """α-β update of what egos saw of robots ``ids`` (NeighborViews.update, one pair at a time)."""
    for a in range(egos.size):
        e = egos[a]
        for b in range(ids.size):
            j = ids[b]
            dt = t_capture - tt[e, j]
            if not dt > 0:
                continue  # not newer: nothing changes
            for c in range(2):
                if 1e-6 < dt < 0.5:
                    vel[e, j, c] = (1 - beta) * vel[e, j, c] + beta * (xy[b, c] - pos[e, j, c]) / dt
                elif dt >= 0.5:
                    vel[e, j, c] = 0.0
                pos[e, j, c] = xy[b, c]
            tt[e, j] = t_capture


@njit(cache=True)
def _views_scene(tt: np.ndarray, pos: np.ndarray, vel: np.ndarray, egos: np.ndarray, t: float,
                 forget: float, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NeighborViews.scene_arrays: the ids some ego knows (seen within ``forget``, not itself),
    their positions extrapolated to ``t`` and velocities as each ego sees them, and who knows whom.
    ``seen``: the ids ever seen, ascending (no other column can be known)."""
    n = tt.shape[0]
    m = seen.size
    known = np.zeros((n, m), dtype=np.bool_)
    anyone = np.zeros(m, dtype=np.bool_)
    for i in range(n):
        for a in range(m):
            j = seen[a]
            if t - tt[i, j] < forget and j != egos[i]:
                known[i, a] = True
                anyone[a] = True
    cols = np.flatnonzero(anyone)
    k = cols.size
    p_out = np.empty((n, k, 2))
    v_out = np.empty((n, k, 2))
    m_out = np.empty((n, k), dtype=np.bool_)
    for i in range(n):
        for a in range(k):
            j = seen[cols[a]]
            dt = t - tt[i, j]
            dt = 0.0 if np.isnan(dt) else min(max(dt, 0.0), forget)  # np.clip, then NaN -> 0
            for c in range(2):
                v_out[i, a, c] = vel[i, j, c]
                p_out[i, a, c] = pos[i, j, c] + vel[i, j, c] * dt
            m_out[i, a] = known[i, cols[a]]
    return p_out, v_out, m_out


class PoseEstimator:
    HISTORY = 64  # odometry samples kept (0.64 s at 100 Hz) for latency compensation
    EXTRAPOLATE_MAX = 0.05  # [s] the estimate is dead-reckoned forward at most this far past the last report

    def __init__(self, n: int, p: RobotParams = MTV3, gyro_weight: float = 0.3, stale_after: float = 0.18) -> None:
        self.n = n
        self.p = p
        self.gyro_weight = gyro_weight
        self.stale_after = stale_after
        self.camera_used = np.zeros(n, dtype=np.int64)  # camera poses taken
        self.older_ignored = np.zeros(n, dtype=np.int64)  # camera poses not newer than the one in use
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
        # the same arrays, as the compiled dead reckoning takes them (never rebound)
        self._odometry = Odometry(self.odo, self.last_enc, self.have_enc, self.t_odo, self.hist, self.k, self.vel)
        self._wheels = np.array([p.wheel_radius, p.half_track, float(p.encoder_counts), gyro_weight])

    def on_odometry(self, idx: np.ndarray, t: np.ndarray | float, enc: np.ndarray, gyro: np.ndarray,
                    speed: np.ndarray) -> None:
        """Low-level reports of robots ``idx`` (K,) measured at times ``t`` (K,) or one time for all:
        encoders (K, 2; 32-bit wrapping), gyro (K,) [rad/s], wheel speeds (K, 2) [rad/s].  ``t`` is
        when the board measured (sent) them — the arrival less the frame's wire time — so that the
        odometry at a camera frame's capture instant is taken from the right sample."""
        idx = np.asarray(idx, dtype=np.int64)
        if np.isscalar(t) or np.ndim(t) == 0:
            t = np.full(idx.shape, float(t))  # type: ignore[arg-type]
        else:
            t = np.ascontiguousarray(np.broadcast_to(t, idx.shape), dtype=float)
        _odometry(idx, t, np.asarray(enc, dtype=np.int64), np.asarray(gyro, dtype=float),
                  np.asarray(speed, dtype=float), self._wheels, *self._odometry)

    def on_camera(self, idx: np.ndarray, t_capture: np.ndarray | float, poses: np.ndarray) -> np.ndarray:
        """Camera poses (K, 3) of robots ``idx``; older than the one in use are ignored.  Returns
        which were taken."""
        idx = np.asarray(idx, dtype=np.int64)
        tc = np.ascontiguousarray(np.broadcast_to(np.asarray(t_capture, float), idx.shape))
        newer = np.empty(idx.shape, dtype=np.bool_)
        _take_camera(idx, tc, np.ascontiguousarray(poses, float), self.EXTRAPOLATE_MAX, self.cam, self.t_cam,
                     self.odo_at_cam, self.camera_used, self.older_ignored, self.hist, self.odo, self.vel, self.t_odo,
                     newer)
        return newer

    def pose(self, t: float | None = None) -> np.ndarray:
        """(N, 3) estimate: camera pose ⊕ odometry motion since its capture — at time ``t``, the
        odometry dead-reckoned forward from its last report at the measured wheel speeds (at most
        ``EXTRAPOLATE_MAX``: a report is up to a board tick plus the link old when the controller
        runs; without it the estimate lags the body by v·that age), or at the last report (None)."""
        out = np.empty((self.n, 3))
        _pose_now(self.cam, self.odo_at_cam, self.odo, self.vel, self.t_odo, np.nan if t is None else float(t),
                  self.EXTRAPOLATE_MAX, out)
        return out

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
        self._ego_ids = np.asarray(self.egos, dtype=np.int64)
        self._ever = np.zeros(255, dtype=np.bool_)
        self._seen = np.zeros(0, dtype=np.int64)  # the ids ever seen, ascending (scene_arrays looks at these only)

    def update(self, egos: np.ndarray, t_capture: float, ids: np.ndarray, xy: np.ndarray) -> None:
        """Egos ``egos`` (E,) saw robots ``ids`` (K,) at positions ``xy`` (K, 2) captured at ``t_capture``."""
        if ids.size == 0:
            return
        ids = np.asarray(ids, dtype=np.int64)
        if not self._ever[ids].all():
            self._ever[ids] = True
            self._seen = np.flatnonzero(self._ever)
        _views_update(np.asarray(egos, dtype=np.int64), float(t_capture), ids, np.ascontiguousarray(xy, dtype=float),
                      self.pos, self.vel, self.t, self.beta)

    def scene_arrays(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """others (N, K, 2), velocities (N, K, 2) extrapolated to ``t``, mask (N, K): the K robot ids
        some ego knows (seen within ``forget_after``, itself excluded)."""
        return _views_scene(self.t, self.pos, self.vel, self._ego_ids, float(t), self.forget_after, self._seen)
