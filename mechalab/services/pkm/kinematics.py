"""Kinematics of the Robotenis-like 3-DOF translational parallel robot (Delta type), REFERENCE §C.

The seed gives neither geometry nor limits; the values below are a plausible Delta of the
Robotenis size, documented here and in the README:

    base radius R = 0.20 m (actuator axes), platform radius r = 0.05 m, arm a = 0.30 m,
    forearm (parallelogram) b = 0.70 m, legs at φ_k = 0°, 120°, 240°.

Frames: world = base frame, origin at the base plate centre, z up; the platform hangs below.
Leg k: e_k = (cos φ_k, sin φ_k, 0); arm angle θ_k measured *downward* from the horizontal, so the
arm direction is u_k(θ) = cos θ e_k − sin θ ẑ and the elbow E_k = R e_k + a u_k. The forearm
vector of leg k is s_k = p + r e_k − E_k = p + (r − R) e_k − a u_k and the closure constraint is

    Γ_k = s_k·s_k − b² = 0.

Differentiating: s_k·ṗ = a (s_k·u_k') θ̇_k, i.e. A ṗ = B θ̇ with A = [s_kᵀ], B = diag(a s_k·u_k'),
so ṗ = J θ̇, J = A⁻¹B. A singular: parallel (forearm) singularity; B singular: serial singularity
(arm and forearm aligned). The condition index κ = σ_min(J)/σ_max(J) sees both. Second
derivative: A p̈ = B θ̈ + c with c_k = −ṡ_k·ṡ_k + a θ̇_k² s_k·u_k'' (u'' = −u).

Everything is scalar numba code: the 2 kHz joint loop and its RK4 plant call these four to eight
times a period.
"""

from __future__ import annotations

import math

import numpy as np

from mechalab.protocol.compiled import njit

R_BASE = 0.20  # [m] base radius (actuator axis from centre)
R_PLAT = 0.05  # [m] platform radius (forearm joint from platform centre)
ARM = 0.30  # [m] upper arm
FOREARM = 0.70  # [m] forearm (parallelogram) length
PHI = np.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])
COS_PHI = np.cos(PHI)
SIN_PHI = np.sin(PHI)
_FOREARM2 = np.full(3, FOREARM * FOREARM)  # the three spheres' squared radii (a constant to numba)

# Bounded workspace (a cylinder under the base) and the singularity guard.
WS_RADIUS = 0.25  # [m]
WS_Z = (-0.90, -0.55)  # [m] lowest, highest platform centre
KAPPA_MIN = 0.25  # condition index below which the end effector is stopped
HOME = np.array([0.0, 0.0, -0.75])


@njit(cache=True)
def ik(p: np.ndarray, out: np.ndarray) -> bool:
    """Closed-form inverse kinematics, elbows-out branch; ``False`` (and ``out`` untouched past the
    failing leg) when ``p`` is out of reach.  A cosθ + B sinθ = K per leg."""
    for k in range(3):
        dx = p[0] + (R_PLAT - R_BASE) * COS_PHI[k]
        dy = p[1] + (R_PLAT - R_BASE) * SIN_PHI[k]
        dz = p[2]
        a_ = dx * COS_PHI[k] + dy * SIN_PHI[k]
        b_ = -dz
        kk = (dx * dx + dy * dy + dz * dz + ARM * ARM - FOREARM * FOREARM) / (2.0 * ARM)
        rho = math.hypot(a_, b_)
        if rho < 1e-12 or abs(kk) > rho:
            return False
        out[k] = math.atan2(b_, a_) - math.acos(kk / rho)
    return True


@njit(cache=True)
def lower_sphere_intersection(c: np.ndarray, b2: np.ndarray, out: np.ndarray) -> bool:
    """The lower (smaller z) common point of three spheres, centres ``c[k]``, squared radii
    ``b2[k]``.  ``False`` if they do not meet.  Shared by the nominal ``fk`` and the as-built
    robot of ``calibration``."""
    # 2(c_k − c_0)·p = |c_k|² − |c_0|² − (b_k² − b_0²), k = 1, 2: x, y as affine functions of z
    n0 = c[0, 0] ** 2 + c[0, 1] ** 2 + c[0, 2] ** 2
    a11 = 2.0 * (c[1, 0] - c[0, 0])
    a12 = 2.0 * (c[1, 1] - c[0, 1])
    a13 = 2.0 * (c[1, 2] - c[0, 2])
    r1 = c[1, 0] ** 2 + c[1, 1] ** 2 + c[1, 2] ** 2 - n0 - (b2[1] - b2[0])
    a21 = 2.0 * (c[2, 0] - c[0, 0])
    a22 = 2.0 * (c[2, 1] - c[0, 1])
    a23 = 2.0 * (c[2, 2] - c[0, 2])
    r2 = c[2, 0] ** 2 + c[2, 1] ** 2 + c[2, 2] ** 2 - n0 - (b2[2] - b2[0])
    det = a11 * a22 - a12 * a21
    if abs(det) < 1e-14:
        return False
    # x = ex z + fx, y = ey z + fy
    ex = (-a13 * a22 + a23 * a12) / det
    fx = (r1 * a22 - r2 * a12) / det
    ey = (-a23 * a11 + a13 * a21) / det
    fy = (r2 * a11 - r1 * a21) / det
    gx = fx - c[0, 0]
    gy = fy - c[0, 1]
    qa = ex * ex + ey * ey + 1.0
    qb = 2.0 * (ex * gx + ey * gy - c[0, 2])
    qc = gx * gx + gy * gy + c[0, 2] ** 2 - b2[0]
    disc = qb * qb - 4.0 * qa * qc
    if disc < 0.0:
        return False
    z = (-qb - math.sqrt(disc)) / (2.0 * qa)
    out[0] = ex * z + fx
    out[1] = ey * z + fy
    out[2] = z
    return True


