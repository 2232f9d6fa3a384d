"""Scenario files: the YAML contract shared by ``lab sim`` (offline) and ``lab up`` (distributed).

    name: crossing
    duration: 40            # [s] simulated
    seed: 1
    arena: [-2.0, -1.6, 2.0, 1.6]   # [m] xmin, ymin, xmax, ymax (the 4 x 3.2 m scene)
    camera: ideal           # ideal | noisy | rendered
    robots:
      - {id: 1, pose: [-1.5, 0.0, 0.0], controller: vfo_apf, gains: {kp: 1.0}}
      - {id: 2, pose: [1.5, 0.0, 3.14], controller: {use: "my_laws:GoToGoal", params: {k: 2.0}}}
    reference:
      kind: setpoint        # setpoint | circle | lemniscate | sinusoid | line
      targets: {1: [1.5, 0.0]}      # setpoint only
      offsets: {1: [0.0, 0.0]}      # formation offsets l_xi, l_yi (trajectories)
      # ...the kind's parameters (mechalab/protocol/references.py), e.g. center: [0, 0], radius: 1, period: 30
    obstacles:
      - {center: [0.0, 0.8], radius: 0.15}
    faults: {...}           # optional, mechalab/protocol/faults/spec.py

Optional extensions (defaults keep old files valid): ``description``, ``limits`` (v_max, w_max,
joint), ``link`` (rs232 | cc2500 | ideal, the high/low-level link of every robot), ``pose_noise``
(noisy camera: position σ [m], heading σ [rad]), ``start_time`` (s of the reference at t = 0),
``plant`` (``dynamic``: the wheel-level dynamics with motors, the default; ``kinematic``: the
seed's unicycle, controls applied as velocities — torque-level controllers refused), and per
robot ``payload`` [kg] (carried on the axle: the true body differs from the model the controllers
use).  A robot's ``controller`` is a built-in (vfo, vfo_apf, vfo_dyn, do; tuned by ``gains``), a
name registered in the ``mechalab.controllers`` entry-point group, or ``{use: "module:Class",
params: {...}}`` — the module found on the import path or next to the scenario file
(``mechalab/protocol/robot_control.py``).  Unknown keys and bad values raise :class:`ScenarioError` naming
the key; so does a controller that does not import, lacks the protocol's methods, or is given a
parameter it does not declare.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.faults import FaultSpec
from mechalab.protocol.gains import validate_gains, validate_limits
from mechalab.protocol.references import validate_reference_params
from mechalab.protocol.robot_control import BUILTIN_CONTROLLERS, controller_class, make_law, validate_params

__all__ = ["ROBOT_RADIUS", "SCENARIO_KINDS", "ObstacleSpec", "ReferenceSpec", "RobotSpec", "Scenario", "ScenarioKind",
           "dump_scenario", "load_scenario", "scenario_kind"]

ROBOT_RADIUS = 0.085  # [m] MTV3 body, Ø170 mm
TORQUE_CONTROLLERS = ("vfo_dyn", "do")  # command wheel torques
M = TypeVar("M", bound=BaseModel)

Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ControllerUse(_Strict):
    """A controller that is not a built-in: ``use`` ("module:Class" or a registered name) and the
    ``params`` it declares."""

    use: Annotated[str, Field(min_length=1, max_length=200)]
    params: dict[str, float] = {}


class RobotSpec(_Strict):
    id: Annotated[int, Field(ge=0, le=254, strict=True)]
    pose: Annotated[list[float], Field(min_length=3, max_length=3)]
    controller: Annotated[str, Field(min_length=1, max_length=200)] | ControllerUse = "vfo"
    gains: dict[str, float] = {}
    payload: Annotated[float, Field(ge=0.0, le=5.0)] = 0.0  # [kg] carried on the wheel axle

    @field_validator("controller")
    @classmethod
    def _controller(cls, c: str | ControllerUse, info: ValidationInfo) -> str | ControllerUse:
        """A controller that is not a built-in is found now (importing a user's module) and its
        params checked against what its class declares."""
        if isinstance(c, str) and c in BUILTIN_CONTROLLERS:
            return c
        use, params = (c, {}) if isinstance(c, str) else (c.use, c.params)
        try:
            validate_params(controller_class(use, (info.context or {}).get("base"), "controller"), params, "params")
        except ConfigError as exc:
            raise ValueError(str(exc).removeprefix("controller: ")) from None
        return c

    @model_validator(mode="after")
    def _gains(self) -> RobotSpec:
        try:
            if self.builtin:
                validate_gains(self.controller_name, self.gains, f"robot {self.id} gains")
            elif self.gains:
                raise ConfigError(f"robot {self.id}: 'gains' tune the built-in controllers; {self.use} takes "
                                  "'params'")
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    @property
    def builtin(self) -> bool:
        return isinstance(self.controller, str) and self.controller in BUILTIN_CONTROLLERS

    @property
    def use(self) -> str:
        return self.controller if isinstance(self.controller, str) else self.controller.use

    @property
    def params(self) -> dict[str, float]:
        return {} if isinstance(self.controller, str) else dict(self.controller.params)

    @property
    def controller_name(self) -> str:
        """What telemetry and tables call it: a built-in's name, else its class's (as the robot
        reports it: a law registered as ``pursuit`` whose class is ``Pursuit`` is ``Pursuit``)."""
        if self.builtin:
            return self.use
        if ":" in self.use:
            return self.use.rpartition(":")[2].rpartition(".")[2]
        return controller_class(self.use).__name__

    def law(self, base: Path | list[Path] | None = None) -> Any:
        """The controller to run: a built-in's name (the high level runs those vectorized), else
        an instance of the user's class with its params."""
        return self.controller_name if self.builtin else make_law(self.use, self.params, base,
                                                                    f"robot {self.id} controller")


class ObstacleSpec(_Strict):
    center: Vec2
    radius: Annotated[float, Field(gt=0.0, le=5.0)]


class ReferenceSpec(BaseModel):
    """``kind`` plus its parameters; ``offsets`` and ``targets`` per robot id."""

    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)
    kind: Literal["setpoint", "circle", "lemniscate", "sinusoid", "line"]
    offsets: dict[int, Vec2] = {}
    targets: dict[int, Vec2] = {}

    @property
    def params(self) -> dict[str, float]:
        """The kind's parameters, validated, defaults filled in."""
        return validate_reference_params(self.kind, dict(self.model_extra or {}), "reference")

    @model_validator(mode="after")
    def _check(self) -> ReferenceSpec:
        try:
            self.params  # noqa: B018  (validates the extra keys)
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        if self.kind != "setpoint" and self.targets:
            raise ValueError("'targets' is for kind: setpoint only (use 'offsets' for a formation)")
        return self


