"""The built-in controllers as classes of the controller protocol, registered in the
``mechalab.controllers`` entry-point group like anyone's (``pyproject.toml``).

The high level runs a built-in over all its robots in one compiled call (``VFOLaw``/``DoLaw``,
gains and limits as per-robot arrays the operator changes live); these classes are the same laws
for one robot through ``init``/``step`` (the N = 1 case of the same call: bit for bit what the
vectorized path does, ``tests/robot_agent/test_user_controllers.py``), so a user can wrap, compare
or replay a built-in like their own. Their parameters are the gains the controller uses
(``mechalab/protocol/gains.py``), with the same ranges and defaults.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np

from mechalab.protocol.gains import CONTROLLER_GAINS, GAINS, LIMITS, defaults
from mechalab.protocol.robot_control import Observation, Target, Torques, Wheels, param
from mechalab.services.robot_agent.do import DoLaw, DoState
from mechalab.services.robot_agent.params import MTV3, RobotParams
from mechalab.services.robot_agent.vfo import ControlInput, Scene, Task, VFOLaw, VFOState

__all__ = ["VFO", "BuiltinLaw", "Do", "VFOApf", "VFODyn"]


class BuiltinLaw:
    """One robot through a built-in vectorized law; ``_builtin`` makes the subclasses, each naming
    its law (``BUILTIN``) and how to build it for a robot's parameters (``MAKE``)."""

    BUILTIN: ClassVar[str]
    MAKE: ClassVar[Callable[[RobotParams], Any]]

    def init(self, p: RobotParams = MTV3) -> tuple[Any, Any]:
        law = self.MAKE(p)
        return law, (DoState.new(1, p) if self.BUILTIN == "do" else VFOState.new(1))

    def step(self, state: tuple[Any, Any], obs: Observation, ref: Target, dt: float) -> tuple[Any, Wheels | Torques]:
        law, st = state
        inp = ControlInput(obs.t, np.array([obs.pose]), np.array([obs.velocity]))
        task = Task(ref.trajectory, np.array([ref.offset]), ref.t0)
        k = len(obs.neighbours)
        scene = Scene(obs.neighbours.reshape(1, k, 2), obs.neighbour_velocities.reshape(1, k, 2),
                      np.ones((1, k), dtype=bool), obs.obstacles)
        gains = {n: np.array([getattr(self, n, GAINS[n].default)]) for n in GAINS}
        limits = {n: np.array([s.default]) for n, s in LIMITS.items()}
        out = law.step(inp, task, scene, dt, gains, limits, st)
        w = out.wheels[0]
        return (law, st), (Torques(float(w[0]), float(w[1])) if out.mode == "torque" else Wheels(float(w[0]),
                                                                                                 float(w[1])))


def _builtin(name: str, cls_name: str, make: Any) -> type:
    """A frozen dataclass of the gains ``name`` uses (default, range, unit: ``mechalab/protocol/gains.py``)."""
    own = defaults(name)
    fields = [(g, float, param(own.get(g, GAINS[g].default), GAINS[g].lo, GAINS[g].hi, GAINS[g].unit, GAINS[g].doc))
              for g in CONTROLLER_GAINS[name]]
    cls = dataclasses.make_dataclass(cls_name, fields, bases=(BuiltinLaw,), frozen=True,
                                     namespace={"BUILTIN": name, "MAKE": staticmethod(make),
                                                "__doc__": f"The built-in {name!r} controller for one robot."})
    cls.__module__ = __name__
    return cls


VFO = _builtin("vfo", "VFO", lambda p: VFOLaw(model=p))
VFOApf = _builtin("vfo_apf", "VFOApf", lambda p: VFOLaw(apf=True, model=p))
VFODyn = _builtin("vfo_dyn", "VFODyn", lambda p: VFOLaw(apf=True, dynamic=True, model=p))
Do = _builtin("do", "Do", lambda p: DoLaw(p))
