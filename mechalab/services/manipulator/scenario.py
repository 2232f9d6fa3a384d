"""Manipulator-swarm scenario files (``kind: manipulator``): the seed 001 Tables as YAML.

    kind: manipulator
    name: manip_arrowhead_4
    duration: 120            # [s] simulated
    dt: 0.01                 # [s] RK4 step
    robot: {l1: 1.2, b1: 0.7, l2: 0.8, l3: 0.8, eps: [0.2, 0.1, 0.3]}
    workspace: [28, 28]      # η1, η2
    limits: {v_max: 10, phi_max: 1.2217, w2_max: 1, w3_max: 1}
    robots:                  # the first is the leader A_0
      - {id: 0, state: [x, y, θ1, θ2, θ3, v, ω1, ω2, ω3], target: [27, 14]}
      - {id: 1, state: [...], ghost: [2.5, -3], target: [23, 17]}   # target: where its walls are
    final_orientation: [0, 0.7854, -1.5708]
    max_distance: {"0-1": 5.5, "1-0": 5.5, ...}   # M_ij, every ordered pair
    heading_error: 0.2
    obstacles: [{center: [11, 17], radius: 2}]
    ghost_walls: {front: 1.0, side: 1.5, back: 3.0}
    target_radius: 0.25
    params: {alpha: 0.01, gamma: 0.5, zeta: 1.2, xi: 0.5, beta: 0.1, psi: 0.01, phi: 0.5, sigma: 0.1,
             delta: 15, rho: 1}
    law: gradient            # (15)'s f/g terms: the derivatives of (14), or "printed" as the paper
                             # prints them (swarm.py lists the differences)
    printed_slips: [2]       # law printed only: keep these of its four slips (default all)
    sync: free               # live: free (each agent at its own rate, never waiting; default) or
                             # lockstep (every agent waits for every peer's step: lab sim bit for bit)
    stale_after: 0.5         # [s] sync free: a peer silent this long stops an agent (free.py)

Unknown keys and bad values raise :class:`ScenarioError` naming the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mechalab.protocol.scenario import read_yaml, validate_mapping
from mechalab.services.manipulator.swarm import SLIPS, SwarmParams, ghost_walls

Pos = Annotated[float, Field(gt=0.0)]
STALE_AFTER = 0.5  # [s] of swarm time a peer may be silent before a free-running agent stops (free.py)
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Dimensions(_Strict):
    l1: Pos
    b1: Pos
    l2: Pos
    l3: Pos
    eps: Annotated[list[Annotated[float, Field(ge=0.0)]], Field(min_length=3, max_length=3)]


class Limits(_Strict):
    v_max: Pos
    phi_max: Annotated[float, Field(gt=0.0, lt=1.5707963)]
    w2_max: Pos
    w3_max: Pos


class Member(_Strict):
    id: Annotated[int, Field(ge=0, le=254, strict=True)]
    state: Annotated[list[float], Field(min_length=9, max_length=9)]
    target: Vec2  # the Tables' target centre (a follower's real target is its ghost: final_targets)
    ghost: Vec2 | None = None  # (k_i1, k_i2) of a follower


class Walls(_Strict):
    front: Pos = 1.0
    side: Pos = 1.5
    back: Pos = 3.0


class Tuning(_Strict):
    alpha: Pos = 0.01
    gamma: Pos = 0.5
    zeta: Pos = 1.2
    xi: Pos = 0.5
    beta: Pos = 0.1
    psi: Pos = 0.01
    phi: Pos = 0.5
    sigma: Pos = 0.1
    delta: Pos = 15.0
    rho: Annotated[float, Field(ge=0.0)] = 1.0


class Obstacle(_Strict):
    center: Vec2
    radius: Pos


class ManipulatorScenario(_Strict):
    kind: Literal["manipulator"]
    name: str
    description: str = ""
    duration: Annotated[float, Field(gt=0.0, le=3600.0)]
    dt: Annotated[float, Field(gt=0.0, le=0.1)] = 0.01
    robot: Dimensions
    workspace: Vec2
    limits: Limits
    robots: Annotated[list[Member], Field(min_length=1, max_length=32)]
    final_orientation: Annotated[list[float], Field(min_length=3, max_length=3)]
    max_distance: dict[str, Pos]
    heading_error: Pos
    obstacles: list[Obstacle] = []
    ghost_walls: Walls = Walls()
    target_radius: Pos = 0.25
    params: Tuning = Tuning()
    law: Literal["gradient", "printed"] = "gradient"  # (15)'s f/g terms: derivatives of (14), or as printed
    printed_slips: list[Literal[1, 2, 3, 4]] | None = None  # law printed: only these slips (swarm.py)
    sync: Literal["free", "lockstep"] = "free"  # how the live agents keep time (node.py, free.py)
    stale_after: Annotated[float, Field(gt=0.0, le=10.0)] = STALE_AFTER  # [s] sync free: a silent peer stops an agent

    @model_validator(mode="after")
    def _check(self) -> ManipulatorScenario:
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError("robots: duplicate id")
        if self.stale_after < 2 * self.dt:
            raise ValueError(f"stale_after: {self.stale_after} s is shorter than two steps of dt = {self.dt} s")
        if self.printed_slips is not None and self.law != "printed":
            raise ValueError("printed_slips: only with law: printed")
        for r in self.robots[1:]:
            if r.ghost is None:
                raise ValueError(f"robots: follower {r.id} needs its ghost offset")
        for a in ids:
            for b in ids:
                if a != b and f"{a}-{b}" not in self.max_distance:
                    raise ValueError(f"max_distance: no M for the pair {a}-{b}")
        return self

    def params_(self) -> SwarmParams:
        """The numerical parameters of (14)/(15)."""
        n = len(self.robots)
        ids = [r.id for r in self.robots]
        M = np.ones((n, n))
        for i, a in enumerate(ids):
            for j, b in enumerate(ids):
                if a != b:
                    M[i, j] = self.max_distance[f"{a}-{b}"]
        k = np.zeros((n, 2))
        for i, r in enumerate(self.robots[1:], start=1):
            assert r.ghost is not None
            k[i] = r.ghost
        final = np.tile(np.asarray(self.final_orientation, float), (n, 1))
        w = self.ghost_walls
        walls = np.stack([ghost_walls(c, self.final_orientation[0], w.front, w.side, w.back)
                          for c in self.final_targets(k)])
        t = self.params
        d = self.robot
        return SwarmParams(
            l1=d.l1, b1=d.b1, l2=d.l2, l3=d.l3, eps=(d.eps[0], d.eps[1], d.eps[2]),
            target0=np.asarray(self.robots[0].target, float), k=k, final=final, rho=np.full((n, 3), t.rho), M=M,
            eps_heading=np.full(n, self.heading_error),
            obstacles=np.array([[*o.center, o.radius] for o in self.obstacles]).reshape(-1, 3),
            walls=walls, eta=(self.workspace[0], self.workspace[1]), v_max=self.limits.v_max,
            phi_max=self.limits.phi_max, w2_max=self.limits.w2_max, w3_max=self.limits.w3_max,
            alpha=np.full(8, t.alpha), gamma=t.gamma, zeta=t.zeta, xi=np.full(3, t.xi), beta=np.full(4, t.beta),
            psi=t.psi, phi=t.phi, sigma=t.sigma, delta=np.full(4, t.delta), target_radius=self.target_radius,
            law=self.law, slips=tuple(sorted(set(self.printed_slips or SLIPS))))

    def final_targets(self, k: np.ndarray | None = None) -> np.ndarray:
        """(N, 2) where each end effector should end: the leader's target, and each follower's ghost
        target once the leader is at its target with the final orientations. The Tables' follower
        targets are these rounded (Table 1: (23, 17) for (22.77, 17)); the ghost walls go here."""
        if k is None:
            k = np.array([[0.0, 0.0]] + [r.ghost for r in self.robots[1:]], float)  # type: ignore[misc]
        d = self.robot
        th = np.cumsum(self.final_orientation)
        lead = np.asarray(self.robots[0].target, float)
        platform = lead - (d.l1 / 2) * np.array([np.cos(th[0]), np.sin(th[0])]) \
            - d.l2 * np.array([np.cos(th[1]), np.sin(th[1])]) - d.l3 * np.array([np.cos(th[2]), np.sin(th[2])])
        out = platform[None, :] - k
        out[0] = lead
        return out

    def initial_state(self) -> np.ndarray:
        return np.array([r.state for r in self.robots], float)


def parse_manipulator_scenario(data: Any, where: str = "scenario") -> ManipulatorScenario:
    return validate_mapping(ManipulatorScenario, data, where)


def load_manipulator_scenario(path: str | Path) -> ManipulatorScenario:
    return parse_manipulator_scenario(read_yaml(path), str(path))
