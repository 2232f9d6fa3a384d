"""Robotenis: the ball estimator (Kalman filter vs the seed's linear prediction, eq. 74) and a
robot built with calibration errors (the plant's geometry drawn within the tolerances of
``mechalab/services/pkm/calibration.py``, the controller on the nominal one).

Prints, per case, the static tracking error of a carried ball (median mm at 0, 0.5 and 1 m/s),
the hits over served balls and the paddle-velocity error at impact; for the calibration cases
also the positioning error of the nominal model alone (where it thinks the platform is at the
home joint angles, against where it is) and how far the joint loop misses its planned world
position — what the visual loop wins back.  The baseline is the nominal robot with the Kalman
filter, measured in the same run; ratios are against it.  The last line is JSON.

    python bench/pkm_study.py [--balls 25] [--geometries 5] [--workers 2] [--seconds 4] [--scales 1,3]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from mechalab.services.pkm.calibration import Geometry
from mechalab.services.pkm.study import hits, track

SPEEDS = (0.0, 0.5, 1.0)


def case(job: tuple[str, str, int | None, float, int, float]) -> tuple[str, dict[str, Any]]:
    name, est, geo_seed, scale, balls, seconds = job
    g = None if geo_seed is None else Geometry.drawn(geo_seed, scale)
    kw: dict[str, Any] = {"estimator": est, "geometry": g}
    out: dict[str, Any] = {f"track_{v:g}_mm": track(v, "circle", seconds, **kw)["median_mm"] for v in SPEEDS}
    out["joint_mm"] = track(1.0, "circle", seconds, **kw)["joint_mm"]
    hs = [hits(balls, s, **kw) for s in (0, 1)]
    out["hits"] = sum(h["hits"] for h in hs)
    out["served"] = sum(h["served"] for h in hs)
    out["dv_median"] = statistics.median(h["dv_median"] for h in hs)
    out["offset_mm"] = statistics.median(h["offset_mm"] for h in hs)
    out["model_error_mm"] = 0.0 if g is None else g.home_error() * 1e3
    return name, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--balls", type=int, default=25, help="served balls per seed (two seeds)")
    ap.add_argument("--geometries", type=int, default=5, help="drawn robots per tolerance scale")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of each carried-ball tracking run")
    ap.add_argument("--scales", default="1,3", help="tolerance scales of the drawn robots, comma separated")
    a = ap.parse_args()
    scales = [float(x) for x in a.scales.split(",")]
    jobs = [("nominal kalman", "kalman", None, 0.0, a.balls, a.seconds),
            ("nominal linear", "linear", None, 0.0, a.balls, a.seconds)]
    for scale in scales:
        jobs += [(f"built ×{scale:g} tol #{s}", "kalman", s, scale, a.balls, a.seconds) for s in range(a.geometries)]
    with ProcessPoolExecutor(a.workers) as ex:
        res = dict(ex.map(case, jobs))
    base = res["nominal kalman"]
    print(f"{'case':22} {'track 0/0.5/1 m/s mm':>22} {'hits':>7} {'dv m/s':>7} {'offset mm':>9} "
          f"{'model mm':>8} {'joint mm':>8} {'ratio 1 m/s':>11}")
    for name, r in res.items():
        print(f"{name:22} {r['track_0_mm']:6.2f}/{r['track_0.5_mm']:6.2f}/{r['track_1_mm']:6.2f}   "
              f"{r['hits']:3d}/{r['served']:<3d} {r['dv_median']:7.3f} {r['offset_mm']:9.2f} "
              f"{r['model_error_mm']:8.2f} {r['joint_mm']:8.2f} {r['track_1_mm'] / base['track_1_mm']:11.2f}")
    summary: dict[str, Any] = {"nominal_kalman": base, "nominal_linear": res["nominal linear"]}
    for scale in scales:
        rs = [r for n, r in res.items() if n.startswith(f"built ×{scale:g} ")]
        summary[f"built_x{scale:g}"] = {k: round(statistics.median(r[k] for r in rs), 3)
                                        for k in ("track_1_mm", "model_error_mm", "joint_mm", "offset_mm")}
        summary[f"built_x{scale:g}"]["hits"] = sum(r["hits"] for r in rs)
        summary[f"built_x{scale:g}"]["served"] = sum(r["served"] for r in rs)
    print(json.dumps(_no_nan(summary)))


def _no_nan(x: Any) -> Any:
    """NaN (a median of no hits) as null: JSON has no NaN."""
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    return None if isinstance(x, float) and math.isnan(x) else x


if __name__ == "__main__":
    main()
