"""Controllers a user might write, badly: each misbehaves after ``after`` good steps (a go-to-goal
before that), the way user code does — it raises, returns NaN, returns the wrong thing, or is
too slow. The robot running it must stop with the reason; the others must not notice."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from mechalab.controllers import Observation, Target, Velocity, param


@dataclass(frozen=True)
class Good:
    k: float = param(1.0, 0.0, 5.0, "1/s")

    def init(self, p: object) -> int:
        return 0

    def step(self, state: int, obs: Observation, ref: Target, dt: float) -> tuple[int, object]:
        x, y, th = obs.pose
        ex, ey = ref.point[0] - x, ref.point[1] - y
        e = math.remainder(math.atan2(ey, ex) - th, math.tau)
        return state + 1, Velocity(min(0.3, self.k * math.hypot(ex, ey)) * max(math.cos(e), 0.0), 3.0 * e)


@dataclass(frozen=True)
class Raises(Good):
    after: float = param(10, 0, 1e6)

    def step(self, state: int, obs: Observation, ref: Target, dt: float) -> tuple[int, object]:
        if state >= self.after:
            raise ZeroDivisionError("the user's bug")
        return super().step(state, obs, ref, dt)


@dataclass(frozen=True)
class ReturnsNaN(Raises):
    def step(self, state: int, obs: Observation, ref: Target, dt: float) -> tuple[int, object]:
        if state >= self.after:
            return state + 1, Velocity(math.nan, 0.0)
        return Good.step(self, state, obs, ref, dt)


@dataclass(frozen=True)
class ReturnsTuple(Raises):
    def step(self, state: int, obs: Observation, ref: Target, dt: float) -> tuple[int, object]:
        if state >= self.after:
            return state + 1, (0.1, 0.0)
        return Good.step(self, state, obs, ref, dt)


@dataclass(frozen=True)
class TooSlow(Raises):
    def step(self, state: int, obs: Observation, ref: Target, dt: float) -> tuple[int, object]:
        if state >= self.after:
            end = time.thread_time() + 3 * dt  # three periods of CPU, whatever the machine's load
            while time.thread_time() < end:
                pass
        return Good.step(self, state, obs, ref, dt)


class NoStep:
    def init(self, p: object) -> None:
        return None
