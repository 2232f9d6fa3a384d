"""What the parallel robot rig can be asked to do: a command outside its range is refused — by
``lab pkm`` before anything is sent (exit 2) and by the service (a refused ack) — naming the
field, its value and the range.

* track: the wanted ball position (camera frame) must be one the camera can see and measure: its
  depth within the detector's working range ``DEPTH`` (nearer, the ball's image no longer fits
  the frame; farther, its 3-D position from its size is poor — RMS 8 mm at 0.6 m), and the whole
  ball's image inside the 320 × 240 frame; n (periods for the error to vanish) in 1 … 100;
* hit: the wanted relative velocity no faster than the planner's MVS;
* track, hit: ``estimator`` the index of one of ``estimator.ESTIMATORS`` (0 kalman, 1 linear);
* serve: 1 … 1000 balls, 0.5 … 60 s apart, an apex spread of at most 0.2 m; carried on a path:
  a speed up to 2 m/s (the tracking tests' range), a radius up to the workspace's 0.25 m.
"""

from __future__ import annotations

import math

import numpy as np

from mechalab.protocol.messages import PkmCommand
from mechalab.services.pkm.ball import BALL_RADIUS
from mechalab.services.pkm.camera import CX, CY, FOCAL
from mechalab.services.pkm.estimator import ESTIMATORS
from mechalab.services.pkm.kinematics import WS_RADIUS
from mechalab.services.pkm.planner import MVS

__all__ = ["DEPTH", "check_command"]

DEPTH = (0.15, 0.70)  # [m] along the optical axis


def _in_view(p: np.ndarray) -> str | None:
    x, y, z = (float(v) for v in p)
    if not DEPTH[0] <= z <= DEPTH[1]:
        return f"target depth z = {z:.3f} m outside the camera's working range [{DEPTH[0]}, {DEPTH[1]}] m"
    r_px = FOCAL * math.tan(math.asin(min(BALL_RADIUS / math.sqrt(x * x + y * y + z * z), 1.0)))
    u, v = FOCAL * x / z, FOCAL * y / z
    if abs(u) + r_px > CX or abs(v) + r_px > CY:
        return (f"target ({x:.3f}, {y:.3f}, {z:.3f}) m puts the ball's image outside the frame (lateral range at "
                f"z = {z:.2f} m: |x| ≤ {(CX - r_px) * z / FOCAL:.3f} m, |y| ≤ {(CY - r_px) * z / FOCAL:.3f} m)")
    return None


def check_command(c: PkmCommand) -> str | None:
    """Why the rig cannot do ``c`` (None: it can)."""
    p = c.params
    if "estimator" in p and (c.action not in ("track", "hit") or p["estimator"] not in range(len(ESTIMATORS))):
        return (f"estimator = {p['estimator']:g}: 0 ({ESTIMATORS[0]}) or 1 ({ESTIMATORS[1]}), with track or hit"
                if c.action in ("track", "hit") else f"estimator: only with track or hit, not {c.action}")
    if c.action == "track":
        if "n" in p and not 1.0 <= p["n"] <= 100.0:
            return f"n = {p['n']:g} outside [1, 100] periods"
        if c.target is not None:
            return _in_view(np.asarray(c.target, float))
    if c.action == "hit" and c.velocity is not None:
        speed = float(np.linalg.norm(c.velocity))
        if speed > MVS:
            return f"relative velocity {speed:.2f} m/s above the planner's MVS = {MVS:g} m/s"
    if c.action == "serve":
        if p.get("path", 0.0):
            checks = (("speed", 0.0, 2.0, "m/s"), ("radius", 0.0, WS_RADIUS, "m"))
        else:
            checks = (("count", 1.0, 1000.0, ""), ("interval", 0.5, 60.0, "s"), ("spread", 0.0, 0.2, "m"))
        for name, lo, hi, unit in checks:
            if name in p and not lo <= p[name] <= hi:
                return f"{name} = {p[name]:g} outside [{lo:g}, {hi:g}] {unit}".rstrip()
    return None
