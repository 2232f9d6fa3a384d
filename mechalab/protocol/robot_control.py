"""Your own controller for the mobile robots: what it observes, what it follows, what it commands.

A controller is a class with the lab's two methods (``mechalab/protocol/control.py``)::

    @dataclass(frozen=True)
    class GoToGoal:
        k: float = param(1.0, 0.0, 10.0, "1/s", "pull towards the goal")

        def init(self, p: RobotParams) -> None:            # the law's state at the start
            return None

        def step(self, state, obs: Observation, ref: Target, dt: float) -> tuple[None, Velocity]:
            ex, ey = ref.point[0] - obs.pose[0], ref.point[1] - obs.pose[1]
            ...
            return state, Velocity(v, w)

A scenario names it — ``controller: {use: "my_pkg.laws:GoToGoal", params: {k: 2.0}}`` — or by
the name it is registered under in the ``mechalab.controllers`` entry-point group (the built-ins
``vfo``, ``vfo_apf``, ``vfo_dyn`` and ``do`` are registered there the same way). Its parameters
are the dataclass fields declared with :func:`param` (default, range, unit); a scenario or ``lab
params`` can set only those, within their ranges. The robot's high level calls ``step`` once per
control period (50 Hz) for each robot it runs, in ``lab sim`` and live alike; a step that raises,
returns something that is not a command or not finite, or uses more than its period of CPU time
stops that robot's controller (zero command, the reason reported), the others go on.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.metadata
import math
import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from mechalab.protocol.errors import ConfigError

__all__ = ["BUILTIN_CONTROLLERS", "ENTRY_POINT_GROUP", "Observation", "ParamSpec", "Target", "Torques", "Velocity",
           "Wheels", "check_command", "controller_class", "declared_params", "make_law", "param", "validate_params"]

ENTRY_POINT_GROUP = "mechalab.controllers"
BUILTIN_CONTROLLERS = ("vfo", "vfo_apf", "vfo_dyn", "do")  # vectorized in the high level (robot_agent/laws.py)


# --- what a law sees and what it sends ------------------------------------------------------------
@dataclass(frozen=True)
class Observation:
    """One robot's view at a control tick: its own estimate and what the localizer broadcast."""

    robot: int
    t: float  # [s] lab time of the tick
    pose: tuple[float, float, float]  # [m, m, rad] the estimate: camera pose + dead reckoning
    velocity: tuple[float, float]  # [m/s, rad/s] measured (v, ω), from the wheel encoders
    pose_age: float  # [s] since the camera pose the estimate starts from
    neighbours: np.ndarray  # (K, 2) [m] positions of the other robots it knows of
    neighbour_velocities: np.ndarray  # (K, 2) [m/s]
    obstacles: np.ndarray  # (M, 3) [m] x, y, radius of the static obstacles
    ir_min: float  # [m] the closest of its IR proximity readings


@dataclass(frozen=True)
class Target:
    """What the robot follows now: its point of the task's reference (the formation's offset
    added; a set-point's target), that point's velocity and acceleration, and the reference's
    heading (None where it has none: a set-point, a standing reference)."""

    mode: str  # "trajectory", "formation" or "setpoint"
    point: tuple[float, float]  # [m]
    velocity: tuple[float, float]  # [m/s]
    acceleration: tuple[float, float]  # [m/s²]
    heading: float | None  # [rad]
    s: float  # [s] time along the reference (lab time less its start)
    # the task itself, for a law that runs its own time along the reference (VFO freezes it in
    # APF areas) or looks ahead: ``trajectory.evaluate(s)`` -> position, velocity, acceleration,
    # jerk (each (N, 2), s an array), to which the robot's ``offset`` adds; it starts at lab time ``t0``
    trajectory: Any = None
    offset: tuple[float, float] = (0.0, 0.0)
    t0: float = 0.0


class Velocity(NamedTuple):
    """Body velocities: forward speed v [m/s] and turn rate ω [rad/s] (the vehicle limits apply)."""

    v: float
    w: float


class Wheels(NamedTuple):
    """Wheel speed set-points [rad/s], left and right (the vehicle limits apply to the body velocities)."""

    left: float
    right: float


class Torques(NamedTuple):
    """Wheel torques [N·m], left and right: a dynamic-level law (the dynamic plant only)."""

    left: float
    right: float


