"""The robot as built versus the robot as drawn: a "true" geometry with calibration errors.

The seed runs two kinematic models — the simulator's and the controller's.  Here the plant's
kinematics (where the platform, the camera on it and the paddle are for given joint angles) use
a ``Geometry`` drawn within stated manufacturing and calibration tolerances, while the controller
keeps the nominal one of ``kinematics``.  The plant's *dynamics* keep the nominal geometry: a
millimetre on a 0.3 m arm changes the inertias by well under 1 %, beside the 5 % mass error the
rig already carries.

Tolerances (uniform, per leg), ``TOLERANCES``: arm and forearm lengths ±0.5 mm, base and platform
radii ±0.5 mm, leg directions ±0.1°, encoder zeros (joint offsets) ±0.2° — a machined Delta
whose encoder zeros were set by eye against a jig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.services.pkm.kinematics import ARM, FOREARM, HOME, PHI, R_BASE, R_PLAT, fk, lower_sphere_intersection

TOLERANCES = {"arm": 0.5e-3, "forearm": 0.5e-3, "r_base": 0.5e-3, "r_plat": 0.5e-3,
              "phi": math.radians(0.1), "offset": math.radians(0.2)}  # [m] / [rad], ± uniform


@dataclass(frozen=True)
class Geometry:
    """Per-leg geometry: rows r_base, r_plat, arm, forearm, phi, offset (6 × 3)."""

    g: np.ndarray

    @staticmethod
    def nominal() -> Geometry:
        n = np.ones(3)
        return Geometry(np.vstack([R_BASE * n, R_PLAT * n, ARM * n, FOREARM * n, PHI, np.zeros(3)]))

    @staticmethod
    def drawn(seed: int, scale: float = 1.0) -> Geometry:
        """A robot as built: every entry off the nominal by up to ``scale`` × its tolerance."""
        rng = np.random.default_rng(seed)
        tol = np.array([TOLERANCES[k] for k in ("r_base", "r_plat", "arm", "forearm", "phi", "offset")])
        return Geometry(Geometry.nominal().g + scale * tol[:, None] * rng.uniform(-1.0, 1.0, (6, 3)))

    def fk(self, q: np.ndarray) -> np.ndarray:
        out = np.empty(3)
        if not fk_geom(np.asarray(q, float), self.g, out):
            raise ValueError("out of reach")
        return out

    def home_error(self) -> float:
        """[m] where the nominal model puts the platform at the home joint angles, against where
        this robot has it: what positioning by the model alone would miss by."""
        from mechalab.services.pkm.kinematics import ik

        q = np.empty(3)
        ik(HOME, q)
        p = np.empty(3)
        fk(q, p)
        return float(np.linalg.norm(self.fk(q) - p))


@njit(cache=True)
def fk_geom(q: np.ndarray, g: np.ndarray, out: np.ndarray) -> bool:
    """Forward kinematics of a Delta with per-leg geometry ``g``: the lower intersection of three
    spheres, centre c_k = (R_k − r_k + a_k cos(θ_k + δ_k)) e_k − a_k sin(θ_k + δ_k) ẑ, radius b_k."""
    c = np.empty((3, 3))
    b2 = np.empty(3)
    for k in range(3):
        th = q[k] + g[5, k]
        rad = g[0, k] - g[1, k] + g[2, k] * math.cos(th)
        c[k, 0] = rad * math.cos(g[4, k])
        c[k, 1] = rad * math.sin(g[4, k])
        c[k, 2] = -g[2, k] * math.sin(th)
        b2[k] = g[3, k] * g[3, k]
    return lower_sphere_intersection(c, b2, out)


@njit(cache=True)
def ee_geom(q: np.ndarray, dq: np.ndarray, g: np.ndarray, p: np.ndarray, v: np.ndarray) -> bool:
    """Platform position and velocity of the robot ``g``: v = J dq with J by central differences
    of ``fk_geom`` (h = 1e-6 rad: the error, O(h²), is far below the encoders' resolution)."""
    if not fk_geom(q, g, p):
        return False
    h = 1e-6
    qp = q.copy()
    a = np.empty(3)
    b = np.empty(3)
    v[:] = 0.0
    for k in range(3):
        qp[k] = q[k] + h
        fk_geom(qp, g, a)
        qp[k] = q[k] - h
        fk_geom(qp, g, b)
        qp[k] = q[k]
        for i in range(3):
            v[i] += (a[i] - b[i]) / (2.0 * h) * dq[k]
    return True
