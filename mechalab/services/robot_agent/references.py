"""Reference trajectories with analytic derivatives up to the third (VFO with dynamics needs q⃛_d).

A formation reference is a common trajectory plus a per-robot offset (seed 000):
q_di(s) = q_d(s) + [l_xi, l_yi].  ``evaluate(s)`` takes an array of reference times (one per
robot: each robot may have frozen its own, see ``vfo.py``) and returns position, velocity,
acceleration and jerk, each (N, 2).  Parameter names and ranges: ``mechalab/protocol/references.py``.

>>> ref = make_reference("circle", {"radius": 1.0, "period": 2 * np.pi})
>>> q, dq, ddq, d3q = ref.evaluate(np.array([0.0]))
>>> q.round(6).tolist(), dq.round(6).tolist()
([[1.0, 0.0]], [[0.0, 1.0]])
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from mechalab.protocol.references import validate_reference_params

__all__ = ["Circle", "Lemniscate", "Line", "Reference", "Setpoint", "Sinusoid", "make_reference"]

Derivs = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class Reference(Protocol):
    kind: str

    def evaluate(self, s: np.ndarray) -> Derivs:
        """Position, velocity, acceleration, jerk at reference times ``s`` (N,), each (N, 2)."""
        ...


@dataclass(frozen=True)
class Setpoint:
    """Regulation to a fixed point (per robot: its target is its offset)."""

    kind = "setpoint"

    def evaluate(self, s: np.ndarray) -> Derivs:
        z = np.zeros((np.size(s), 2))
        return z, z.copy(), z.copy(), z.copy()


@dataclass(frozen=True)
class Circle:
    cx: float = 0.0
    cy: float = 0.0
    radius: float = 1.0
    period: float = 30.0
    phase: float = 0.0
    direction: float = 1.0
    kind = "circle"

    def evaluate(self, s: np.ndarray) -> Derivs:
        w = self.direction * 2 * np.pi / self.period
        a = w * np.asarray(s, float) + self.phase
        c, sn = np.cos(a), np.sin(a)
        R = self.radius
        q = np.column_stack([self.cx + R * c, self.cy + R * sn])
        dq = np.column_stack([-R * w * sn, R * w * c])
        ddq = np.column_stack([-R * w**2 * c, -R * w**2 * sn])
        d3q = np.column_stack([R * w**3 * sn, -R * w**3 * c])
        return q, dq, ddq, d3q


@dataclass(frozen=True)
class Lemniscate:
    """Lemniscate of Gerono (a figure eight): x = a sin φ, y = b sin 2φ, φ = 2π s / period + phase."""

    cx: float = 0.0
    cy: float = 0.0
    a: float = 1.2
    b: float = 0.6
    period: float = 40.0
    phase: float = 0.0
    kind = "lemniscate"

    def evaluate(self, s: np.ndarray) -> Derivs:
        w = 2 * np.pi / self.period
        p = w * np.asarray(s, float) + self.phase
        s1, c1 = np.sin(p), np.cos(p)
        s2, c2 = np.sin(2 * p), np.cos(2 * p)
        a, b = self.a, self.b
        q = np.column_stack([self.cx + a * s1, self.cy + b * s2])
        dq = np.column_stack([a * w * c1, 2 * b * w * c2])
        ddq = np.column_stack([-a * w**2 * s1, -4 * b * w**2 * s2])
        d3q = np.column_stack([-a * w**3 * c1, -8 * b * w**3 * c2])
        return q, dq, ddq, d3q


@dataclass(frozen=True)
class Sinusoid:
    """Travel along ``heading`` at ``speed`` with a lateral sine of ``amplitude`` and ``period``."""

    x0: float = 0.0
    y0: float = 0.0
    heading: float = 0.0
    speed: float = 0.2
    amplitude: float = 0.3
    period: float = 20.0
    kind = "sinusoid"

    def evaluate(self, s: np.ndarray) -> Derivs:
        s = np.asarray(s, float)
        w = 2 * np.pi / self.period
        A = self.amplitude
        along = np.stack([self.speed * s, np.full_like(s, self.speed), np.zeros_like(s), np.zeros_like(s)])
        lat = np.stack([A * np.sin(w * s), A * w * np.cos(w * s), -A * w**2 * np.sin(w * s), -A * w**3 * np.cos(w * s)])
        c, sn = np.cos(self.heading), np.sin(self.heading)
        out = []
        for k in range(4):
            x = c * along[k] - sn * lat[k]
            y = sn * along[k] + c * lat[k]
            if k == 0:
                x, y = x + self.x0, y + self.y0
            out.append(np.column_stack([x, y]))
        return out[0], out[1], out[2], out[3]


@dataclass(frozen=True)
class Line:
    x0: float = 0.0
    y0: float = 0.0
    heading: float = 0.0
    speed: float = 0.2
    kind = "line"

    def evaluate(self, s: np.ndarray) -> Derivs:
        s = np.asarray(s, float)
        u = np.array([np.cos(self.heading), np.sin(self.heading)])
        q = np.array([self.x0, self.y0]) + self.speed * s[:, None] * u
        dq = np.tile(self.speed * u, (s.size, 1))
        z = np.zeros((s.size, 2))
        return q, dq, z, z.copy()


_KINDS: dict[str, type[Reference]] = {"setpoint": Setpoint, "circle": Circle, "lemniscate": Lemniscate,
                                      "sinusoid": Sinusoid, "line": Line}


def make_reference(kind: str, params: dict[str, float]) -> Reference:
    """A reference of ``kind`` from (validated) parameters."""
    checked = validate_reference_params(kind, params)
    return _KINDS[kind](**checked)  # type: ignore[arg-type]