def check_command(cmd: object) -> str | None:
    """Why ``cmd`` is not a command a robot can apply (None: it is one)."""
    if not isinstance(cmd, Velocity | Wheels | Torques):
        return f"step returned {type(cmd).__name__}, not Velocity, Wheels or Torques"
    if not all(math.isfinite(float(x)) for x in cmd):
        return f"step returned a command that is not finite: {cmd!r}"
    return None


# --- parameters -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamSpec:
    default: float
    lo: float
    hi: float
    unit: str = ""
    doc: str = ""


def param(default: float, lo: float, hi: float, unit: str = "", doc: str = "") -> Any:
    """A dataclass field the scenario and ``lab params`` may set, within [lo, hi]."""
    if not lo <= default <= hi:
        raise ValueError(f"param default {default} outside [{lo}, {hi}]")
    return field(default=float(default), metadata={"mechalab": ParamSpec(float(default), lo, hi, unit, doc)})


def declared_params(cls: type) -> dict[str, ParamSpec]:
    """The parameters ``cls`` declares (its :func:`param` fields)."""
    if not dataclasses.is_dataclass(cls):
        return {}
    return {f.name: f.metadata["mechalab"] for f in dataclasses.fields(cls) if "mechalab" in f.metadata}


def validate_params(cls: type, params: Mapping[str, Any], what: str) -> dict[str, float]:
    """``params`` checked against what ``cls`` declares: names and ranges."""
    spec = declared_params(cls)
    out: dict[str, float] = {}
    for k, v in params.items():
        if k not in spec:
            raise ConfigError(f"{what}: {cls.__name__} has no parameter {k!r} (it declares: "
                              f"{', '.join(spec) or 'none'})")
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"{what}: {k}={v!r} is not a finite number")
        s = spec[k]
        if not s.lo <= float(v) <= s.hi:
            raise ConfigError(f"{what}: {k}={v} outside [{s.lo:g}, {s.hi:g}] {s.unit}".rstrip())
        out[k] = float(v)
    return out


# --- finding a controller -----------------------------------------------------------------------------
@contextmanager
def _importable_from(base: Path | list[Path] | None) -> Iterator[None]:
    """``base`` (a scenario's directory and its ``import_path``) on the import path while a
    controller is imported: a scenario can name the module next to it."""
    dirs = [] if base is None else [base] if isinstance(base, Path) else list(base)
    added = [str(d) for d in dirs if str(d) not in sys.path]
    sys.path[:0] = added
    try:
        yield
    finally:
        for d in added:
            sys.path.remove(d)


def controller_class(name: str, base: Path | list[Path] | None = None, what: str = "controller") -> type:
    """The class ``name`` refers to — ``"module:Class"``, or a name registered in the
    ``mechalab.controllers`` entry-point group — checked to have the protocol's methods."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            with _importable_from(base):
                obj: Any = importlib.import_module(module)
        except Exception as exc:  # a user's module: whatever its import raises is the reason
            raise ConfigError(f"{what}: use {name!r}: module {module!r} does not import "
                              f"({type(exc).__name__}: {exc})") from None
        for part in attr.split("."):
            if not hasattr(obj, part):
                raise ConfigError(f"{what}: use {name!r}: module {module!r} has no {attr!r}")
            obj = getattr(obj, part)
    else:
        found = {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
        if name not in found:
            raise ConfigError(f"{what}: {name!r} is not a registered controller (registered: "
                              f"{', '.join(sorted(found)) or 'none'}; or use 'module:Class')")
        try:
            with _importable_from(base):
                obj = found[name].load()
        except Exception as exc:
            raise ConfigError(f"{what}: controller {name!r} ({found[name].value}) does not import "
                              f"({type(exc).__name__}: {exc})") from None
    if not isinstance(obj, type):
        raise ConfigError(f"{what}: {name!r} is a {type(obj).__name__}, not a class")
    missing = [m for m in ("init", "step") if not callable(getattr(obj, m, None))]
    if missing:
        raise ConfigError(f"{what}: {obj.__name__} lacks the controller protocol's {' and '.join(missing)} "
                          "(init(p) -> state, step(state, obs, ref, dt) -> (state, command))")
    return obj


def make_law(name: str, params: Mapping[str, Any], base: Path | list[Path] | None = None,
             what: str = "controller") -> Any:
    """An instance of the controller ``name`` with ``params`` (checked)."""
    cls = controller_class(name, base, what)
    checked = validate_params(cls, params, what)
    try:
        return cls(**checked)
    except Exception as exc:
        raise ConfigError(f"{what}: {cls.__name__}({', '.join(f'{k}={v}' for k, v in checked.items())}) "
                          f"raised {type(exc).__name__}: {exc}") from None
