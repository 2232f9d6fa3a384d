"""What a fleet scenario asks of the robots, checked before it runs: a scenario that cannot work
says so, naming the robots, the distance and the gain or limit to change.

Errors (the run would not do what the scenario asks; ``lab sim``, ``lab up``, ``lab demo``,
``lab chaos`` and ``lab compare`` exit 2):

* two robots with a potential-field controller whose formation slots (set-point targets) are
  closer than the APF interaction radius R — they would repel each other for ever and never
  reach their slots; or that start within the collision radius r (V_a is infinite there);
* a robot's reference (its slot's path, or its target) leaving the arena, or running into an
  obstacle's collision radius (radius + body + r_o: the seed assumes collision-free plans);
* a reference faster than the robot's limits: slot speed above ``v_max``, or turning faster than
  ``w_max`` (ω_d = |q̇_d × q̈_d| / |q̇_d|²);
* Do's controller on a set-point (it needs u_d > 0).

Warnings (it runs, but not as cleanly as a user may expect): a reference through an obstacle's
APF interaction area (the robot is deflected round it and lags); a slot speed above 80 % of
``v_max`` (little margin to correct errors); Do's k₀·u_d ≥ 1 (ζ₂ may vanish, ``do.py``); Do's
controller with static obstacles (its method ignores them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from mechalab.protocol.gains import GAINS, LIMITS, defaults
from mechalab.protocol.scenario import ROBOT_RADIUS, Scenario
from mechalab.services.robot_agent.references import make_reference

__all__ = ["Finding", "check_scenario"]

APF = ("vfo_apf", "vfo_dyn", "do")
SPEED_MARGIN = 0.8  # warn above this fraction of v_max
SAMPLE_DT = 0.05  # [s] the reference is checked at this spacing


@dataclass(frozen=True)
class Finding:
    level: Literal["error", "warning"]
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.message}"


def _gain(sc: Scenario, k: int, name: str) -> float:
    r = sc.robots[k]
    own = defaults(r.controller_name) if r.builtin else {}  # a user's law: the built-ins' defaults stand in
    return float({**{n: s.default for n, s in GAINS.items()}, **own, **r.gains}[name])


def _limit(sc: Scenario, name: str) -> float:
    return float(sc.limits.get(name, LIMITS[name].default))


def check_scenario(sc: Scenario) -> list[Finding]:
    """Every finding for ``sc`` (errors first)."""
    out: list[Finding] = []
    ids = [r.id for r in sc.robots]
    ctl = [r.controller_name for r in sc.robots]
    setpoint = sc.reference.kind == "setpoint"
    slots = np.array([sc.reference.targets[i] if setpoint else sc.offset(i) for i in ids], float)
    # --- pairs: slots inside R, starts inside r
    if not setpoint or len(ids) > 1:
        for a in range(len(ids)):
            for b in range(a + 1, len(ids)):
                users = [k for k in (a, b) if ctl[k] in APF]
                if not users:
                    continue
                R = max(_gain(sc, k, "R") for k in users)
                r = max(_gain(sc, k, "r") for k in users)
                d = float(np.linalg.norm(slots[a] - slots[b]))
                what = "targets" if setpoint else "formation slots"
                if d < R:
                    out.append(Finding("error", f"robots {ids[a]} and {ids[b]}: {what} {d:.3f} m apart, inside the APF "
                                                f"interaction radius R = {R:g} m, so they would repel each other for "
                                                f"ever and never reach them: lower R below {d:.2f} m (gain R) or place "
                                                f"them at least {R:g} m apart"))
                d0 = math.dist(sc.robots[a].pose[:2], sc.robots[b].pose[:2])
                if d0 <= r:
                    out.append(Finding("error", f"robots {ids[a]} and {ids[b]} start {d0:.3f} m apart, inside the APF "
                                                f"collision radius r = {r:g} m (the potential is infinite there): "
                                                f"start them further apart or lower r (gain r)"))
    # --- the references: arena, obstacles, speed
    ref = make_reference(sc.reference.kind, sc.reference.params)
    s = np.arange(0.0, sc.duration + SAMPLE_DT, SAMPLE_DT) + sc.start_time
    q, dq, ddq, _ = ref.evaluate(s)
    xmin, ymin, xmax, ymax = sc.arena
    v_max, w_max = _limit(sc, "v_max"), _limit(sc, "w_max")
    speed = np.linalg.norm(dq, axis=1)
    for k, rid in enumerate(ids):
        path = q + slots[k]
        lo = path.min(axis=0) - ROBOT_RADIUS
        hi = path.max(axis=0) + ROBOT_RADIUS
        if lo[0] < xmin or lo[1] < ymin or hi[0] > xmax or hi[1] > ymax:
            worst = np.argmax(np.maximum.reduce([xmin - path[:, 0], ymin - path[:, 1], path[:, 0] - xmax,
                                                 path[:, 1] - ymax]))
            x, y = path[worst]
            out.append(Finding("error", f"robot {rid}: its reference leaves the arena {sc.arena} (reaches ({x:.2f}, "
                                        f"{y:.2f}) at t = {s[worst] - sc.start_time:.1f} s, a body of "
                                        f"{ROBOT_RADIUS} m around it): move the reference or its offset"))
        for j, o in enumerate(sc.obstacles):
            dist = np.linalg.norm(path - np.asarray(o.center), axis=1)
            base = o.radius + ROBOT_RADIUS
            ro, Ro = (_gain(sc, k, "ro"), _gain(sc, k, "Ro")) if ctl[k] in ("vfo_apf", "vfo_dyn") else (0.0, 0.0)
            m = int(np.argmin(dist))
            if dist[m] <= base + ro:
                out.append(Finding("error", f"robot {rid}: its reference runs into obstacle {j} ({dist[m]:.3f} m from "
                                            f"its centre at t = {s[m] - sc.start_time:.1f} s, inside its collision "
                                            f"radius {base + ro:.3f} m): plan the reference round it"))
            elif dist[m] < base + Ro:
                out.append(Finding("warning", f"robot {rid}: its reference passes {dist[m]:.3f} m from obstacle {j}'s "
                                              f"centre, inside its APF interaction radius {base + Ro:.3f} m: the robot "
                                              f"is deflected round it and lags (lower Ro or move the reference)"))
    vmax_ref = float(speed.max()) if speed.size else 0.0
    if vmax_ref > v_max:
        out.append(Finding("error", f"the reference moves at up to {vmax_ref:.3f} m/s, above the robots' v_max = "
                                    f"{v_max:g} m/s: slow it down (its period or speed) or raise limits.v_max"))
    elif vmax_ref > SPEED_MARGIN * v_max:
        out.append(Finding("warning", f"the reference moves at up to {vmax_ref:.3f} m/s, above {SPEED_MARGIN:.0%} of "
                                      f"v_max = {v_max:g} m/s: little margin left to correct errors"))
    moving = speed > 1e-6
    if moving.any():
        cross = np.abs(dq[:, 0] * ddq[:, 1] - dq[:, 1] * ddq[:, 0])
        w_ref = float((cross[moving] / speed[moving] ** 2).max())
        if w_ref > w_max:
            out.append(Finding("error", f"the reference turns at up to {w_ref:.2f} rad/s, above the robots' w_max = "
                                        f"{w_max:g} rad/s: slow it down or widen its turns, or raise limits.w_max"))
    for k, rid in enumerate(ids):
        if ctl[k] != "do":
            continue
        if sc.obstacles:
            out.append(Finding("warning", f"robot {rid}: Do's method assumes a task space free of obstacles other "
                                          f"than the robots: its law ignores the scenario's obstacles"))
        if setpoint:
            out.append(Finding("error", f"robot {rid}: controller do needs a moving reference (Do's method assumes "
                                        f"u_d > 0), not a set-point: use vfo_apf or vfo_dyn"))
        elif _gain(sc, k, "k1") * vmax_ref >= 1.0:
            out.append(Finding("warning", f"robot {rid}: Do's k0 u_d = {_gain(sc, k, 'k1') * vmax_ref:.2f} >= 1 (gain "
                                          f"k1 = k0): ζ2 may vanish and α_θ jump"))
    return sorted(out, key=lambda f: f.level != "error")