class Scenario(_Strict):
    name: Annotated[str, Field(min_length=1, max_length=64)]
    duration: Annotated[float, Field(gt=0.0, le=3600.0)]
    seed: Annotated[int, Field(ge=0, strict=True)] = 0
    arena: Annotated[list[float], Field(min_length=4, max_length=4)] = [-2.0, -1.6, 2.0, 1.6]
    camera: Literal["ideal", "noisy", "rendered"] = "ideal"
    robots: Annotated[list[RobotSpec], Field(min_length=1, max_length=254)]
    reference: ReferenceSpec
    obstacles: list[ObstacleSpec] = []
    faults: dict[str, Any] | None = None
    description: str = ""
    limits: dict[str, float] = {}
    link: Literal["rs232", "cc2500", "ideal"] = "rs232"
    pose_noise: Annotated[list[float], Field(min_length=2, max_length=2)] = [0.002, 0.005]
    start_time: float = 0.0
    plant: Literal["dynamic", "kinematic"] = "dynamic"
    import_path: list[str] = []  # directories (relative to the file) its controllers' modules are found in
    _base: list[Path] | None = PrivateAttr(default=None)  # the file's directory and import_path, resolved

    def laws(self) -> list[Any]:
        """Each robot's controller to run (``RobotSpec.law``), found as the file named them."""
        return [r.law(self._base) for r in self.robots]

    def law(self, robot: int) -> Any:
        """Robot ``robot``'s controller to run (a process hosting some of the robots builds only theirs)."""
        return next(r for r in self.robots if r.id == robot).law(self._base)

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        xmin, ymin, xmax, ymax = self.arena
        if not (xmin < xmax and ymin < ymax):
            raise ValueError(f"arena {self.arena}: need xmin < xmax and ymin < ymax")
        ids = [r.id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ValueError(f"robots: ids must be unique, got {ids}")
        for r in self.robots:
            if self.plant == "kinematic" and r.builtin and r.controller in TORQUE_CONTROLLERS:
                raise ValueError(f"robot {r.id}: controller {r.controller} commands wheel torques, which a kinematic "
                                 f"body has no input for (plant: kinematic); use vfo or vfo_apf, or plant: dynamic")
            x, y, th = r.pose
            inside_x = xmin + ROBOT_RADIUS <= x <= xmax - ROBOT_RADIUS
            if not (inside_x and ymin + ROBOT_RADIUS <= y <= ymax - ROBOT_RADIUS):
                raise ValueError(f"robot {r.id}: pose ({x}, {y}) is not inside the arena {self.arena}")
            if not math.isfinite(th):
                raise ValueError(f"robot {r.id}: heading {th} is not finite")
        for i, a in enumerate(self.robots):
            for b in self.robots[i + 1 :]:
                d = math.dist(a.pose[:2], b.pose[:2])
                if d < 2 * ROBOT_RADIUS:
                    raise ValueError(f"robots {a.id} and {b.id} start {d:.3f} m apart: closer than "
                                     f"{2 * ROBOT_RADIUS} m, they overlap")
            for k, o in enumerate(self.obstacles):
                if math.dist(a.pose[:2], o.center) < o.radius + ROBOT_RADIUS:
                    raise ValueError(f"robot {a.id} starts inside obstacle {k}")
        for key, what in ((self.reference.offsets, "offsets"), (self.reference.targets, "targets")):
            unknown = set(key) - set(ids)
            if unknown:
                raise ValueError(f"reference.{what}: robot id(s) {sorted(unknown)} not in robots")
        if self.reference.kind == "setpoint":
            missing = set(ids) - set(self.reference.targets)
            if missing:
                raise ValueError(f"reference.targets: kind setpoint needs a target for robot(s) {sorted(missing)}")
        try:
            validate_limits(self.limits, "limits")
            if self.faults is not None:
                FaultSpec.from_dict(self.faults, "faults")
        except ConfigError as exc:
            raise ValueError(str(exc)) from None
        return self

    @property
    def fault_spec(self) -> FaultSpec:
        return FaultSpec.from_dict(self.faults, "faults") if self.faults else FaultSpec()

    def offset(self, robot: int) -> tuple[float, float]:
        lx, ly = self.reference.offsets.get(robot, [0.0, 0.0])
        return float(lx), float(ly)


def describe_validation_error(exc: ValidationError, where: str) -> str:
    """The first three errors of a scenario's validation, each as '<file>: <key path>: <what>'."""
    parts = []
    for err in exc.errors(include_url=False)[:3]:
        loc = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in err["loc"]).lstrip(".") or "<top>"
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        parts.append(f"{where}: {loc}: {msg}")
    return "; ".join(parts)


