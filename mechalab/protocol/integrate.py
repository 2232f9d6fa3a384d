"""The one integrator of every plant: ``ẋ = f(t, x, u, p)``, stepped by classic RK4.

Every rig's physics is a pure right-hand side in the shape python-control's ``updfcn(t, x, u,
params)`` anchors: time, state, input held over the step, frozen parameters in; the state's
derivative out, nothing mutated. :func:`rk4` steps any of them. The plants that run at 1 kHz for a
whole fleet (the robots' wheels, the pkm's joints, the swarm's closed loop) also have a compiled
step (numba) as a private back end; each is checked against :func:`rk4` on its own right-hand side
(``tests/protocol/test_integrate.py``), so this module stays the definition.

:class:`StepControlled` is the variant the manipulator swarm needs: RK4 steps that are accepted
only while a set of barrier functions stays positive and does not collapse, halved otherwise.

A state is a NumPy array or, for the small plants where NumPy's per-call cost dominates (the
heli's six states at 1 kHz), a tuple of floats; both take the same arithmetic, term for term, so
the two give the same bits.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

__all__ = ["BarrierCrossedError", "Rates", "StepControlled", "rk4"]

S = TypeVar("S", np.ndarray, tuple[float, ...])
Rates = Callable[[float, Any, Any, Any], Any]  # f(t, x, u, p) -> ẋ, of the state's kind


def rk4(f: Rates, t: float, x: S, u: Any, p: Any, dt: float) -> S:
    """One classic RK4 step of ``ẋ = f(t, x, u, p)`` from ``(t, x)`` over ``dt``, ``u`` held (a
    zero-order hold, as a sampled controller applies it)."""
    h = 0.5 * dt
    if isinstance(x, np.ndarray):
        k1 = f(t, x, u, p)
        k2 = f(t + h, x + h * k1, u, p)
        k3 = f(t + h, x + h * k2, u, p)
        k4 = f(t + dt, x + dt * k3, u, p)
        return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    # the same arithmetic, term for term, on a tuple of floats
    k1 = f(t, x, u, p)
    k2 = f(t + h, tuple([a + h * b for a, b in zip(x, k1)]), u, p)  # noqa: B905 (equal lengths: f's contract)
    k3 = f(t + h, tuple([a + h * b for a, b in zip(x, k2)]), u, p)  # noqa: B905
    k4 = f(t + dt, tuple([a + dt * b for a, b in zip(x, k3)]), u, p)  # noqa: B905
    c = dt / 6.0
    return tuple([a + c * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)])  # noqa: B905


class BarrierCrossedError(FloatingPointError):
    """No step, however small, keeps every barrier positive: the dynamics drive the state across
    one (``function`` names it) at ``t`` within the span being integrated."""

    def __init__(self, t: float, function: str, value: float) -> None:
        super().__init__(self.describe(t, function, value))
        self.t, self.function, self.value = t, function, value

    @staticmethod
    def describe(t: float, function: str, value: float) -> str:
        """The message (a subclass names its domain in its own words)."""
        return f"the state crosses the barrier {function} at t = {t:.3f} s (+ the current step): → {value:.3g}"


@dataclass
class StepControlled:
    """RK4 with step control at barriers.

    ``step(x, h)`` is one fixed step of size ``h`` (normally :func:`rk4` on the plant, or its
    compiled back end), ``margins(x)`` the barrier functions' values (all positive inside the
    domain), ``names`` one per margin. A step is accepted only if every margin stays positive and
    none shrinks below half of its value; otherwise it is halved, and after accepted steps grown
    back by 1.25 up to the nominal ``dt``. A fixed step steps across a barrier that is felt only
    very near it; this does not. Below ``min_step`` it gives up with :class:`BarrierCrossedError` (or
    the subclass ``error``)."""

    step: Callable[[np.ndarray, float], np.ndarray]
    margins: Callable[[np.ndarray], np.ndarray]
    names: Sequence[str]
    dt: float
    error: type[BarrierCrossedError] = BarrierCrossedError
    min_step: float = 1e-9
    h: float = 0.0  # the step carried over to the next span
    rejected: int = 0
    steps: int = 0
    min_h: float = math.inf

    def advance(self, x: np.ndarray, span: float | None = None) -> np.ndarray:
        """Integrate over ``span`` (default one nominal step) in as many steps as needed."""
        span = self.dt if span is None else span
        h = self.h or self.dt
        t = 0.0
        m0 = self.margins(x)
        while t < span - 1e-12:
            step = min(h, span - t)
            xn = self.step(x, step)
            ok = bool(np.isfinite(xn).all())
            if ok:
                m1 = self.margins(xn)
                ok = bool(np.all(m1 > 0.0) and np.all(m1 >= 0.5 * m0))
            if not ok:
                self.rejected += 1
                h = step * 0.5
                if h < self.min_step:
                    m1 = self.margins(xn) if np.isfinite(xn).all() else np.full(len(self.names), -np.inf)
                    j = int(np.argmin(m1 / np.where(m0 > 0, m0, 1.0)))
                    raise self.error(t, self.names[j], float(m1[j]))
                continue
            x, m0, t = xn, m1, t + step
            self.steps += 1
            self.min_h = min(self.min_h, step)
            if step == h:
                h = min(h * 1.25, self.dt)
        self.h = h
        return x
