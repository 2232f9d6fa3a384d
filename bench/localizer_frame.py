"""Render and detect time per 1280 x 1024 frame for 1, 4, 16, 64 robots, and the pose errors.

Baseline, on the same frames in the same run: a bare OpenCV pass — ``threshold`` +
``connectedComponentsWithStats`` over the full frame (what a detector does at the least before
any centroid, undistortion or pattern work).  Medians and p99 over ``--frames`` random fleets;
the detector uses the camera as calibrated from rendered checkerboards.  The last line is JSON
for the 16-robot case.  Targets: RMSE <= 2 mm and <= 0.5°, detect <= 5 ms, nothing misidentified.

    python bench/localizer_frame.py [--frames 200]
"""

from __future__ import annotations

import argparse
import json
import time

import cv2
import numpy as np

from mechalab.services.localizer.calibration import load_or_calibrate
from mechalab.services.localizer.detect import Detector
from mechalab.services.localizer.render import Body, Renderer


def fleet(rng: np.random.Generator, n: int) -> list[Body]:
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        p = (rng.uniform(-1.85, 1.85), rng.uniform(-1.45, 1.45), rng.uniform(-np.pi, np.pi))
        if all(np.hypot(p[0] - q[0], p[1] - q[1]) >= 0.172 for q in poses):
            poses.append(p)
    speed = rng.uniform(0.0, 0.6, n)  # a moving fleet: some motion blur
    ids = rng.choice(252, n, replace=False)
    return [Body(int(i), *p, v=float(v), omega=float(rng.uniform(-1, 1)))
            for i, p, v in zip(ids, poses, speed, strict=True)]


def ms(xs: list[float]) -> tuple[float, float]:
    a = np.array(xs) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def run(n: int, frames: int, det: Detector, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    ren = Renderer(seed=seed)
    t_render, t_detect, t_base = [], [], []
    pos, head = [], []
    found = total = wrong = 0
    thr = det.s.threshold
    for _ in range(frames):
        bodies = fleet(rng, n)
        t = time.perf_counter()
        img = ren.render(bodies)
        t_render.append(time.perf_counter() - t)
        t = time.perf_counter()
        _, mask = cv2.threshold(img, thr, 255, cv2.THRESH_BINARY)
        cv2.connectedComponentsWithStats(mask, connectivity=8)
        t_base.append(time.perf_counter() - t)
        t = time.perf_counter()
        dets = det.detect(img)
        t_detect.append(time.perf_counter() - t)
        truth = {b.robot: b for b in bodies}
        total += n
        for d in dets:
            b = truth.get(d.robot)
            if b is None or np.hypot(d.x - b.x, d.y - b.y) > 0.02:
                wrong += 1
                continue
            found += 1
            pos.append(np.hypot(d.x - b.x, d.y - b.y))
            head.append(float(np.angle(np.exp(1j * (d.theta - b.theta)))))
    d50, d99 = ms(t_detect)
    r50, r99 = ms(t_render)
    b50, b99 = ms(t_base)
    return {"robots": n, "render_ms_p50": r50, "render_ms_p99": r99, "detect_ms_p50": d50, "detect_ms_p99": d99,
            "baseline_ms_p50": b50, "baseline_ms_p99": b99, "ratio": d50 / b50,
            "position_rmse_mm": float(np.sqrt(np.mean(np.square(pos)))) * 1e3 if pos else None,
            "heading_rmse_deg": float(np.degrees(np.sqrt(np.mean(np.square(head))))) if head else None,
            "detection_rate": found / total, "misidentified": wrong}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    cal = load_or_calibrate()
    det = Detector(cal.camera)
    run(4, 3, det, 0)  # compile the kernels
    results = {}
    for n in (1, 4, 16, 64):
        r = run(n, args.frames if n <= 16 else max(20, args.frames // 4), det, n)
        results[n] = r
        print(f"{n:3d} robots: render {r['render_ms_p50']:5.2f} ms (p99 {r['render_ms_p99']:5.2f})  detect "
              f"{r['detect_ms_p50']:5.2f} ms (p99 {r['detect_ms_p99']:5.2f})  baseline threshold+CC "
              f"{r['baseline_ms_p50']:5.2f} ms  ratio {r['ratio']:4.2f}  RMSE {r['position_rmse_mm']:.3f} mm "
              f"{r['heading_rmse_deg']:.3f} deg  detected {100 * r['detection_rate']:.1f} %  "
              f"misidentified {r['misidentified']}", flush=True)
    r16 = results[16]
    met = (r16["position_rmse_mm"] <= 2 and r16["heading_rmse_deg"] <= 0.5 and r16["detect_ms_p50"] <= 5
           and r16["misidentified"] == 0)
    print(f"targets at 16 robots (RMSE <= 2 mm, <= 0.5 deg, detect <= 5 ms, none misidentified): "
          f"{'met' if met else 'NOT met'}")
    print(json.dumps({k: r16[k] for k in ("robots", "detect_ms_p50", "detect_ms_p99", "baseline_ms_p50", "ratio",
                                          "position_rmse_mm", "heading_rmse_deg", "detection_rate", "misidentified")}))


if __name__ == "__main__":
    main()