def validate_mapping(model: type[M], data: Any, where: str, base: list[Path] | None = None) -> M:
    """``data`` (a scenario's YAML) validated as ``model``; one :class:`ScenarioError` naming the
    keys. ``base``: where a scenario's own controller modules are found (its directory, its
    ``import_path``)."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{where}: a scenario is a mapping, got {type(data).__name__}")
    try:
        return model.model_validate(data, context={"base": base})
    except ValidationError as exc:
        raise ScenarioError(describe_validation_error(exc, where)) from None


def read_yaml(path: str | Path) -> Any:
    """A scenario file's YAML, or a :class:`ScenarioError` saying why not."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"{p}: no such scenario file") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{p}: not valid YAML ({exc})") from None


def parse_scenario(data: Any, where: str = "scenario", base: Path | None = None) -> Scenario:
    """``data`` validated; ``base``: the directory it was read from (its ``import_path`` is relative to it)."""
    dirs = [] if base is None else [base]
    extra = data.get("import_path", []) if isinstance(data, dict) else []
    if isinstance(extra, list):
        dirs += [((base or Path.cwd()) / str(d)).resolve() for d in extra]
    sc = validate_mapping(Scenario, data, where, dirs)
    sc._base = dirs
    return sc


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_yaml(path), str(path), Path(path).resolve().parent)


def dump_scenario(sc: Scenario, path: Path) -> Path:
    """``sc`` written to ``path`` as the services read it, its controllers still found where the
    original file found them (its directories become the copy's ``import_path``)."""
    data = sc.model_dump(mode="json", exclude_none=True)
    data["import_path"] = [str(d) for d in sc._base or []]
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def scenario_with(path: Path, out: Path, **keys: Any) -> Path:
    """A copy of a scenario file with ``keys`` set (e.g. ``sync="lockstep"``), written to ``out``."""
    data = yaml.safe_load(path.read_text())
    data.update(keys)
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out


# --- the kinds of scenario -------------------------------------------------------------------------
@dataclass(frozen=True)
class ScenarioKind:
    """What a kind of scenario file is to the commands and services, looked up once per file
    (``scenario_kind``): its loader, whether the overhead camera sees it (the localizer renders its
    robots), and which compose service runs its robots.  The loader is a ``"module:function"``
    string, imported when used — a kind's code (the swarm's numba kernels) is not loaded by a
    command that only reads a fleet file, and this module stays below the services it names."""

    name: str
    loader: str  # "module:function", path -> the validated scenario model
    camera: bool  # the localizer renders and localizes its robots
    # The compose service ``lab up`` runs once per robot (LAB_ROBOT=<id>): the swarm's agents, every
    # one a process.  None: the ``robots`` service, LAB_ROBOTS_PER_PROCESS robots a process.
    agent_service: str | None = None

    def load(self, path: str | Path) -> Any:
        return _entry(self.loader)(path)


def _entry(ref: str) -> Any:
    module, _, attr = ref.partition(":")
    return getattr(importlib.import_module(module), attr)


SCENARIO_KINDS: dict[str, ScenarioKind] = {
    "mobile": ScenarioKind("mobile", "mechalab.protocol.scenario:load_scenario", camera=True),
    "manipulator": ScenarioKind("manipulator", "mechalab.services.manipulator.scenario:load_manipulator_scenario",
                                camera=False, agent_service="manipulator"),
}


def scenario_kind(path: str | Path) -> ScenarioKind:
    """The kind of a scenario file, from its top-level ``kind:`` (absent: ``mobile``, the fleet).
    An unreadable file or an unknown kind is the mobile loader's to report (it names the key)."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError):
        return SCENARIO_KINDS["mobile"]
    name = str(data.get("kind", "mobile")) if isinstance(data, dict) else "mobile"
    return SCENARIO_KINDS.get(name, SCENARIO_KINDS["mobile"])
