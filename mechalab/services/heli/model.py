"""The 3-DOF tandem-rotor helicopter (Quanser-style) in its linear-in-parameters form.

States ``s = [ε, θ, φ, ε̇, θ̇, φ̇]`` (elevation, pitch, travel), inputs ``u1 = V_f + V_b``,
``u2 = V_f − V_b`` (REFERENCE.md §D, the seed's eq. (4)):

    ε̈ = p1 cosε + p2 sinε + p3 ε̇ + p4 cosθ u1
    θ̈ = p5 cosθ + p6 sinθ + p7 θ̇ + p8 u2
    φ̈ = p9 φ̇ + p10 sinθ u1

The rig adds what the model leaves out: ±24 V amplifier saturation per motor, the pitch stops
(±32°) and the elevation range (63.5°: the arm rests on the table at −27.5° and hits +36°),
optical encoders (4096/4096/8192 counts/rev), optional Coulomb friction on travel and an
external gust torque on the travel axis.  Integrated with RK4 at 1 kHz simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mechalab.protocol.integrate import rk4

G = 9.81
V_MAX = 24.0  # [V] amplifier limit per motor
PITCH_STOP = np.deg2rad(32.0)
ELEV_MIN, ELEV_MAX = np.deg2rad(-27.5), np.deg2rad(36.0)  # 63.5° of range
COUNTS = np.array([4096.0, 4096.0, 8192.0])  # encoder counts/rev: ε, θ, φ
DT = 1e-3  # [s] the rig's control period


@dataclass(frozen=True)
class HeliPhysics:
    """Physical parameters (a public Quanser 3-DOF set, REFERENCE.md §D)."""

    J_e: float = 0.86  # [kg m²] about the elevation axis
    J_t: float = 0.044  # pitch
    J_p: float = 0.82  # travel
    L_a: float = 0.62  # [m] pivot to the rotor assembly
    L_c: float = 0.44  # pivot to the counterweight
    L_d: float = 0.05
    L_e: float = 0.02
    L_h: float = 0.177  # pitch axis to each rotor
    M_f: float = 0.69  # [kg] front rotor assembly
    M_b: float = 0.69
    M_c: float = 1.69  # counterweight
    K_m: float = 0.5  # [N/V] rotor force constant
    eta_e: float = 0.001  # [kg m²/s] viscous friction
    eta_t: float = 0.001
    eta_p: float = 0.005

    def params(self) -> np.ndarray:
        """p1..p10 of the linear-in-parameters model."""
        da = np.arctan((self.L_d + self.L_e) / self.L_a)
        dc = np.arctan(self.L_d / self.L_c)
        dh = np.arctan(self.L_e / self.L_h)
        mr = self.M_f + self.M_b
        return np.array([
            (-mr * G * self.L_a + self.M_c * G * self.L_c) / self.J_e,
            -(mr * G * self.L_a * np.tan(da) + self.M_c * G * self.L_c * np.tan(dc)) / self.J_e,
            -self.eta_e / self.J_e,
            self.K_m * self.L_a / self.J_e,
            (-self.M_f + self.M_b) * G * self.L_h / self.J_t,
            -mr * G * self.L_h * np.tan(dh) / self.J_t,
            -self.eta_t / self.J_t,
            self.K_m * self.L_h / self.J_t,
            -self.eta_p / self.J_p,
            -self.K_m * self.L_a / self.J_p,
        ])


def hover_u1(p: np.ndarray, elevation: float = 0.0, offset: float = 0.0) -> float:
    """u1 = V_f + V_b that holds ε at ``elevation`` with level pitch (ε̈ = 0, ε̇ = 0); ``offset``
    is a constant elevation acceleration besides the model's (an estimated disturbance)."""
    return float(-(p[0] * np.cos(elevation) + p[1] * np.sin(elevation) + offset) / p[3])


def _acc(p: Sequence[float], e: float, th: float, de: float, dth: float, dph: float, u1: float, u2: float
         ) -> tuple[float, float, float]:
    """[ε̈, θ̈, φ̈] of the model on plain floats (the 1 kHz plant calls it four times a period:
    NumPy's per-call cost on 3-vectors was most of the rig's time)."""
    cth = math.cos(th)
    return (p[0] * math.cos(e) + p[1] * math.sin(e) + p[2] * de + p[3] * cth * u1,
            p[4] * cth + p[5] * math.sin(th) + p[6] * dth + p[7] * u2,
            p[8] * dph + p[9] * math.sin(th) * u1)


def accelerations(p: np.ndarray, s: np.ndarray, u1: float, u2: float, extra: np.ndarray | None = None
                  ) -> np.ndarray:
    """[ε̈, θ̈, φ̈] of the model (plus ``extra`` accelerations from unmodelled terms)."""
    e, th, _ph, de, dth, dph = (float(x) for x in s)
    acc = np.array(_acc([float(x) for x in p], e, th, de, dth, dph, float(u1), float(u2)))
    return acc if extra is None else acc + extra


