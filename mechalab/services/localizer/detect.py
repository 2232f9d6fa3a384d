"""Find the robots in a camera frame: LED blobs -> world points -> marker patterns -> id, x, y, θ.

1. **Blobs**: threshold; connected components on a 4x-downsampled mask (cheap) give regions; in each
   region at full resolution the connected components of a lower threshold (OpenCV) that hold a
   pixel above the first separate the LEDs and give intensity-weighted sub-pixel centroids
   (weights: the level above the floor, tails included down to the lower threshold).
2. **World points**: centroids undistorted with the *calibrated* intrinsics, then mapped by the
   homography of the marker plane (calibrated extrinsics, LED board height).
3. **Patterns** (``markers.py``): every heavy blob (twice a small LED's light) is a centre candidate;
   exactly one blob must sit at the anchor radius (heading), every other blob within the
   pattern radius must fall in a code slot, five slots must be lit, and the fit of the model to
   the LEDs must leave < 3 mm residual.  Anything else — a missing, extra or misplaced LED, a blob
   claimed twice, an id seen twice — is not found, never a wrong robot.
4. **Pose**: weighted least-squares (Procrustes) fit of the pattern to all its LEDs.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from mechalab.services.localizer.camera import MARKER_HEIGHT, CameraModel
from mechalab.services.localizer.markers import ANCHOR_RADIUS, CODE_RADIUS, SLOT_ANGLES, code_of, id_of

__all__ = ["Detection", "Detector", "DetectorSettings"]

CELL = np.ones((4, 4), np.uint8)  # the coarse grid's cell [px]


def neighbours_within(points: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """For each of the (N, 2) ``points``, the indices of every point within ``radius`` of it (itself
    included), ascending: point ``c``'s are ``indices[indptr[c]:indptr[c + 1]]`` — what scipy's
    ``cKDTree(points).query_ball_point(points, radius)`` gives, without scipy.spatial in the
    localizer (34 MB of RSS for this one query). A grid of ``radius`` cells: the candidates of a
    point are those of its cell and the eight around it, kept when within ``radius``."""
    n = len(points)
    if n == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    cell = np.floor(points / radius).astype(np.int64)
    cell -= cell.min(axis=0) - 1  # a ring of empty cells around: no neighbour wraps to the next row
    width = int(cell[:, 0].max()) + 2
    key = cell[:, 1] * width + cell[:, 0]
    order = np.argsort(key, kind="stable")
    sorted_keys = key[order]
    pa, pb = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            target = key + dy * width + dx
            lo = np.searchsorted(sorted_keys, target, "left")
            counts = np.searchsorted(sorted_keys, target, "right") - lo
            a = np.repeat(np.arange(n), counts)
            b = order[np.arange(len(a)) + np.repeat(lo - np.cumsum(counts) + counts, counts)]
            pa.append(a)
            pb.append(b)
    a, b = np.concatenate(pa), np.concatenate(pb)
    d = points[a] - points[b]
    keep = d[:, 0] ** 2 + d[:, 1] ** 2 <= radius * radius
    a, b = a[keep], b[keep]
    by = np.lexsort((b, a))  # grouped by point, each group ascending
    return np.searchsorted(a[by], np.arange(n + 1)), b[by]


@dataclass(frozen=True)

class DetectorSettings:
    threshold: int = 55  # [DN] a pixel above it seeds an LED
    threshold_low: int = 26  # [DN] LED pixels included in the centroid down to this
    floor: float = 18.0  # [DN] subtracted from the weights
    pattern_radius: float = 0.085  # [m] LEDs of one marker lie within this of its centre
    radius_tol: float = 0.009  # [m]
    angle_tol: float = np.deg2rad(10.0)  # [rad] slot half-width (slots are 36° apart)
    centre_mass_ratio: float = 1.4  # the centre LED has 2x a small LED's light
    max_residual: float = 0.003  # [m] RMS misfit of an accepted pattern
    one_pass_from: int = 20  # regions: from this many on (~16 robots) one pass over the frame is faster


@dataclass(frozen=True)
class Detection:
    robot: int
    x: float
    y: float
    theta: float
    residual: float  # [m] RMS of the fit
    leds: int  # LEDs used
    px: tuple[float, float]  # image position of the centre LED


def _label_rows(lab: np.ndarray, xx: np.ndarray, yy: np.ndarray, v: np.ndarray, n: int, thr: int,
                floor: float) -> np.ndarray:
    """Rows cx, cy, mass, area, peak of labels 1..n-1 (pixels: label ``lab``, position ``xx, yy``,
    level ``v``) that hold a pixel > ``thr``; the centroid weighted by the level above ``floor``."""
    peak = np.zeros(n)
    np.maximum.at(peak, lab, v)
    wgt = np.maximum(v - floor, 0.0)
    sw = np.bincount(lab, weights=wgt, minlength=n)
    keep = np.flatnonzero((peak > thr) & (sw > 0))
    keep = keep[keep > 0]
    swx = np.bincount(lab, weights=wgt * xx, minlength=n)
    swy = np.bincount(lab, weights=wgt * yy, minlength=n)
    area = np.bincount(lab, minlength=n)
    return np.column_stack([swx[keep] / sw[keep], swy[keep] / sw[keep], sw[keep], area[keep], peak[keep]])


def _blobs(img: np.ndarray, regions: np.ndarray, stats: np.ndarray, cell: int, thr: int, thr_low: int,
           floor: float) -> np.ndarray:
    """LED blobs in the labelled coarse ``regions`` (label i's box in ``stats[i]``, coarse cells of
    ``cell`` px): the 8-connected components of the pixels > ``thr_low`` in a region (OpenCV) that
    hold a pixel > ``thr`` (:func:`_label_rows`).  Regions are disjoint, so no pixel is in two blobs."""
    rows = []
    for i in range(1, len(stats)):
        cx0, cy0, cw, ch = (int(v) for v in stats[i, :4])
        x0, y0, x1, y1 = cx0 * cell, cy0 * cell, (cx0 + cw) * cell, (cy0 + ch) * cell
        own = np.repeat(np.repeat(regions[cy0:cy0 + ch, cx0:cx0 + cw] == i, cell, axis=0), cell, axis=1)
        sub = img[y0:y1, x0:x1]
        low = (sub > thr_low) & own[:sub.shape[0], :sub.shape[1]]
        n, labels = cv2.connectedComponents(low.view(np.uint8), connectivity=8)
        if n <= 1:
            continue
        yy, xx = np.nonzero(low)  # row-major, as labels[low]
        rows.append(_label_rows(labels[low], xx + x0, yy + y0, sub[low].astype(np.float64), n, thr, floor))
    return np.concatenate(rows) if rows else np.zeros((0, 5))


def _blobs_global(img: np.ndarray, regions: np.ndarray, cell: int, thr: int, thr_low: int, floor: float
                  ) -> np.ndarray:
    """The same blobs as :func:`_blobs`, in one pass over the frame: the lower threshold inside
    every region, labelled once (OpenCV), per-label sums over its pixels.  A fixed cost (~10 ms a
    1280 x 1024 frame here) that beats the per-region loop from ~20 regions (16 robots) on."""
    h, w = img.shape
    inside = cv2.resize((regions > 0).astype(np.uint8), (regions.shape[1] * cell, regions.shape[0] * cell),
                        interpolation=cv2.INTER_NEAREST)
    full = np.zeros((h, w), np.uint8)
    full[: inside.shape[0], : inside.shape[1]] = inside[:h, :w]
    _, low = cv2.threshold(img, thr_low, 1, cv2.THRESH_BINARY)
    low = cv2.bitwise_and(low, full)
    n, labels = cv2.connectedComponents(low, connectivity=8)
    pts = cv2.findNonZero(low)
    if n <= 1 or pts is None:
        return np.zeros((0, 5))
    pts = pts.reshape(-1, 2)
    xx, yy = pts[:, 0], pts[:, 1]
    return _label_rows(labels[yy, xx], xx, yy, img[yy, xx].astype(np.float64), n, thr, floor)


class Detector:
    """Robots in a frame, with the camera as calibrated (never the true one)."""

    def __init__(self, camera: CameraModel, settings: DetectorSettings | None = None) -> None:
        self.camera = camera
        self.s = settings or DetectorSettings()
        self.H = camera.plane_homography(MARKER_HEIGHT)
        self.last_blobs = np.zeros((0, 5))
        self.last_world = np.zeros((0, 2))

    # --- 1. blobs --------------------------------------------------------------------------------
    def blobs(self, img: np.ndarray) -> np.ndarray:
        """(N, 5): sub-pixel centroid x, y [px], mass [DN·px], area [px], peak [DN]."""
        s = self.s
        _, mask = cv2.threshold(img, s.threshold, 255, cv2.THRESH_BINARY)
        h, w = img.shape
        # a coarse cell (4 x 4 px) is set if any of its pixels is: the max over each cell
        coarse = cv2.dilate(mask, CELL, anchor=(0, 0))[: h - h % 4 : 4, : w - w % 4 : 4]
        # grown by a coarse cell (4 px: an LED's tail above the lower threshold fits in it), the
        # regions hold whole markers, apart from each other: few of them, no LED cut by an edge
        grown = cv2.dilate((coarse > 0).view(np.uint8), np.ones((3, 3), np.uint8))
        n, regions, stats, _ = cv2.connectedComponentsWithStats(grown, connectivity=8)
        if n <= 1:
            return np.zeros((0, 5))
        if n - 1 >= s.one_pass_from:
            return _blobs_global(img, regions, 4, s.threshold, s.threshold_low, s.floor)
        return _blobs(img, regions, stats, 4, s.threshold, s.threshold_low, s.floor)

    # --- 2. world points -------------------------------------------------------------------------
    def to_world(self, px: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) -> points (N, 2) on the marker plane, world frame."""
        if len(px) == 0:
            return np.zeros((0, 2))
        norm = cv2.undistortPoints(np.ascontiguousarray(px, np.float64).reshape(-1, 1, 2), self.camera.K,
                                   self.camera.dist,
                                   criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10))
        uv1 = np.concatenate([norm.reshape(-1, 2), np.ones((len(px), 1))], axis=1)
        xyw = uv1 @ self.H.T
        return xyw[:, :2] / xyw[:, 2:3]

    # --- 3-4. patterns -----------------------------------------------------------------------------
    def detect(self, img: np.ndarray, valid_ids: set[int] | None = None) -> list[Detection]:
        blobs = self.blobs(img)
        world = self.to_world(blobs[:, :2])
        self.last_blobs, self.last_world = blobs, world
        return self.match(blobs, world, valid_ids)

    def match(self, blobs: np.ndarray, world: np.ndarray, valid_ids: set[int] | None = None) -> list[Detection]:
        s = self.s
        if len(world) < 7:
            return []
        indptr, indices = neighbours_within(world, s.pattern_radius)
        mass = blobs[:, 2]
        found: dict[int, list[tuple[Detection, set[int]]]] = {}
        for c in range(len(world)):
            near = [j for j in indices[indptr[c]:indptr[c + 1]].tolist() if j != c]
            if len(near) < 6:
                continue
            if mass[c] < s.centre_mass_ratio * float(np.median(mass[near])):
                continue
            d = world[near] - world[c]
            r = np.hypot(d[:, 0], d[:, 1])
            anchor = np.flatnonzero(np.abs(r - ANCHOR_RADIUS) < s.radius_tol)
            if len(anchor) != 1:
                continue
            a = near[anchor[0]]
            heading = float(np.arctan2(world[a, 1] - world[c, 1], world[a, 0] - world[c, 0]))
            lit: dict[int, int] = {}
            ok = True
            for k, j in enumerate(near):
                if j == a:
                    continue
                if abs(r[k] - CODE_RADIUS) >= s.radius_tol:
                    ok = False  # a blob that belongs to no slot: ambiguous
                    break
                ang = (np.arctan2(d[k, 1], d[k, 0]) - heading) % (2 * np.pi)
                slot = int(np.floor(ang / (2 * np.pi / 10)))
                if abs(ang - SLOT_ANGLES[slot]) > s.angle_tol or slot in lit:
                    ok = False
                    break
                lit[slot] = j
            if not ok:
                continue
            rid = id_of(tuple(lit))
            if rid is None or (valid_ids is not None and rid not in valid_ids):
                continue
            det = self._fit(rid, c, a, lit, world, blobs)
            if det is None:
                continue
            found.setdefault(rid, []).append((det, {c, a, *lit.values()}))
        # an id seen twice, or a blob claimed by two patterns: none of them is trusted
        claimed: dict[int, int] = {}
        for cands in found.values():
            for _, leds in cands:
                for j in leds:
                    claimed[j] = claimed.get(j, 0) + 1
        out = []
        for cands in found.values():
            if len(cands) != 1:
                continue
            det, leds = cands[0]
            if any(claimed[j] > 1 for j in leds):
                continue
            out.append(det)
        return sorted(out, key=lambda d: d.robot)

    def _fit(self, rid: int, c: int, a: int, lit: dict[int, int], world: np.ndarray, blobs: np.ndarray
             ) -> Detection | None:
        """Weighted Procrustes of the model LEDs onto the observed ones."""
        model = [(0.0, 0.0), (ANCHOR_RADIUS, 0.0)]
        obs = [c, a]
        for slot in code_of(rid):
            model.append((CODE_RADIUS * np.cos(SLOT_ANGLES[slot]), CODE_RADIUS * np.sin(SLOT_ANGLES[slot])))
            obs.append(lit[slot])
        m = np.array(model)
        p = world[obs]
        wts = np.sqrt(blobs[obs, 2])
        wts = wts / wts.sum()
        mc, pc = wts @ m, wts @ p
        m0, p0 = m - mc, p - pc
        sxx = float(np.sum(wts * (m0[:, 0] * p0[:, 0] + m0[:, 1] * p0[:, 1])))
        sxy = float(np.sum(wts * (m0[:, 0] * p0[:, 1] - m0[:, 1] * p0[:, 0])))
        th = float(np.arctan2(sxy, sxx))
        rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
        t = pc - rot @ mc
        resid = p - (m @ rot.T + t)
        rms = float(np.sqrt(np.sum(wts * np.sum(resid**2, axis=1))))
        if rms > self.s.max_residual:
            return None
        return Detection(rid, float(t[0]), float(t[1]), th, rms, len(obs),
                         (float(blobs[c, 0]), float(blobs[c, 1])))
