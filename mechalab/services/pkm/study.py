"""The Robotenis rig's experiments, shared by the tests and ``bench/pkm_study.py``: static
tracking of a carried ball (error in mm, camera frame) and the hit rate over served balls, for
any rig options — the estimator (Kalman vs the seed's linear prediction), a dynamic model
error, a plant geometry with calibration errors."""

from __future__ import annotations

from typing import Any

import numpy as np

from mechalab.services.pkm.rig import PkmRig


def track(speed: float, axis: str = "circle", seconds: float = 4.0, **rig: Any) -> dict[str, float]:
    """Carry the ball at ``speed`` on ``axis`` and keep it at the target: the true tracking error
    after the 1 s acquisition transient (median, RMS, max, mm) and the joint loop's error."""
    r = PkmRig(**rig)
    r.step(200)
    r.set_mode("track")
    r.carry(speed, 0.15, axis)
    err, joint = [], []
    while r.t < seconds:
        r.step(20)
        if r.t > 1.0:
            err.append(np.linalg.norm(r.true_error))
            p, _ = r.ee()
            joint.append(np.linalg.norm(r.seg.eval(r.t)[0] - p))
    e = np.array(err) * 1e3
    return {"median_mm": float(np.median(e)), "rms_mm": float(np.sqrt((e ** 2).mean())), "max_mm": float(e.max()),
            "joint_mm": float(np.median(joint) * 1e3), "guard": r.guard, "saturated": r.saturated}


def hits(n: int, seed: int, interval: float = 2.2, **rig: Any) -> dict[str, float]:
    """Serve ``n`` balls in ``hit`` mode: hits, the paddle velocity error at impact (median m/s)
    and the offset from the paddle centre (median mm)."""
    r = PkmRig(seed=seed, **rig)
    r.step(200)
    r.set_mode("hit")
    r.serve(n, interval)
    while r.t < n * interval + 0.5:
        r.step(40)
    hit = [x for x in r.records if x.outcome == "hit"]
    dv = [float(np.linalg.norm(x.paddle_velocity - x.desired_paddle_velocity)) for x in hit]
    return {"served": r.served, "outcomes": len(r.records), "hits": len(hit),
            "dv_median": float(np.median(dv)) if dv else float("nan"),
            "dv_p90": float(np.percentile(dv, 90)) if dv else float("nan"),
            "offset_mm": float(np.median([x.offset for x in hit]) * 1e3) if hit else float("nan"),
            "saturated": r.saturated}
