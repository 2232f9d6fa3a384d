"""The reference model (8 states, two 4th-order chains) and the command signals that drive it.

``ẋ_M = A_M x_M + B_M u_M`` with ``A_M = diag(K1, K2)``, each K a 4×4 companion matrix whose last
row is ``[k_i1..k_i4]`` (REFERENCE.md §D); outputs ``y_M = [x_M1, x_M5]`` (elevation, travel).
Each chain has all four poles at ``−ω_i`` and unit DC gain, so ``y_M`` follows the commanded
elevation and travel smoothly, with the first three derivatives continuous — what the 4th-order
travel error dynamics needs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy.linalg import expm

Kind = Literal["setpoint", "step", "ramp", "sine"]


@dataclass(frozen=True)
class Reference:
    """What the rig is asked to follow, as the core takes it (the wire's ``HeliReference`` is
    translated by :meth:`of` at the edge: the node and the console)."""

    kind: Kind
    elevation: float = 0.0  # [rad]
    travel: float = 0.0  # [rad]
    amplitude: tuple[float, float] = (0.0, 0.0)  # [rad] elevation, travel (sine)
    period: float = 20.0  # [s] (sine)
    rate: tuple[float, float] = (0.0, 0.0)  # [rad/s] elevation, travel (ramp)

    @classmethod
    def of(cls, m: Any) -> Reference:  # m: a wire HeliReference, read by its fields
        """The core reference from a wire one (any object with the same fields)."""
        return cls(kind=m.kind, elevation=float(m.elevation), travel=float(m.travel),
                   amplitude=(float(m.amplitude[0]), float(m.amplitude[1])), period=float(m.period),
                   rate=(float(m.rate[0]), float(m.rate[1])))


def chain(omega: float) -> tuple[np.ndarray, np.ndarray]:
    """(K, b): companion matrix with the characteristic polynomial (s + ω)⁴ and unit DC gain."""
    k = -np.array([omega**4, 4 * omega**3, 6 * omega**2, 4 * omega])
    K = np.zeros((4, 4))
    K[:3, 1:] = np.eye(3)
    K[3] = k
    return K, np.array([0.0, 0.0, 0.0, omega**4])


@dataclass
class ReferenceModel:
    omega_elevation: float = 1.5  # [rad/s]
    omega_travel: float = 1.0
    dt: float = 1e-3

    def __post_init__(self) -> None:
        K1, b1 = chain(self.omega_elevation)
        K2, b2 = chain(self.omega_travel)
        self.A = np.zeros((8, 8))
        self.A[:4, :4], self.A[4:, 4:] = K1, K2
        self.B = np.zeros((8, 2))
        self.B[:4, 0], self.B[4:, 1] = b1, b2
        # exact zero-order-hold discretization
        M = np.zeros((10, 10))
        M[:8, :8], M[:8, 8:] = self.A * self.dt, self.B * self.dt
        E = expm(M)
        self.Ad, self.Bd = E[:8, :8], E[:8, 8:]
        self.x = np.zeros(8)

    def reset(self, elevation: float, travel: float) -> None:
        self.x = np.zeros(8)
        self.x[0], self.x[4] = elevation, travel

    def step(self, u: np.ndarray) -> None:
        self.x = self.Ad @ self.x + self.Bd @ u

    @property
    def output(self) -> np.ndarray:
        return self.x[[0, 4]]


def command(ref: Reference, t: float, t0: float, start: tuple[float, float]) -> np.ndarray:
    """u_M at time ``t`` for a console reference given at ``t0`` (``start``: outputs then)."""
    tau = max(0.0, t - t0)
    if ref.kind in ("setpoint", "step"):
        return np.array([ref.elevation, ref.travel])
    if ref.kind == "ramp":
        return np.array([start[0] + ref.rate[0] * tau, start[1] + ref.rate[1] * tau])
    w = 2 * np.pi / ref.period  # sine about (elevation, travel)
    return np.array([ref.elevation + ref.amplitude[0] * np.sin(w * tau),
                     ref.travel + ref.amplitude[1] * np.sin(w * tau)])
