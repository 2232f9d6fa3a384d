"""A fleet run as arrays on one time grid, and what is measured on it — the same for an offline
run (``lab sim``'s trace) and a recorded live run (the console's database), so that the figures
and metrics of the two are computed by the same code and can be compared.

Time ``t`` is seconds since the reference started (s = 0 of the formation's trajectory, less the
scenario's ``start_time``).  Evaluation uses ground truth against the *nominal* reference (what
the operator asked for); the Lyapunov function uses the reference each robot *follows* (frozen
inside APF areas), as in the seed's analysis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from mechalab.protocol.compiled import njit
from mechalab.protocol.scenario import ROBOT_RADIUS
from mechalab.services.robot_agent.lyapunov import (
    HEADING_TIME_CONSTANTS,
    LAMBDA_MARGIN,
    epsilon_needed,
    lyapunov,
    robot_distances,
    ultimate_radius,
)

__all__ = ["APF_CONTROLLERS", "FleetRecord", "decay_rate", "evaluate", "pair_distances"]

APF_CONTROLLERS = ("vfo_apf", "vfo_dyn", "do")  # the laws with a potential-field term
COLLISION = 2 * ROBOT_RADIUS  # [m] two bodies touch below this centre distance


@dataclass
class FleetRecord:
    name: str
    source: str  # "offline" | "live"
    ids: list[int]
    t: np.ndarray  # (T,) [s] since the reference started
    truth: np.ndarray  # (T, N, 3) ground truth x, y, θ
    ref: np.ndarray  # (T, N, 3) nominal reference (θ: NaN where it does not move)
    followed: np.ndarray  # (T, N, 3) the reference each robot follows
    u: np.ndarray  # (T, N, 2) commanded v, ω (after the limits)
    u_raw: np.ndarray  # (T, N, 2) the controls before the limits
    vel: np.ndarray  # (T, N, 2) true v, ω
    apf: np.ndarray  # (T, N) in an APF area
    running: np.ndarray  # (T, N) executing its task (RUN, moving mode)
    controllers: list[str]
    gains: dict[str, np.ndarray]  # name -> (N,)
    limits: dict[str, np.ndarray]  # name -> (N,)
    obstacles: np.ndarray  # (M, 3)
    arena: list[float]
    setpoint: bool = False
    extra: dict[str, np.ndarray] = field(default_factory=dict)  # e_a, kick, saddle, theta_hat, theta_true, …

    @property
    def n(self) -> int:
        return len(self.ids)

    def window(self, t0: float, t1: float) -> FleetRecord:
        """The samples with ``t0 <= t <= t1`` (every time-indexed array cut alike)."""
        keep = (self.t >= t0 - 1e-9) & (self.t <= t1 + 1e-9)
        T = self.t.size

        def cut(a: np.ndarray) -> np.ndarray:
            return a[keep] if isinstance(a, np.ndarray) and a.ndim and a.shape[0] == T else a

        return replace(self, t=self.t[keep], truth=self.truth[keep], ref=self.ref[keep], followed=self.followed[keep],
                       u=self.u[keep], u_raw=self.u_raw[keep], vel=self.vel[keep], apf=self.apf[keep],
                       running=self.running[keep], extra={k: cut(v) for k, v in self.extra.items()})

    def shifted(self, dt: float) -> FleetRecord:
        """The same run with its clock moved by ``dt`` (t − dt)."""
        return replace(self, t=self.t - dt)

    def lyapunov(self) -> tuple[np.ndarray, np.ndarray]:
        """V_tl, V_al (T, N) along the run (``lyapunov.py``)."""
        apf = np.array([c in APF_CONTROLLERS for c in self.controllers])
        g = self.gains
        return lyapunov(self.truth[:, :, :2], self.followed[:, :, :2], g["r"], g["R"], self.obstacles, g["ro"],
                        g["Ro"], ROBOT_RADIUS, apf, self.distances() if self.n > 1 else None)

    def distances(self) -> np.ndarray:
        """(T, N, N) true centre distances between the robots (diagonal 0), computed once: the
        least distances, the contacts and the Lyapunov function all need them."""
        d = self.__dict__.get("_distances")
        if d is None or d.shape[0] != self.t.size:
            d = self.__dict__["_distances"] = robot_distances(self.truth[:, :, :2])
        return d

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """Position error |q − q_d| (T, N) and heading error θ_d − θ (T, N; NaN: no heading) against
        the nominal reference."""
        e = np.linalg.norm(self.truth[:, :, :2] - self.ref[:, :, :2], axis=2)
        h = np.angle(np.exp(1j * (self.ref[:, :, 2] - self.truth[:, :, 2])))
        return e, h


def pair_distances(rec: FleetRecord) -> tuple[np.ndarray, np.ndarray]:
    """Least centre distance to another robot (T, N) and least edge clearance to an obstacle (T, N)."""
    q = rec.truth[:, :, :2]
    T, N = q.shape[:2]
    near = np.full((T, N), np.inf)
    if N > 1:
        near = _nearest(rec.distances())
    clear = np.full((T, N), np.inf)
    if len(rec.obstacles):
        dob = np.linalg.norm(q[:, :, None, :] - rec.obstacles[None, None, :, :2], axis=3)
        clear = (dob - rec.obstacles[None, None, :, 2] - ROBOT_RADIUS).min(axis=2)
    return near, clear


@njit(cache=True)
def _nearest(d: np.ndarray) -> np.ndarray:
    """(T, N) the least of d[t, i, j] over j ≠ i."""
    out = np.full(d.shape[:2], np.inf)
    for t in range(d.shape[0]):
        for i in range(d.shape[1]):
            for j in range(d.shape[2]):
                if j != i and d[t, i, j] < out[t, i]:
                    out[t, i] = d[t, i, j]
    return out


@njit(cache=True)
def _contacts_begun(d: np.ndarray, touch: float) -> int:
    """Pairs coming into contact (closer than ``touch``) over the samples: one per contact, however
    many samples it lasts (touching at the first sample counts)."""
    n = 0
    for i in range(d.shape[1]):
        for j in range(i + 1, d.shape[2]):
            before = False
            for t in range(d.shape[0]):
                now = d[t, i, j] < touch
                if now and not before:
                    n += 1
                before = now
    return n


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def decay_rate(rec: FleetRecord, k: int) -> float:
    """λ of robot ``k``'s bound (``lyapunov.py``): 2k_p / margin; Do: its kinematic rate k_0 ū_d²
    (ū_d the mean reference speed) / margin · 2."""
    g = rec.gains
    if rec.controllers[k] == "do":
        dq = np.diff(rec.ref[:, k, :2], axis=0)
        dt = np.diff(rec.t)
        speed = float(np.mean(np.linalg.norm(dq, axis=1) / np.maximum(dt, 1e-9))) if dt.size else 0.0
        return 2.0 * float(g["k1"][k]) * speed**2 / LAMBDA_MARGIN
    return 2.0 * float(g["kp"][k]) / LAMBDA_MARGIN


def evaluate(rec: FleetRecord, settle: float = 10.0) -> dict[str, Any]:
    """Per robot and for the fleet: tracking RMS after ``settle`` s (over the samples where the robot
    ran its task), final errors, APF time, least distances, and the Lyapunov function's figures
    (the seed's bound with λ of :func:`decay_rate`, from t₀ = 3/k_a; see ``lyapunov.py``)."""
    e, h = rec.errors()
    near, clear = pair_distances(rec)
    v_t, v_a = rec.lyapunov()
    v = v_t + v_a
    dt = np.diff(rec.t, prepend=rec.t[0])
    if len(dt) > 1:
        dt[0] = dt[1]
    robots: dict[str, Any] = {}
    pair_contact = near < COLLISION
    for k, rid in enumerate(rec.ids):
        win = (rec.t >= settle) & rec.running[:, k]
        lam = decay_rate(rec, k)
        ok = np.flatnonzero(rec.t >= 0)
        k0 = int(np.searchsorted(rec.t, HEADING_TIME_CONSTANTS / max(float(rec.gains["ka"][k]), 1e-9)))
        eps = epsilon_needed(rec.t[k0:], v[k0:, k], lam) if rec.t.size - k0 > 1 and lam > 0 else float("nan")
        robots[str(rid)] = {
            "controller": rec.controllers[k],
            "rms_position_error_m": _finite(np.sqrt(np.mean(e[win, k] ** 2))) if win.any() else None,
            "median_position_error_m": _finite(np.median(e[win, k])) if win.any() else None,
            "max_position_error_m": _finite(e[win, k].max()) if win.any() else None,
            "final_position_error_m": _finite(e[-1, k]),
            "final_heading_error_rad": None if rec.setpoint or not np.isfinite(h[-1, k]) else float(abs(h[-1, k])),
            "apf_active_s": float(np.sum(dt[rec.apf[:, k]])),
            "min_robot_distance_m": _finite(near[:, k].min()),
            "min_obstacle_clearance_m": _finite(clear[:, k].min()),
            "lyapunov": {"V0": _finite(v[ok[0], k]) if ok.size else None,
                         "t0_s": float(rec.t[min(k0, rec.t.size - 1)]),
                         "V_t0": _finite(v[min(k0, rec.t.size - 1), k]), "V_end": _finite(v[-1, k]),
                         "V_max": _finite(v[ok, k].max()) if ok.size else None,
                         "Va_max": _finite(v_a[ok, k].max()) if ok.size else None,
                         "finite": bool(np.all(np.isfinite(v[ok, k]))),
                         "lambda": lam, "epsilon_needed": _finite(eps),
                         "ultimate_radius_m": _finite(ultimate_radius(eps, lam)) if lam > 0 else None},
        }
    collisions = 0
    if rec.n > 1:  # contacts begun (a pair touching for several samples counts once)
        collisions = _contacts_begun(rec.distances(), COLLISION)
    finals = [r["final_position_error_m"] for r in robots.values()]
    return {
        "scenario": rec.name,
        "source": rec.source,
        "settle_s": settle,
        "duration_s": float(rec.t[-1]) if rec.t.size else 0.0,
        "robots": robots,
        "min_robot_distance_m": _finite(near.min()) if near.size else None,
        "min_obstacle_clearance_m": _finite(clear.min()) if clear.size else None,
        "collisions": collisions,
        "in_contact_samples": int(pair_contact.sum()) // 2,
        "max_final_position_error_m": max((f for f in finals if f is not None), default=None),
    }
