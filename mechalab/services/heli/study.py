"""The identification study: the adaptive laws from wrong initial guesses on three references.

One function, shared by ``bench/heli_ident.py`` (the distribution over ≥ 20 guesses) and the
tests (a few guesses pinned), so the README's table and the tests measure the same thing.

References (REFERENCE.md §D, the seed's experiments):

* ``step`` — set point (0.15 rad elevation, 1 rad travel) from the arm resting on the table;
* ``sine`` — elevation 0.1 ± 0.1 rad and travel ± 0.6 rad, period 12 s;
* ``ramp`` — hover at 0.1 rad for ``RAMP_AFTER`` seconds, then travel at 0.3 rad/s (a ramp can
  only start from flight: its elevation is held where the ramp finds it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mechalab.services.heli.model import HeliPlant
from mechalab.services.heli.reference import Reference
from mechalab.services.heli.rig import HeliRig

REFERENCES = ("step", "sine", "ramp")
RAMP_AFTER = 8.0  # [s]
SINE = Reference(kind="sine", elevation=0.1, travel=0.0, amplitude=(0.1, 0.6), period=12.0)
STEP = Reference(kind="step", elevation=0.15, travel=1.0)
HOVER = Reference(kind="setpoint", elevation=0.1, travel=0.0)
RAMP = Reference(kind="ramp", elevation=0.1, rate=(0.0, 0.3))
DIVERGED = 1.0  # [rad] an error RMS above this is a lost rig (it sits on a stop or spins)


@dataclass(frozen=True)
class Outcome:
    rms: tuple[float, float]  # [rad] elevation, travel error RMS over the second half of the run
    saturated: float  # [s] with a motor at ±24 V
    stop_skipped: int  # identifier updates dropped for a stop contact (all axes)
    p: tuple[float, ...]  # the parameters at the end

    @property
    def diverged(self) -> bool:
        return not np.isfinite(self.rms).all() or max(self.rms) > DIVERGED


def run(adapt: str, guess: np.ndarray | None, reference: str, T: float = 60.0, omega_f: float | None = None,
        **plant: float) -> Outcome:
    """Fly ``reference`` for ``T`` simulated seconds with identification ``adapt`` (off | de |
    integral | integral_dist) from the parameter ``guess`` (None: the true ones); ``omega_f``
    the differential-equation method's filter bandwidth (None: its default)."""
    if reference not in REFERENCES:
        raise ValueError(f"reference {reference!r}: one of {', '.join(REFERENCES)}")
    rig = HeliRig(HeliPlant(**plant), p_guess=guess)
    rig.set_adapt(adapt, omega_f=omega_f)
    rig.set_reference({"step": STEP, "sine": SINE, "ramp": HOVER}[reference])
    n, ramp_at = round(T / rig.dt), round(RAMP_AFTER / rig.dt)
    errs, sat = [], 0
    for k in range(n):
        if reference == "ramp" and k == ramp_at:
            rig.set_reference(RAMP)
        rig.step()
        if max(abs(v) for v in rig.volts) >= 24.0:
            sat += 1
        if k >= n // 2 and k % 10 == 0:
            errs.append(rig.errors)
    e = np.array(errs)
    rms = np.sqrt((e**2).mean(axis=0))
    skipped = int(rig.ident.skipped.sum()) if rig.ident is not None else 0
    return Outcome((float(rms[0]), float(rms[1])), sat * rig.dt, skipped, tuple(map(float, rig.ctrl.p)))
