"""Physical parameters of the Minitracker MTV3 (seed 000, REFERENCE §A) — one documented set.

The seed gives Ø 170 mm, 65 mm height, 1 m/s top speed, an 8–15 V battery (2000–4400 mAh), a
TMS320F28335 low-level controller, IR proximity sensors with 200 mm range, a gyroscope, a two-axis
accelerometer and a compass.  Everything else is chosen here, plausibly for a robot of that size:

* wheels Ø 50 mm on a 130 mm track, body 1.25 kg with its centre of mass 10 mm ahead of the axle;
* DC gear motors (12 V, gearbox 30:1): no-load wheel speed ≈ 48 rad/s at 12 V (1.2 m/s), the driver
  limits the current to 0.5 A (wheel torque 0.125 N·m, ≈ 7.4 m/s² of acceleration — below the 0.8·g
  traction limit); with the windings shorted (brake) a wheel spinning at top speed stops in ~0.15 s;
* a 3S Li-ion pack, 12.6 V full, 9.6 V empty, 4400 mAh, 0.15 Ω internal resistance;
* 1024-line encoders on the motor shaft (quadrature: 4096 counts per motor turn, 122 880 per wheel
  turn); 8 IR sensors every 45°.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["MTV3", "RobotParams"]


@dataclass(frozen=True)
class RobotParams:
    # geometry
    body_radius: float = 0.085  # [m] Ø 170 mm
    wheel_radius: float = 0.025  # [m] r
    half_track: float = 0.065  # [m] b, half the distance between the wheels
    com_offset: float = 0.010  # [m] d, centre of mass ahead of the wheel axle
    # masses and inertias
    body_mass: float = 1.25  # [kg] m_c, chassis + battery + electronics
    wheel_mass: float = 0.05  # [kg] m_w, each wheel with its hub
    body_inertia: float = 0.0045  # [kg·m²] I_c about the body's centre of mass
    wheel_inertia_axis: float = 1.6e-5  # [kg·m²] I_w of a wheel about its axle
    wheel_inertia_diam: float = 0.8e-5  # [kg·m²] I_m of a wheel about a diameter
    rotor_inertia: float = 2.0e-7  # [kg·m²] motor rotor, seen at the motor shaft
    gear_ratio: float = 30.0  # [-] N
    # motor and driver (per wheel, values at the motor)
    motor_kt: float = 0.0083  # [N·m/A] torque constant (= back-EMF constant, SI)
    motor_resistance: float = 4.0  # [Ω] armature
    current_limit: float = 0.5  # [A] driver current limit
    viscous: float = 4.0e-4  # [N·m·s/rad] at the wheel, bearings + gearbox
    coulomb: float = 4.0e-3  # [N·m] at the wheel, gearbox dry friction
    coulomb_speed: float = 0.2  # [rad/s] width of the smoothed (tanh) Coulomb friction
    # battery
    battery_full: float = 12.6  # [V]
    battery_empty: float = 9.6  # [V]
    battery_capacity: float = 4400.0  # [mAh]
    battery_resistance: float = 0.15  # [Ω]
    electronics_current: float = 0.55  # [A] Atom board + DSP + radio
    # sensors
    encoder_counts: int = 122_880  # [counts/wheel rev] 1024 lines x4 x gear 30
    ir_angles: tuple[float, ...] = field(default=tuple(np.deg2rad(np.arange(0, 360, 45)).tolist()))  # [rad]
    ir_range: float = 0.200  # [m] beyond the body edge
    ir_noise: float = 0.003  # [m] σ
    ir_stop: float = 0.030  # [m] safety stop threshold of the low-level loop
    gyro_noise: float = 0.004  # [rad/s] σ per 1 kHz sample
    gyro_bias: float = 0.003  # [rad/s] σ of the per-robot constant bias
    accel_noise: float = 0.03  # [m/s²] σ per sample
    compass_noise: float = 0.035  # [rad] σ (≈ 2°)
    compass_offset: float = 0.05  # [rad] σ of the per-robot hard-iron offset
    # limits
    v_max: float = 1.0  # [m/s] top speed (seed)

    PAYLOAD_RADIUS = 0.06  # [m] a payload is a uniform disc of this radius centred on the axle

    def with_payload(self, mass: float) -> RobotParams:
        """The same robot carrying ``mass`` [kg] as a disc centred on the wheel axle: the total mass
        and the inertia about the axle grow, m_c d (the offset centre of mass's moment) is kept."""
        if mass == 0.0:
            return self
        if not 0.0 < mass <= 5.0:
            raise ValueError(f"payload {mass} kg outside (0, 5]")
        m_c, d = self.body_mass, self.com_offset
        m_new = m_c + mass
        d_new = m_c * d / m_new
        i_axle = self.body_inertia + m_c * d**2 + 0.5 * mass * self.PAYLOAD_RADIUS**2  # body + payload, about the axle
        return replace(self, body_mass=m_new, com_offset=d_new, body_inertia=i_axle - m_new * d_new**2)

    # --- derived --------------------------------------------------------------------------------
    @property
    def mass(self) -> float:
        """m = m_c + 2 m_w."""
        return self.body_mass + 2 * self.wheel_mass

    @property
    def inertia(self) -> float:
        """I about the axle midpoint: I_c + m_c d² + 2 m_w b² + 2 I_m."""
        return (self.body_inertia + self.body_mass * self.com_offset**2 + 2 * self.wheel_mass * self.half_track**2
                + 2 * self.wheel_inertia_diam)

    @property
    def wheel_inertia(self) -> float:
        """Wheel + reflected rotor inertia about the wheel axle: I_w + N² J_m."""
        return self.wheel_inertia_axis + self.gear_ratio**2 * self.rotor_inertia

    @property
    def k_torque(self) -> float:
        """Wheel torque per ampere: N k_t."""
        return self.gear_ratio * self.motor_kt

    @property
    def k_emf(self) -> float:
        """Back-EMF per wheel rad/s: N k_e (k_e = k_t in SI)."""
        return self.gear_ratio * self.motor_kt

    @property
    def torque_limit(self) -> float:
        """Wheel torque at the driver's current limit."""
        return self.k_torque * self.current_limit

    @property
    def wheel_speed_max(self) -> float:
        """Wheel speed at the top linear speed."""
        return self.v_max / self.wheel_radius

    def T(self) -> np.ndarray:
        """Wheel speeds [ω_L, ω_R] -> body velocities [v, ω]."""
        r, b = self.wheel_radius, self.half_track
        return np.array([[r / 2, r / 2], [-r / (2 * b), r / (2 * b)]])

    def T_inv(self) -> np.ndarray:
        """Body velocities [v, ω] -> wheel speeds [ω_L, ω_R]."""
        r, b = self.wheel_radius, self.half_track
        return np.array([[1 / r, -b / r], [1 / r, b / r]])


MTV3 = RobotParams()
