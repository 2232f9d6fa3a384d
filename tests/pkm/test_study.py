"""What the README states for the Robotenis rig beyond the nominal case, pinned: the seed's
linear prediction (eq. 74) against the Kalman filter, and a robot built with calibration errors
under a controller that keeps the nominal geometry (``bench/pkm_study.py`` prints the whole
table)."""

from __future__ import annotations

import numpy as np
import pytest

from mechalab.services.pkm.calibration import TOLERANCES, Geometry, ee_geom
from mechalab.services.pkm.kinematics import HOME, fk, ik
from mechalab.services.pkm.study import hits, track


def test_the_kalman_filter_beats_the_seeds_linear_prediction() -> None:
    kalman, linear = track(1.0, estimator="kalman"), track(1.0, estimator="linear")
    print(f"1 m/s circle, median error: kalman {kalman['median_mm']:.2f} mm, linear {linear['median_mm']:.2f} mm")
    assert kalman["median_mm"] < 5.0 and linear["median_mm"] > 2.0 * kalman["median_mm"]
    hk, hl = hits(12, 0, estimator="kalman"), hits(12, 0, estimator="linear")
    print(f"hits of 12: kalman {hk['hits']}, linear {hl['hits']}")
    assert hk["hits"] >= 11 and hl["hits"] < hk["hits"] and hl["outcomes"] == 12


def test_the_nominal_geometry_is_the_kinematics_module() -> None:
    q = np.empty(3)
    ik(HOME + np.array([0.05, -0.03, 0.02]), q)
    p = np.empty(3)
    fk(q, p)
    assert np.allclose(Geometry.nominal().fk(q), p, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_drawn_geometry_within_tolerance_and_its_velocity_is_the_derivative(seed: int) -> None:
    g = Geometry.drawn(seed)
    tol = np.array([TOLERANCES[k] for k in ("r_base", "r_plat", "arm", "forearm", "phi", "offset")])
    dev = np.abs(g.g - Geometry.nominal().g)
    assert (dev <= tol[:, None]).all() and (dev > 0).all()
    q = np.empty(3)
    ik(HOME, q)
    dq = np.array([0.3, -0.2, 0.1])
    p, v = np.empty(3), np.empty(3)
    assert ee_geom(q, dq, g.g, p, v)
    h = 1e-5
    fd = (g.fk(q + h * dq) - g.fk(q - h * dq)) / (2 * h)
    assert np.allclose(v, fd, atol=1e-8)
    assert 0.1e-3 < g.home_error() < 5e-3  # the tolerances move the platform by a millimetre or two


def test_the_visual_loop_wins_back_the_calibration_error() -> None:
    """The joint loop misses its planned world position by the calibration error (what the
    nominal model alone would), the visual loop keeps the ball within a millimetre of the
    nominal robot's error, and the hits stay."""
    base = track(1.0)
    for seed in (0, 1):
        g = Geometry.drawn(seed)
        r = track(1.0, geometry=g)
        print(f"robot {seed}: model error {g.home_error() * 1e3:.2f} mm, joint loop misses its plan by "
              f"{r['joint_mm']:.2f} mm, tracking median {r['median_mm']:.2f} mm (nominal {base['median_mm']:.2f})")
        assert r["joint_mm"] > 0.5 * g.home_error() * 1e3 > base["joint_mm"]
        assert r["median_mm"] < base["median_mm"] + 1.5
    assert hits(12, 0, geometry=Geometry.drawn(0))["hits"] >= 11
