"""The camera model, the marker code and the calibration."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mechalab.services.localizer.calibration import Calibration, load_or_calibrate
from mechalab.services.localizer.camera import MARKER_HEIGHT, TRUE_CAMERA
from mechalab.services.localizer.detect import Detector
from mechalab.services.localizer.markers import CODES, MAX_ID, code_of, id_of, led_layout


def test_the_camera_covers_the_scene_at_marker_height() -> None:
    fp = TRUE_CAMERA.footprint(MARKER_HEIGHT)
    assert fp[:, 0].min() < -2.0 and fp[:, 0].max() > 2.0 and fp[:, 1].min() < -1.6 and fp[:, 1].max() > 1.6
    px = TRUE_CAMERA.project(np.array([[0.0, 0.0, MARKER_HEIGHT], [0.01, 0.0, MARKER_HEIGHT]]))
    assert 3.0 < np.linalg.norm(px[1] - px[0]) < 3.6  # ~3.3 px per cm under the camera


def test_rays_and_projection_are_inverse() -> None:
    rng = np.random.default_rng(0)
    px = np.column_stack([rng.uniform(0, 1280, 50), rng.uniform(0, 1024, 50)])
    rays = TRUE_CAMERA.pixel_rays(px)
    s = (MARKER_HEIGHT - TRUE_CAMERA.C[2]) / rays[:, 2]
    pts = TRUE_CAMERA.C + s[:, None] * rays
    assert np.allclose(TRUE_CAMERA.project(pts), px, atol=1e-6)


def test_marker_code_is_constant_weight_and_unique() -> None:
    assert len(CODES) == 252 and MAX_ID == 251
    assert all(len(c) == 5 for c in CODES) and len(set(CODES)) == 252
    for rid in (0, 1, 17, 251):
        assert id_of(code_of(rid)) == rid
    # any missing LED (or any extra) gives no valid code: never another robot
    for rid in range(0, 252, 7):
        c = code_of(rid)
        for k in range(1, 5):
            for sub in itertools.combinations(c, 5 - k):
                assert id_of(sub) is None
        for extra in set(range(10)) - set(c):
            assert id_of((*c, extra)) is None
    pts, power = led_layout(3, failed=0b101)  # centre and first code LED dark
    assert len(pts) == 5 and power.max() == 1.0
    with pytest.raises(ValueError, match="cannot be encoded"):
        code_of(252)


def test_calibration_recovers_the_camera(calibration: Calibration) -> None:
    """Within: focal lengths 0.1 %, principal point 1 px, distortion k1 0.005, camera centre 5 mm,
    and — what matters — 1 mm on the marker plane anywhere over the 4 x 3.2 m scene."""
    est, true = calibration.camera, TRUE_CAMERA
    assert calibration.rms_px < 0.1 and calibration.extrinsic_rms_px < 0.1
    assert est.K[0, 0] == pytest.approx(true.K[0, 0], rel=1e-3)
    assert est.K[1, 1] == pytest.approx(true.K[1, 1], rel=1e-3)
    assert np.allclose(est.K[:2, 2], true.K[:2, 2], atol=1.0)
    assert est.dist[0] == pytest.approx(true.dist[0], abs=5e-3)
    assert np.linalg.norm(est.C - true.C) < 5e-3
    grid = np.array([[x, y, MARKER_HEIGHT] for x in np.linspace(-2, 2, 21) for y in np.linspace(-1.6, 1.6, 17)])
    err = np.linalg.norm(Detector(est).to_world(true.project(grid)) - grid[:, :2], axis=1)
    assert err.max() < 1e-3, err.max()
    # and the intrinsics are not simply the truth copied
    assert not np.array_equal(est.K, true.K)


def test_calibration_is_cached(calibration: Calibration) -> None:
    again = load_or_calibrate()
    assert np.array_equal(again.camera.K, calibration.camera.K)
