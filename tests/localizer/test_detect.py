"""Detector accuracy against ground truth, and the hard cases: touching robots, the image border,
occlusion, dead LEDs, motion blur — never a wrong id."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mechalab.protocol.messages import Body as TruthBody
from mechalab.protocol.messages import GroundTruth
from mechalab.services.localizer.calibration import Calibration
from mechalab.services.localizer.camera import TRUE_CAMERA
from mechalab.services.localizer.detect import Detector, DetectorSettings
from mechalab.services.localizer.markers import leds_world
from mechalab.services.localizer.node import TruthHistory, bodies_at
from mechalab.services.localizer.render import Body, Renderer


def random_fleet(rng: np.random.Generator, n: int, box: tuple[float, float] = (1.85, 1.45),
                 min_gap: float = 0.172) -> list[Body]:
    poses: list[tuple[float, float, float]] = []
    while len(poses) < n:
        p = (rng.uniform(-box[0], box[0]), rng.uniform(-box[1], box[1]), rng.uniform(-np.pi, np.pi))
        if all(np.hypot(p[0] - q[0], p[1] - q[1]) >= min_gap for q in poses):
            poses.append(p)
    ids = rng.choice(252, n, replace=False)
    return [Body(int(i), *p) for i, p in zip(ids, poses, strict=True)]


def score(dets: list, bodies: list[Body]) -> tuple[list[float], list[float], int, int]:
    truth = {b.robot: b for b in bodies}
    pos, head, wrong = [], [], 0
    for d in dets:
        b = truth.get(d.robot)
        if b is None:
            wrong += 1
            continue
        e = np.hypot(d.x - b.x, d.y - b.y)
        if e > 0.02:  # a robot reported where another one is: misidentified
            wrong += 1
            continue
        pos.append(e)
        head.append(float(np.angle(np.exp(1j * (d.theta - b.theta)))))
    return pos, head, len(pos), wrong


@pytest.mark.parametrize("n", [1, 4, 16])
def test_accuracy_over_random_fleets(calibration: Calibration, n: int) -> None:
    """Targets: position RMSE <= 2 mm, heading RMSE <= 0.5°, detection rate >= 99 %, no wrong id."""
    rng = np.random.default_rng(n)
    ren, det = Renderer(seed=n), Detector(calibration.camera)
    pos, head, found, total, wrong = [], [], 0, 0, 0
    for _ in range(max(10, 120 // n)):
        bodies = random_fleet(rng, n)
        p, h, f, w = score(det.detect(ren.render(bodies)), bodies)
        pos += p
        head += h
        found += f
        wrong += w
        total += n
    rmse = float(np.sqrt(np.mean(np.square(pos))))
    hrmse = float(np.degrees(np.sqrt(np.mean(np.square(head)))))
    assert wrong == 0
    assert found / total >= 0.99
    assert rmse <= 2e-3, rmse
    assert hrmse <= 0.5, hrmse


def test_robots_touching_each_other(calibration: Calibration) -> None:
    """Pairs in contact (centres 171 mm apart) in every relative orientation."""
    ren, det = Renderer(seed=2), Detector(calibration.camera)
    rng = np.random.default_rng(2)
    found = 0
    for k in range(24):
        a = k * np.pi / 12
        b1 = Body(10, 0.3, -0.2, rng.uniform(-np.pi, np.pi))
        b2 = Body(11, 0.3 + 0.171 * np.cos(a), -0.2 + 0.171 * np.sin(a), rng.uniform(-np.pi, np.pi))
        b3 = Body(12, 0.3 + 0.171 * np.cos(a + 2.1), -0.2 + 0.171 * np.sin(a + 2.1), rng.uniform(-np.pi, np.pi))
        bodies = [b1, b2, b3]
        pos, _, f, wrong = score(det.detect(ren.render(bodies)), bodies)
        assert wrong == 0
        found += f
        assert not pos or max(pos) < 2e-3
    assert found == 72


def test_robots_at_the_image_border(calibration: Calibration) -> None:
    """A marker wholly in view is found wherever it is; one cut by the image edge is not found —
    and never read as another robot."""
    ren, det = Renderer(seed=3), Detector(calibration.camera)
    cam = calibration.camera
    fp = cam.footprint(0.072)
    # just inside the left and top image edges (the corners of the footprint polygon)
    inside = [Body(20, fp[0, 0] + 0.25, fp[0, 1] - 0.25, 0.3), Body(21, fp[2, 0] - 0.25, fp[2, 1] + 0.25, -1.0)]
    pos, _, f, wrong = score(det.detect(ren.render(inside)), inside)
    assert wrong == 0 and f == 2 and max(pos) < 3e-3
    found_cut = 0
    ray = TRUE_CAMERA.pixel_rays(np.array([[0.0, TRUE_CAMERA.K[1, 2]]]))[0]
    x_edge = float((TRUE_CAMERA.C + (0.072 - TRUE_CAMERA.C[2]) / ray[2] * ray)[0])  # left image edge, mid-height
    for shift in np.linspace(0.0, 0.15, 16):  # slide a robot out through the left edge
        x = x_edge + 0.085 - shift
        b = [Body(22, x, 0.0, 2.0)]
        dets = det.detect(ren.render(b))
        _, _, f, wrong = score(dets, b)
        assert wrong == 0
        found_cut += f
    assert 0 < found_cut < 16  # found while whole, lost once LEDs leave the frame


def test_occluded_or_dead_leds_give_not_found_never_a_wrong_robot(calibration: Calibration) -> None:
    det = Detector(calibration.camera)
    bodies = [Body(30, -0.5, 0.0, 0.0), Body(31, 0.5, 0.0, 0.5), Body(32, 0.0, 0.6, 1.0, failed=0b100)]
    # an arm over robot 31's anchor LED
    anchor31 = (0.5 + 0.07 * np.cos(0.5), 0.07 * np.sin(0.5))
    ren = Renderer(seed=4)
    dets = det.detect(ren.render(bodies, occluders=np.array([[anchor31[0], anchor31[1], 0.012]])))
    assert [d.robot for d in dets] == [30]
    # each single LED of robot 30 dark, in turn: never found as anything
    for bit in range(7):
        ren2 = Renderer(seed=5, failures={30: 1 << bit})
        assert det.detect(ren2.render([Body(30, -0.5, 0.0, 0.0)])) == []


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.integers(0, 10_000), st.integers(1, 16), st.floats(0.0, 0.4))
def test_no_misidentification_under_random_failures(calibration: Calibration, seed: int, n: int,
                                                   fail_rate: float) -> None:
    """Random fleets with random dead LEDs and occluders: every reported robot is where it is."""
    rng = np.random.default_rng(seed)
    bodies = random_fleet(rng, n)
    bodies = [Body(b.robot, b.x, b.y, b.theta, failed=int(rng.integers(0, 128)) if rng.random() < fail_rate else 0)
              for b in bodies]
    occ = np.column_stack([rng.uniform(-2, 2, 3), rng.uniform(-1.6, 1.6, 3), rng.uniform(0.0, 0.05, 3)])
    dets = Detector(calibration.camera).detect(Renderer(seed=seed).render(bodies, occluders=occ))
    _, _, _, wrong = score(dets, bodies)
    assert wrong == 0
    # and every robot whose LEDs all light and are all in sight is found
    intact = set()
    for b in bodies:
        leds, _ = leds_world(b.x, b.y, b.theta, b.robot, b.failed)
        hidden = np.any(np.linalg.norm(leds[:, None] - occ[None, :, :2], axis=2) < occ[None, :, 2], axis=1)
        if b.failed == 0 and not hidden.any():
            intact.add(b.robot)
    assert intact <= {d.robot for d in dets}


def test_motion_blur_at_top_speed(calibration: Calibration) -> None:
    """At 1 m/s the 6 ms exposure smears each LED over ~2 px: still found, error < 3 mm at the
    capture instant (the smear's centre)."""
    ren, det = Renderer(seed=6), Detector(calibration.camera)
    bodies = [Body(40 + k, -1.0 + 0.5 * k, 0.3, 0.4 * k, v=1.0, omega=0.5) for k in range(5)]
    pos, head, f, wrong = score(det.detect(ren.render(bodies)), bodies)
    assert wrong == 0 and f == 5 and max(pos) < 3e-3
    assert max(abs(h) for h in head) < np.deg2rad(1.5)


def test_truth_is_moved_to_the_capture_instant() -> None:
    g = GroundTruth(t=1.0, bodies=[TruthBody(robot=1, x=0.0, y=0.0, theta=0.0, v=0.5, omega=1.0),
                                   TruthBody(robot=2, x=1.0, y=0.0, theta=np.pi / 2, v=0.2, omega=0.0)])
    b = {x.robot: x for x in bodies_at([g], 1.04)}
    assert b[1].theta == pytest.approx(0.04)
    assert b[1].x == pytest.approx(0.5 * np.sin(0.04)) and b[1].y == pytest.approx(0.5 * (1 - np.cos(0.04)))
    assert b[2].y == pytest.approx(0.008)
    assert bodies_at([g], 2.0) == []  # too old: the body is not drawn
    back = {x.robot: x for x in bodies_at([g], 0.8)}  # a truth newer than the capture: moved back to it
    assert back[2].y == pytest.approx(-0.04) and back[1].theta == pytest.approx(-0.2)
    assert bodies_at([g], 0.4) == []


def _truth(t: float, x: float) -> GroundTruth:
    return GroundTruth(t=t, bodies=[TruthBody(robot=1, x=x, y=0.0, theta=0.0, v=0.3, omega=0.0)])


def test_a_late_frame_draws_the_truth_sampled_at_its_capture_instant() -> None:
    """The localizer's tick is due at 1.00 s and renders at 1.12 s, by when the robots' process has
    sent five more samples (50 Hz): the frame draws the one stamped 1.00 s, where the robot was."""
    h = TruthHistory()
    for k in range(8):  # 0.98 … 1.12 s, the robot at 0.3 m/s braking to rest (v stale in each sample)
        h.add("lab/f/truth/robots-1", _truth(0.98 + 0.02 * k, 0.1 * k - 0.005 * k * k))
    (g,) = h.nearest(1.0)
    assert g.t == pytest.approx(1.0) and bodies_at([g], 1.0)[0].x == pytest.approx(0.1 - 0.005)
    h.add("lab/f/truth/robots-1", _truth(1.05, 9.0))  # an older copy, late: ignored
    assert all(x.bodies[0].x != 9.0 for x in h.nearest(1.05))
    h.add("lab/f/truth/robots-1", _truth(2.0, 5.0))  # 0.5 s on: the older samples go
    assert [x.t for x in h.nearest(1.0)] == [2.0]
    h.add("lab/f/truth/robots-1", _truth(0.5, 7.0))  # lab time went back: only the new sample
    assert [x.t for x in h.nearest(2.0)] == [0.5]


@given(st.lists(st.floats(0.0, 10.0, allow_nan=False), min_size=1, max_size=40), st.floats(0.0, 10.0))
def test_history_returns_the_sample_nearest_the_capture(stamps: list[float], t: float) -> None:
    h = TruthHistory(span=0.5)
    kept: list[float] = []
    for s in stamps:
        h.add("k", _truth(s, s))
        if not kept or s > kept[-1]:
            kept.append(s)
        elif s < kept[-1] - 0.5:
            kept = [s]
        kept = [x for x in kept if x >= kept[-1] - 0.5]
    (g,) = h.nearest(t)
    assert abs(g.t - t) == min(abs(x - t) for x in kept)


@pytest.mark.parametrize("n", [4, 24])
def test_the_one_pass_and_the_per_region_blobs_are_the_same(calibration: Calibration, n: int) -> None:
    """Many regions go through one labelling of the frame, few through one per region: the same
    LEDs, the same centroids, masses, areas and peaks either way."""
    rng = np.random.default_rng(n)
    ren = Renderer(seed=n)
    per_region = Detector(calibration.camera, DetectorSettings(one_pass_from=10**6))
    one_pass = Detector(calibration.camera, DetectorSettings(one_pass_from=1))
    for _ in range(3):
        img = ren.render([Body(b.robot, b.x, b.y, b.theta, v=float(rng.uniform(0, 0.6)))
                          for b in random_fleet(rng, n)])
        a, b = per_region.blobs(img), one_pass.blobs(img)
        assert len(a) >= 7 * n  # every LED of every robot (some split in two by motion blur)
        ia, ib = np.lexsort(a[:, :2].T), np.lexsort(b[:, :2].T)
        assert a.shape == b.shape and np.allclose(a[ia], b[ib], rtol=0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(0, 400), seed=st.integers(0, 2**31 - 1), radius=st.sampled_from([0.01, 0.06, 0.3]),
       grid=st.booleans())
def test_the_neighbours_of_each_blob_are_those_scipy_finds(n: int, seed: int, radius: float, grid: bool) -> None:
    """``neighbours_within`` (the detector's pattern search, without scipy.spatial in the service):
    for every point the same indices, in the same order, as ``cKDTree.query_ball_point`` — also with
    points on a grid (ties at the radius, duplicates) and spread over a wide arena."""
    from scipy.spatial import cKDTree

    from mechalab.services.localizer.detect import neighbours_within

    rng = np.random.default_rng(seed)
    pts = rng.uniform(-2.0, 2.0, (n, 2))
    if grid and n:
        pts[: n // 2] = np.round(pts[: n // 2] / radius) * radius  # on the cells' edges, some the same
    indptr, indices = neighbours_within(pts, radius)
    ours = [indices[indptr[c]:indptr[c + 1]].tolist() for c in range(n)]
    theirs = [list(x) for x in cKDTree(pts).query_ball_point(pts, radius)] if n else []
    assert ours == theirs
