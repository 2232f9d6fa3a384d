"""Controller gains and vehicle limits: names, units, ranges and defaults (the shared contract).

The console validates what an operator types against this table before sending, the robot agent
validates again on receipt (and acks with the reason when it refuses), scenarios use the same names.
The original console's parameter names are kept (k1, k2, k3, ka, kp, sigma); what each means
depends on the controller:

=========  ============================  ==========================================
name        vfo / vfo_apf / vfo_dyn        do (Do's formation tracking)
=========  ============================  ==========================================
kp          k_p, position gain [1/s]       -
ka          k_θ, orientation gain [1/s]    k, heading-error gain [1/s]
k1          k_ω, velocity loop [1/s]       k_0, kinematic gain [s/m]
k2          -                              L, velocity-error gain [1/s]
k3          -                              Γ, adaptation gain [-]
sigma       saddle-point perturbation [rad] -
r, R        APF collision / interaction radius between robots [m]
ro, Ro      APF margins added to an obstacle's radius (+ robot radius) [m]
=========  ============================  ==========================================
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from mechalab.protocol.errors import ConfigError

__all__ = ["CONTROLLER_GAINS", "GAINS", "LIMITS", "SWITCHES", "GainSpec", "defaults", "validate_gains",
           "validate_limits"]


@dataclass(frozen=True)
class GainSpec:
    lo: float
    hi: float
    default: float
    unit: str
    doc: str


GAINS: dict[str, GainSpec] = {
    "kp": GainSpec(0.0, 20.0, 1.0, "1/s", "position error gain k_p"),
    "ka": GainSpec(0.0, 50.0, 5.0, "1/s", "orientation (auxiliary) error gain k_θ; Do: heading gain k"),
    "k1": GainSpec(0.0, 100.0, 20.0, "1/s", "vfo_dyn: velocity loop k_ω; do: k_0 [s/m]"),
    "k2": GainSpec(0.0, 100.0, 5.0, "1/s", "do: velocity-error gain L"),
    "k3": GainSpec(0.0, 1000.0, 0.0, "-", "do: adaptation gain Γ (0 = no adaptation; do default 50)"),
    "sigma": GainSpec(0.0, 1.5, 1.2, "rad", "saddle-point perturbation: rotation of the reference error"),
    "r": GainSpec(0.17, 2.0, 0.22, "m", "APF collision radius between robot centres"),
    "R": GainSpec(0.2, 5.0, 0.45, "m", "APF interaction radius between robot centres"),
    "ro": GainSpec(0.0, 1.0, 0.03, "m", "APF collision margin to obstacle edge (beyond the robot radius)"),
    "Ro": GainSpec(0.05, 3.0, 0.35, "m", "APF interaction margin to obstacle edge (beyond the robot radius)"),
}

CONTROLLER_GAINS: dict[str, tuple[str, ...]] = {
    "vfo": ("kp", "ka"),
    "vfo_apf": ("kp", "ka", "sigma", "r", "R", "ro", "Ro"),
    "vfo_dyn": ("kp", "ka", "k1", "sigma", "r", "R", "ro", "Ro"),
    "do": ("ka", "k1", "k2", "k3", "r", "R"),
    "lyapunov": (),
}

_DO_DEFAULTS = {"ka": 3.0, "k1": 3.0, "k2": 8.0, "k3": 50.0}

LIMITS: dict[str, GainSpec] = {
    "v_max": GainSpec(0.0, 1.0, 0.6, "m/s", "linear speed limit (MTV3 top speed 1 m/s)"),
    "w_max": GainSpec(0.0, 15.0, 4.0, "rad/s", "angular speed limit"),
    "joint": GainSpec(0.0, 1.0, 1.0, "-", "Joint Motion Limited: 1 = one common scale on (u_v, u_ω) keeps the path's "
                      "curvature, 0 = each channel saturated alone"),
}
SWITCHES = ("joint",)  # limits that are on/off: 0 or 1 only


def defaults(controller: str) -> dict[str, float]:
    """Default gains of ``controller``."""
    if controller not in CONTROLLER_GAINS:
        raise ConfigError(f"controller {controller!r} unknown; one of {sorted(CONTROLLER_GAINS)}")
    out = {k: GAINS[k].default for k in CONTROLLER_GAINS[controller]}
    if controller == "do":
        out.update(_DO_DEFAULTS)
    return out


def _check(table: dict[str, GainSpec], values: Any, what: str,
           allowed: tuple[str, ...] | None = None) -> dict[str, float]:
    if not isinstance(values, dict):
        raise ConfigError(f"{what}: expected a mapping name -> number, got {type(values).__name__}")
    out: dict[str, float] = {}
    names = allowed if allowed is not None else tuple(table)
    for k, v in values.items():
        if k not in table:
            raise ConfigError(f"{what}: unknown name {k!r} (known: {', '.join(table)})")
        if k not in names:
            raise ConfigError(f"{what}: {k!r} is not used by this controller (it uses: {', '.join(names) or 'none'})")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{what}: {k}={v!r} is not a number")
        spec = table[k]
        if not spec.lo <= float(v) <= spec.hi:
            raise ConfigError(f"{what}: {k}={v} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        out[k] = float(v)
    return out


def validate_gains(controller: str, gains: Any, what: str = "gains") -> dict[str, float]:
    """Checked gains for ``controller`` (only the names it uses), with the allowed range in the error."""
    if controller not in CONTROLLER_GAINS:
        raise ConfigError(f"{what}: controller {controller!r} unknown; one of {sorted(CONTROLLER_GAINS)}")
    out = _check(GAINS, gains, what, CONTROLLER_GAINS[controller])
    r = out.get("r", GAINS["r"].default)
    R = out.get("R", GAINS["R"].default)
    if "r" in CONTROLLER_GAINS[controller] and r >= R:
        raise ConfigError(f"{what}: interaction radius R={R} must exceed collision radius r={r}")
    return out


def validate_limits(limits: Any, what: str = "limits") -> dict[str, float]:
    out = _check(LIMITS, limits, what)
    for k in SWITCHES:
        if k in out and out[k] not in (0.0, 1.0):
            raise ConfigError(f"{what}: {k}={out[k]:g} is a switch: 0 (off) or 1 (on)")
    return out
