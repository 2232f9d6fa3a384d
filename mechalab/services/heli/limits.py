"""What the helicopter rig can be asked to do: a reference outside its range is refused — by
``lab heli`` before anything is sent (exit 2) and by the service (a refused ack) — naming the
field, its value and the range.

* elevation: the rig's range is −27.5° (the arm on the table) … +36° (the upper stop), a set point
  or a sine's extremes (centre ± amplitude) must lie inside it with ``ELEV_MARGIN`` to spare (the
  reference model's chains do not overshoot, the closed loop does a little);
* an elevation ramp leaves any range in finite time: refused (ramp travel, or step elevation);
* travel is unlimited (a slip ring), but a sine asks for a peak acceleration A·(2π/P)² that must
  be within what the rotors can give at hover thrust and full pitch, |p10|·sin(32°)·u1_hover.
"""

from __future__ import annotations

import math

import numpy as np

from mechalab.services.heli.model import ELEV_MAX, ELEV_MIN, PITCH_STOP, HeliPhysics, hover_u1
from mechalab.services.heli.reference import Reference

__all__ = ["ELEV_MARGIN", "check_reference", "travel_acceleration_max"]

ELEV_MARGIN = math.radians(2.0)  # [rad] kept from each end of the elevation range


def travel_acceleration_max(p: np.ndarray | None = None) -> float:
    """[rad/s²] the travel acceleration at hover thrust with the pitch at its stop."""
    p = HeliPhysics().params() if p is None else p
    return float(abs(p[9]) * math.sin(PITCH_STOP) * hover_u1(p))


def check_reference(ref: Reference) -> str | None:
    """Why the rig cannot follow ``ref`` (None: it can)."""
    lo, hi = ELEV_MIN + ELEV_MARGIN, ELEV_MAX - ELEV_MARGIN
    rng = f"[{math.degrees(lo):.1f}°, {math.degrees(hi):.1f}°] = [{lo:.3f}, {hi:.3f}] rad"
    e = ref.elevation
    if ref.kind == "sine":
        a_e, a_t = (abs(x) for x in ref.amplitude)
        if not (lo <= e - a_e and e + a_e <= hi):
            return (f"elevation {e:.3f} ± amplitude {a_e:.3f} rad reaches {e - a_e:.3f} … {e + a_e:.3f} rad, "
                    f"outside the rig's range {rng}")
        acc = a_t * (2 * math.pi / ref.period) ** 2
        if acc > travel_acceleration_max():
            return (f"travel amplitude {a_t:.3f} rad at period {ref.period:g} s asks for {acc:.2f} rad/s² of travel "
                    f"acceleration, above the {travel_acceleration_max():.2f} rad/s² the rotors give at hover thrust "
                    f"and full pitch: lower the amplitude or lengthen the period")
        return None
    if not lo <= e <= hi:
        return f"elevation {e:.3f} rad ({math.degrees(e):.1f}°) outside the rig's range {rng}"
    if ref.kind == "ramp" and ref.rate[0] != 0.0:
        return (f"an elevation ramp (rate {ref.rate[0]:g} rad/s) leaves the rig's range {rng} in finite time: ramp "
                f"travel only")
    return None