def voltages(u1: float, u2: float) -> tuple[float, float]:
    """Front and back motor voltages for (u1, u2), each clipped to the amplifier's ±24 V."""
    vf = _clip(0.5 * (u1 + u2), V_MAX)
    vb = _clip(0.5 * (u1 - u2), V_MAX)
    return vf, vb


def _clip(x: float, bound: float) -> float:
    """``x`` into [−bound, bound]: np.clip's 3 µs per scalar call is a third of a 1 kHz step."""
    return float(min(max(x, -bound), bound))


@dataclass(frozen=True)
class RigParams:
    """What the rig's right-hand side reads: the model's p1..p10 (plain floats: the 1 kHz plant's
    arithmetic is plain Python), the unmodelled dry friction on travel and the travel inertia the
    external torques act through."""

    p: tuple[float, ...]
    coulomb_travel: float = 0.0  # [N m]
    J_p: float = HeliPhysics.J_p

    @classmethod
    def of(cls, physics: HeliPhysics, coulomb_travel: float = 0.0) -> RigParams:
        return cls(tuple(physics.params().tolist()), float(coulomb_travel), physics.J_p)


def rates(t: float, x: tuple[float, ...], u: tuple[float, float, float], rp: RigParams) -> tuple[float, ...]:
    """ẋ of the rig, ``f(t, x, u, p)`` (:mod:`mechalab.protocol.integrate`): the model's accelerations plus
    the unmodelled travel torques. ``x = (ε, θ, φ, ε̇, θ̇, φ̇)``, ``u = (u1, u2, gust)`` with the
    motor sums in volts (after the amplifiers) and the external travel torque in N m."""
    _e, _th, _ph, de, dth, dph = x
    u1, u2, gust = u
    a1, a2, a3 = _acc(rp.p, x[0], x[1], de, dth, dph, u1, u2)
    if rp.coulomb_travel:
        a3 -= rp.coulomb_travel * math.tanh(dph / 0.01) / rp.J_p
    if gust:
        a3 += gust / rp.J_p
    return de, dth, dph, a1, a2, a3


def stops(s: np.ndarray) -> np.ndarray:
    """The mechanical stops after a step, in place: inelastic (the rate into a stop is lost)."""
    if (s[0] <= ELEV_MIN and s[3] < 0) or (s[0] >= ELEV_MAX and s[3] > 0):
        s[3] = 0.0
    s[0] = min(max(s[0], ELEV_MIN), ELEV_MAX)
    if abs(s[1]) >= PITCH_STOP and s[1] * s[4] > 0:
        s[4] = 0.0
    s[1] = _clip(s[1], PITCH_STOP)
    return s


@dataclass
class HeliPlant:
    """The rig: true parameters, state, stops, encoders, disturbances. Its physics is
    :func:`rates`, stepped by the one integrator (:func:`mechalab.protocol.integrate.rk4`); this object
    holds what a rig has between steps (its state, the time, the gust acting on it now)."""

    physics: HeliPhysics = field(default_factory=HeliPhysics)
    coulomb_travel: float = 0.0  # [N m] unmodelled dry friction on travel (0: off), fixed at construction
    gust: float = 0.0  # [N m] external torque on the travel axis, now
    state: np.ndarray = field(default_factory=lambda: np.array([ELEV_MIN, 0.0, 0.0, 0.0, 0.0, 0.0]))
    t: float = 0.0

    def __post_init__(self) -> None:
        self.rig = RigParams.of(self.physics, self.coulomb_travel)
        self.p = np.array(self.rig.p)

    def step(self, vf: float, vb: float, dt: float = DT) -> None:
        """Advance ``dt`` with motor voltages (clipped to ±24 V), RK4, then the mechanical stops."""
        vf, vb = _clip(vf, V_MAX), _clip(vb, V_MAX)
        x = rk4(rates, self.t, tuple(self.state.tolist()), (vf + vb, vf - vb, self.gust), self.rig, dt)
        self.state = stops(np.array(x))
        self.t += dt

    def encoders(self) -> np.ndarray:
        """The angles as the encoders report them (quantized to one count)."""
        q = 2 * np.pi / COUNTS
        return np.round(self.state[:3] / q) * q


def wrong_params(p: np.ndarray, factor: float = 0.3, seed: int = 0) -> np.ndarray:
    """``p`` with every entry off by ±``factor`` (random sign): the adaptive tests' initial guess."""
    rng = np.random.default_rng(seed)
    return p * (1.0 + factor * rng.choice([-1.0, 1.0], size=p.shape))


__all__ = ["COUNTS", "DT", "ELEV_MAX", "ELEV_MIN", "PITCH_STOP", "V_MAX", "HeliPhysics", "HeliPlant", "RigParams",
           "accelerations", "hover_u1", "rates", "stops", "voltages", "wrong_params"]
