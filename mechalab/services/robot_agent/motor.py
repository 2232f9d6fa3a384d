"""DC motor with a current-controlled driver, dynamic braking, and the battery (scalar, compiled).

The driver regulates the motor current to the command, within its current limit and within what
the battery voltage allows against the back-EMF:  i ∈ [(−V_b − k_b ω)/R, (V_b − k_b ω)/R] ∩
[−i_max, i_max], τ = N k_t i.  Braking shorts the windings: i = −k_b ω / R (drawn from nothing).
Battery: open-circuit voltage linear in the state of charge, minus the internal resistance drop.
"""

from __future__ import annotations

from mechalab.protocol.compiled import njit
from mechalab.services.robot_agent.dynamics import P_CAP, P_IMAX, P_KE, P_RA, P_RINT, P_VEMPTY, P_VFULL

__all__ = ["battery_voltage", "brake_current", "driver_current"]


@njit(cache=True)
def driver_current(i_cmd: float, omega: float, v_bat: float, P) -> float:  # noqa: ANN001
    """Motor current the driver achieves for a command ``i_cmd`` at wheel speed ``omega``."""
    emf = P[P_KE] * omega
    lo = max((-v_bat - emf) / P[P_RA], -P[P_IMAX])
    hi = min((v_bat - emf) / P[P_RA], P[P_IMAX])
    hi = max(hi, lo)
    return min(max(i_cmd, lo), hi)


@njit(cache=True)
def brake_current(omega: float, P) -> float:  # noqa: ANN001
    """Current in shorted windings (dynamic braking)."""
    return -P[P_KE] * omega / P[P_RA]


@njit(cache=True)
def battery_voltage(used_mah: float, current: float, P) -> float:  # noqa: ANN001
    soc = min(max(1.0 - used_mah / P[P_CAP], 0.0), 1.0)
    v_oc = P[P_VEMPTY] + (P[P_VFULL] - P[P_VEMPTY]) * soc
    return max(v_oc - P[P_RINT] * current, 0.0)
