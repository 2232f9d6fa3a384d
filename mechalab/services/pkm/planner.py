"""Jerk-limited trajectory planner of the end effector (seed 002 eqs 52–58, REFERENCE §C).

Each visual period a new segment of duration T starts at the current planned (p_i, v_i) with zero
acceleration and jerk. With τ = (t − t_i)/T and a vector amplitude a_max (the direction of the
motion), the profile is

    j = (π a_max/T) sin 2πτ                                    (52, with 56: j_max = π a_max/T)
    a = (a_max/2)(1 − cos 2πτ)                                 (53)
    v = v_i + (a_max T/2)(τ − sin(2πτ)/2π)                     (54)
    p = p_i + v_i T τ + a_max T² (τ²/2 + (cos 2πτ − 1)/4π²)/2  (55)

so at τ = 1: a = j = 0, v_f = v_i + a_max T/2 (58) and p_f = p_i + v_i T + a_max T²/4 (57).
Eq. (57) solved for the target gives a_max = 4(p_d − p_i − v_i T)/T². The limits are those of the
end effector: |a| ≤ MAS (peak of 53 is |a_max|), |j| ≤ MJS (peak π|a_max|/T) and |v| ≤ MVS — v(τ)
moves on the straight line from v_i to v_f, so its norm never exceeds max(|v_i|, |v_f|). When
the target needs more, a_max is scaled down along its direction to the largest admissible
amplitude and the final position follows from (57) with it: the target is not reached in this
segment (the seed's Fig. 9), the limits are never exceeded.

With (56), j_max T³/2π of the printed (55) is the a_max T²/2 used here. The planner reaches the
target *with* the velocity v_f = 2(p_d − p_i)/T − v_i; the visual controller therefore hands it
p_d = p_i + (v_i + v*)T/2, which makes v_f = v* (the velocity it wants) instead of a period-2
velocity oscillation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mechalab.protocol.compiled import njit

MVS = 3.0  # [m/s] maximum allowed end-effector speed
MAS = 50.0  # [m/s²] maximum allowed acceleration
MJS = 20000.0  # [m/s³] maximum allowed jerk (reaching MAS within one 8.33 ms segment needs 18 850)
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Limits:
    mvs: float = MVS
    mas: float = MAS
    mjs: float = MJS


@njit(cache=True)
def segment_at(t: float, t0: float, T: float, p0: np.ndarray, v0: np.ndarray, a: np.ndarray, out: np.ndarray) -> None:
    """Rows p, v, a, j of the segment (t0, T, p0, v0, amax) at ``t``, held at its end state past
    it (compiled: the 2 kHz joint loop evaluates it every period)."""
    tau = min(max((t - t0) / T, 0.0), 1.0)
    s, c = math.sin(TWO_PI * tau), math.cos(TWO_PI * tau)
    shape = tau * tau / 2.0 + (c - 1.0) / (TWO_PI * TWO_PI)
    for k in range(3):
        out[0, k] = p0[k] + v0[k] * T * tau + a[k] * T * T * 0.5 * shape
        out[1, k] = v0[k] + a[k] * T * 0.5 * (tau - s / TWO_PI)
        out[2, k] = 0.0 if tau >= 1.0 else a[k] * 0.5 * (1.0 - c)
        out[3, k] = 0.0 if tau >= 1.0 else a[k] * (math.pi / T) * s


@dataclass
class Segment:
    t0: float
    T: float
    p0: np.ndarray
    v0: np.ndarray
    amax: np.ndarray  # vector amplitude of eq. (53)
    clipped: bool = False  # the target was not reachable within the limits

    def eval(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """p, v, a, j at time ``t`` (held at the end state past the segment)."""
        out = np.empty((4, 3))
        segment_at(t, self.t0, self.T, self.p0, self.v0, self.amax, out)
        return out[0], out[1], out[2], out[3]

    @property
    def p_final(self) -> np.ndarray:
        return self.p0 + self.v0 * self.T + self.amax * self.T * self.T / 4.0

    @property
    def v_final(self) -> np.ndarray:
        return self.v0 + self.amax * self.T / 2.0


def _speed_scale(v0: np.ndarray, dv: np.ndarray, vmax: float) -> float:
    """Largest s ∈ [0, 1] with |v0 + s dv| ≤ vmax (|v0| ≤ vmax assumed; 0 if already above)."""
    if float(np.dot(v0 + dv, v0 + dv)) <= vmax * vmax:
        return 1.0
    a = float(dv @ dv)
    b = 2.0 * float(v0 @ dv)
    c = float(v0 @ v0) - vmax * vmax
    if c > 0.0:  # already above (only after a reset from a measured state): slowing down is allowed
        return 1.0 if float(np.dot(v0 + dv, v0 + dv)) <= float(v0 @ v0) else 0.0
    if a <= 0.0:
        return 0.0
    return max(0.0, min(1.0, (-b + math.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)))


@dataclass
class Planner:
    """Plans one segment per call of :meth:`plan` from the end state of the running one."""

    limits: Limits = field(default_factory=Limits)
    seg: Segment | None = None

    def reset(self, p: np.ndarray, t: float) -> None:
        self.seg = Segment(t, 1e-3, np.asarray(p, float).copy(), np.zeros(3), np.zeros(3))

    def plan(self, t: float, target: np.ndarray, T: float) -> Segment:
        """New segment from the state at ``t`` toward ``target`` over ``T`` within the limits."""
        assert self.seg is not None, "reset() first"
        p0, v0, _a, _j = self.seg.eval(t)
        lim = self.limits
        amax = 4.0 * (np.asarray(target, float) - p0 - v0 * T) / (T * T)
        need = float(np.linalg.norm(amax))
        scale = 1.0
        if need > 0.0:
            scale = min(1.0, lim.mas / need, lim.mjs * T / (math.pi * need))  # (56): |a| and |j| peaks
            scale *= _speed_scale(v0, amax * scale * T / 2.0, lim.mvs)  # (58): |v_f|
        clipped = scale < 1.0 - 1e-12
        self.seg = Segment(t, T, p0, v0, amax * scale, clipped)
        return self.seg
