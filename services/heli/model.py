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

from dataclasses import dataclass, field

import numpy as np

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


def accelerations(p: np.ndarray, s: np.ndarray, u1: float, u2: float, extra: np.ndarray | None = None
                  ) -> np.ndarray:
    """[ε̈, θ̈, φ̈] of the model (plus ``extra`` accelerations from unmodelled terms)."""
    e, th, _ph, de, dth, dph = s
    acc = np.array([
        p[0] * np.cos(e) + p[1] * np.sin(e) + p[2] * de + p[3] * np.cos(th) * u1,
        p[4] * np.cos(th) + p[5] * np.sin(th) + p[6] * dth + p[7] * u2,
        p[8] * dph + p[9] * np.sin(th) * u1,
    ])
    return acc if extra is None else acc + extra


def voltages(u1: float, u2: float) -> tuple[float, float]:
    """Front and back motor voltages for (u1, u2), each clipped to the amplifier's ±24 V."""
    vf = _clip(0.5 * (u1 + u2), V_MAX)
    vb = _clip(0.5 * (u1 - u2), V_MAX)
    return vf, vb


def _clip(x: float, bound: float) -> float:
    """``x`` into [−bound, bound]: np.clip's 3 µs per scalar call is a third of a 1 kHz step."""
    return float(min(max(x, -bound), bound))


@dataclass
class HeliPlant:
    """The rig: true parameters, state, stops, encoders, disturbances."""

    physics: HeliPhysics = field(default_factory=HeliPhysics)
    coulomb_travel: float = 0.0  # [N m] unmodelled dry friction on travel (0: off)
    gust: float = 0.0  # [N m] external torque on the travel axis, now
    state: np.ndarray = field(default_factory=lambda: np.array([ELEV_MIN, 0.0, 0.0, 0.0, 0.0, 0.0]))
    t: float = 0.0

    def __post_init__(self) -> None:
        self.p = self.physics.params()

    def _extra(self, s: np.ndarray) -> np.ndarray:
        a = np.zeros(3)
        if self.coulomb_travel:
            a[2] -= self.coulomb_travel * np.tanh(s[5] / 0.01) / self.physics.J_p
        if self.gust:
            a[2] += self.gust / self.physics.J_p
        return a

    def _f(self, s: np.ndarray, u1: float, u2: float) -> np.ndarray:
        return np.concatenate([s[3:], accelerations(self.p, s, u1, u2, self._extra(s))])

    def step(self, vf: float, vb: float, dt: float = DT) -> None:
        """Advance ``dt`` with motor voltages (clipped to ±24 V), RK4, then the mechanical stops."""
        vf, vb = _clip(vf, V_MAX), _clip(vb, V_MAX)
        u1, u2 = vf + vb, vf - vb
        s = self.state
        k1 = self._f(s, u1, u2)
        k2 = self._f(s + 0.5 * dt * k1, u1, u2)
        k3 = self._f(s + 0.5 * dt * k2, u1, u2)
        k4 = self._f(s + dt * k3, u1, u2)
        s = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        # stops: inelastic (the rate into the stop is lost)
        if (s[0] <= ELEV_MIN and s[3] < 0) or (s[0] >= ELEV_MAX and s[3] > 0):
            s[3] = 0.0
        s[0] = min(max(s[0], ELEV_MIN), ELEV_MAX)
        if abs(s[1]) >= PITCH_STOP and s[1] * s[4] > 0:
            s[4] = 0.0
        s[1] = _clip(s[1], PITCH_STOP)
        self.state = s
        self.t += dt

    def encoders(self) -> np.ndarray:
        """The angles as the encoders report them (quantized to one count)."""
        q = 2 * np.pi / COUNTS
        return np.round(self.state[:3] / q) * q


def wrong_params(p: np.ndarray, factor: float = 0.3, seed: int = 0) -> np.ndarray:
    """``p`` with every entry off by ±``factor`` (random sign): the adaptive tests' initial guess."""
    rng = np.random.default_rng(seed)
    return p * (1.0 + factor * rng.choice([-1.0, 1.0], size=p.shape))


__all__ = ["COUNTS", "DT", "ELEV_MAX", "ELEV_MIN", "PITCH_STOP", "V_MAX", "HeliPhysics", "HeliPlant",
           "accelerations", "hover_u1", "voltages", "wrong_params"]