@njit(cache=True)
def fk(q: np.ndarray, out: np.ndarray) -> bool:
    """Closed-form forward kinematics: the lower intersection of the three spheres of radius b
    centred at c_k = E_k − r e_k.  ``False`` if the spheres do not meet."""
    c = np.empty((3, 3))
    for k in range(3):
        rad = R_BASE - R_PLAT + ARM * math.cos(q[k])
        c[k, 0] = rad * COS_PHI[k]
        c[k, 1] = rad * SIN_PHI[k]
        c[k, 2] = -ARM * math.sin(q[k])
    return lower_sphere_intersection(c, _FOREARM2, out)


@njit(cache=True)
def constraint_terms(p: np.ndarray, q: np.ndarray, A: np.ndarray, Bd: np.ndarray) -> None:
    """A = [s_kᵀ] (rows), Bd_k = a s_k·u_k'(θ_k): A ṗ = diag(Bd) θ̇."""
    for k in range(3):
        cq, sq = math.cos(q[k]), math.sin(q[k])
        ex, ey = COS_PHI[k], SIN_PHI[k]
        sx = p[0] + (R_PLAT - R_BASE) * ex - ARM * cq * ex
        sy = p[1] + (R_PLAT - R_BASE) * ey - ARM * cq * ey
        sz = p[2] + ARM * sq
        A[k, 0], A[k, 1], A[k, 2] = sx, sy, sz
        # u' = −sinθ e − cosθ ẑ
        Bd[k] = ARM * (-sq * (sx * ex + sy * ey) - cq * sz)


@njit(cache=True)
def solve3(A: np.ndarray, b: np.ndarray, out: np.ndarray) -> bool:
    """x = A⁻¹b for a 3×3 system by Cramer's rule (no LAPACK call per 0.5 ms period)."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    if abs(det) < 1e-15:
        return False
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    out[0] = (c00 * b[0] + c10 * b[1] + c20 * b[2]) / det
    out[1] = (c01 * b[0] + c11 * b[1] + c21 * b[2]) / det
    out[2] = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return True


@njit(cache=True)
def matvec3(A: np.ndarray, x: np.ndarray, out: np.ndarray, transpose: bool = False) -> None:
    """out = A x (or Aᵀ x) for 3×3 A, written out: inside the 2 kHz loop a BLAS call per product
    cost more than the product."""
    for i in range(3):
        if transpose:
            out[i] = A[0, i] * x[0] + A[1, i] * x[1] + A[2, i] * x[2]
        else:
            out[i] = A[i, 0] * x[0] + A[i, 1] * x[1] + A[i, 2] * x[2]


@njit(cache=True)
def jacobian(p: np.ndarray, q: np.ndarray, J: np.ndarray) -> bool:
    """J = A⁻¹ diag(Bd): ṗ = J θ̇ (column k = A⁻¹ e_k Bd_k)."""
    A = np.empty((3, 3))
    Bd = np.empty(3)
    constraint_terms(p, q, A, Bd)
    col = np.empty(3)
    rhs = np.zeros(3)
    for k in range(3):
        rhs[:] = 0.0
        rhs[k] = Bd[k]
        if not solve3(A, rhs, col):
            return False
        J[0, k], J[1, k], J[2, k] = col[0], col[1], col[2]
    return True


@njit(cache=True)
def accel_bias(p: np.ndarray, q: np.ndarray, dq: np.ndarray, dp: np.ndarray, out: np.ndarray) -> bool:
    """w = A⁻¹c so that p̈ = J θ̈ + w (the velocity-product part of the platform acceleration)."""
    A = np.empty((3, 3))
    Bd = np.empty(3)
    constraint_terms(p, q, A, Bd)
    c = np.empty(3)
    for k in range(3):
        cq, sq = math.cos(q[k]), math.sin(q[k])
        ex, ey = COS_PHI[k], SIN_PHI[k]
        # ṡ = ṗ − a u' θ̇, u' = −sinθ e − cosθ ẑ
        dsx = dp[0] + ARM * sq * ex * dq[k]
        dsy = dp[1] + ARM * sq * ey * dq[k]
        dsz = dp[2] + ARM * cq * dq[k]
        # s·u'' with u'' = −u = −(cosθ e − sinθ ẑ)
        su2 = -(A[k, 0] * cq * ex + A[k, 1] * cq * ey - A[k, 2] * sq)
        c[k] = -(dsx * dsx + dsy * dsy + dsz * dsz) + ARM * dq[k] * dq[k] * su2
    return solve3(A, c, out)


def condition_index(p: np.ndarray, q: np.ndarray | None = None) -> float:
    """κ = σ_min/σ_max of J at ``p`` (0 at a singularity, 1 isotropic); 0 when out of reach."""
    qq = np.empty(3)
    if q is None:
        if not ik(p, qq):
            return 0.0
        q = qq
    J = np.empty((3, 3))
    if not jacobian(np.asarray(p, float), q, J):
        return 0.0
    s = np.linalg.svd(J, compute_uv=False)
    return float(s[-1] / s[0])


def in_workspace(p: np.ndarray) -> bool:
    """Inside the bounded cylinder under the base."""
    return bool(math.hypot(p[0], p[1]) <= WS_RADIUS and WS_Z[0] <= p[2] <= WS_Z[1])


def safe(p: np.ndarray) -> bool:
    """In the bounded workspace and away from singularities (κ ≥ KAPPA_MIN)."""
    return in_workspace(p) and condition_index(p) >= KAPPA_MIN
