"""A sweep, as data: one fleet scenario, a grid of parameters, seeds and a mode — parsed, checked
and expanded into its runs before any run starts.

A grid key names what to vary:

* a gain of the built-in laws (``kp``, ``ka``, ``sigma``, ...: ``lab params list``): every robot
  whose law has that gain;
* a limit (``v_max``, ``w_max``, ``joint``): the scenario's ``limits``;
* ``controller``: every robot's law (a built-in, a registered name or ``module:Class``);
* ``params.NAME``: a parameter of every robot's own law (``controller: {use:, params:}``);
* anything else: a path into the scenario file, ``faults.rules[0].loss``, ``reference.radius``,
  ``robots[2].pose[0]``, ``camera`` — the path up to its last part must exist in the file.

Values are numbers (``10%`` is 0.1), or words. A run is a pure function of the scenario (with its
parameters applied), its seed (the scenario's ``seed`` and its ``faults.seed``) and the mode: its
key is a hash of exactly these, so a sweep's rows are the same on one worker or many, and a sweep
run again finds the rows it already has.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.gains import CONTROLLER_GAINS, GAINS, LIMITS

__all__ = ["Axis", "Run", "SweepSpec", "apply_param", "parse_grid", "parse_seeds", "parse_value"]

Value = float | int | str
Mode = Literal["sim", "live"]
MAX_RUNS = 1_000_000
# where a grid key may add what the file leaves at its default (their own checks name a wrong key):
# a reference's parameters, a fault rule's models
OPEN_MAPPINGS = ("reference", "faults")
_TOKEN = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]")


@dataclass(frozen=True)
class Axis:
    """One grid key and its values, in the order given."""

    key: str
    values: tuple[Value, ...]


@dataclass(frozen=True)
class Run:
    """One run of a sweep: everything its row depends on, and the key that names it."""

    key: str
    params: tuple[tuple[str, Value], ...]  # (grid key, value) in grid order
    seed: int
    mode: Mode
    scenario: dict[str, Any]  # the file's data with the parameters applied and the seed set
    base: str  # the scenario file's directory: its controllers' modules are found from there
    duration: float | None
    timeout: float  # [s] of wall time; the run is then a row "timeout"


@dataclass(frozen=True)
class SweepSpec:
    """What ``lab sweep`` was asked: the scenario file (its text kept: the sweep's record), the
    grid, the seeds, the mode, and the run's duration and time limit."""

    scenario_path: Path
    scenario_text: str
    axes: tuple[Axis, ...]
    seeds: tuple[int, ...]
    mode: Mode = "sim"
    duration: float | None = None
    timeout: float = 600.0
    data: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)  # the file, parsed

    @classmethod
    def build(cls, scenario: Path, grid: list[str], seeds: str, mode: Mode = "sim", duration: float | None = None,
              timeout: float = 600.0) -> SweepSpec:
        """Parse everything; :class:`ConfigError` names what is wrong (exit 2, nothing started)."""
        if mode not in ("sim", "live"):
            raise ConfigError(f"--mode {mode!r}: sim or live")
        if duration is not None and not 0 < duration <= 3600:
            raise ConfigError(f"--duration {duration}: must be in (0, 3600] s")
        if not 0 < timeout <= 86400:
            raise ConfigError(f"--timeout {timeout}: must be in (0, 86400] s")
        try:
            text = scenario.read_text()
        except OSError as exc:
            raise ConfigError(f"{scenario}: {exc.strerror or exc}") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{scenario}: not valid YAML ({exc})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{scenario}: a scenario is a mapping")
        if data.get("kind", "mobile") != "mobile":
            raise ConfigError(f"{scenario}: lab sweep runs fleet scenarios (kind: {data.get('kind')!r})")
        axes = parse_grid(grid)
        spec = cls(scenario, text, axes, parse_seeds(seeds), mode, duration, timeout, data)
        n = spec.size()
        if n > MAX_RUNS:
            raise ConfigError(f"the sweep has {n} runs; at most {MAX_RUNS}")
        return spec

    def size(self) -> int:
        n = len(self.seeds)
        for a in self.axes:
            n *= len(a.values)
        return n

    def combinations(self) -> list[tuple[tuple[str, Value], ...]]:
        """Every combination of the grid's values, the first key varying slowest."""
        combos: list[tuple[tuple[str, Value], ...]] = [()]
        for a in self.axes:
            combos = [(*c, (a.key, v)) for c in combos for v in a.values]
        return combos

    def id(self) -> str:
        """The sweep's name: a hash of what was asked."""
        return _digest(self.to_dict())[:12]

    def to_dict(self) -> dict[str, Any]:
        return {"scenario": str(self.scenario_path), "scenario_text": self.scenario_text,
                "grid": [[a.key, list(a.values)] for a in self.axes], "seeds": list(self.seeds), "mode": self.mode,
                "duration": self.duration, "timeout": self.timeout}

    def runs(self) -> list[Run]:
        """Every run, each combination's scenario checked as ``lab sim`` checks a file (the first
        that fails is a :class:`ConfigError` naming the combination)."""
        from mechalab.protocol.scenario import parse_scenario
        from mechalab.services.robot_agent.scenario_checks import check_scenario

        base = self.scenario_path.resolve().parent
        out: list[Run] = []
        for combo in self.combinations():
            data = copy.deepcopy(self.data)
            for key, value in sorted(combo, key=lambda kv: kv[0] != "controller"):  # the law first: its gains
                apply_param(data, key, value)
            where = ", ".join(f"{k}={v}" for k, v in combo) or "the scenario"
            try:
                sc = parse_scenario(data, f"{self.scenario_path} with {where}", base)
            except ScenarioError as exc:
                raise ConfigError(str(exc)) from None
            errors = [f.message for f in check_scenario(sc) if f.level == "error"]
            if errors:
                raise ConfigError(f"{self.scenario_path} with {where}: {'; '.join(errors)}")
            for seed in self.seeds:
                run_data = copy.deepcopy(data)
                run_data["seed"] = seed
                if isinstance(run_data.get("faults"), dict) and "faults.seed" not in dict(combo):
                    run_data["faults"]["seed"] = seed  # each seed its own realization of the faults
                key = _digest({"scenario": run_data, "mode": self.mode, "duration": self.duration})[:20]
                out.append(Run(key, combo, seed, self.mode, run_data, str(base), self.duration, self.timeout))
        return out


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def parse_value(text: str) -> Value:
    """``"10%"`` -> 0.1, ``"2"`` -> 2, ``"0.5"`` -> 0.5, ``"do"`` -> ``"do"``."""
    s = text.strip()
    try:
        if s.endswith("%"):
            return float(s[:-1]) / 100.0
        if re.fullmatch(r"[+-]?\d+", s):
            return int(s)
        return float(s)
    except ValueError:
        return s


def parse_grid(grid: list[str]) -> tuple[Axis, ...]:
    """``["kp=0.5,1,2", "controller=vfo_apf,do"]`` -> the axes (a key given twice is an error)."""
    axes: list[Axis] = []
    for item in grid:
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"--grid {item!r}: expected KEY=V1,V2,...")
        values = [v for v in (x.strip() for x in raw.split(",")) if v]
        if not values:
            raise ConfigError(f"--grid {key}: no values (expected {key}=V1,V2,...)")
        if any(a.key == key for a in axes):
            raise ConfigError(f"--grid {key}: given twice")
        parsed = tuple(parse_value(v) for v in values)
        if len(set(parsed)) != len(parsed):
            raise ConfigError(f"--grid {key}: a value repeats ({raw})")
        _check_key(key)
        axes.append(Axis(key, parsed))
    return tuple(axes)


def _check_key(key: str) -> None:
    if key in ("controller", "seed", "faults.seed") or key in GAINS or key in LIMITS:
        if key == "seed":
            raise ConfigError("--grid seed: the seeds are --seeds")
        return
    if key.startswith("params."):
        if not re.fullmatch(r"params\.[A-Za-z_][A-Za-z0-9_]*", key):
            raise ConfigError(f"--grid {key}: params.NAME, NAME a parameter of the robots' own law")
        return
    _path(key)


def _path(key: str) -> list[str | int]:
    parts: list[str | int] = []
    for piece in key.split("."):
        if not piece:
            raise ConfigError(f"--grid {key}: unknown key (an empty part)")
        pos = 0
        first = True
        while pos < len(piece):
            m = _TOKEN.match(piece, pos)
            if m is None or (first and m.group(1) is None) or (not first and m.group(1) is not None):
                raise ConfigError(f"--grid {key}: unknown key (not NAME, NAME[i] or a dotted path of them)")
            parts.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
            pos = m.end()
            first = False
    return parts


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-99"``, ``"0,5,7"``, ``"0-9,20-24"`` -> the seeds, in order, each once."""
    out: list[int] = []
    for chunk in (c.strip() for c in str(text).split(",")):
        if not chunk:
            raise ConfigError(f"--seeds {text!r}: an empty item")
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", chunk)
        if m is None:
            raise ConfigError(f"--seeds {text!r}: {chunk!r} is not N or A-B (non-negative integers)")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        if b < a:
            raise ConfigError(f"--seeds {chunk}: the range ends before it starts")
        if b - a >= MAX_RUNS:
            raise ConfigError(f"--seeds {chunk}: more than {MAX_RUNS} seeds")
        out.extend(range(a, b + 1))
    if len(set(out)) != len(out):
        raise ConfigError(f"--seeds {text!r}: a seed repeats")
    return tuple(out)


def apply_param(data: dict[str, Any], key: str, value: Value) -> None:
    """Set grid key ``key`` to ``value`` in the scenario's data (see the module's docstring)."""
    robots = data.get("robots")
    if key == "controller":
        if not isinstance(robots, list):
            raise ConfigError("--grid controller: the scenario has no robots")
        for r in robots:
            if isinstance(r, dict):
                r["controller"] = str(value)
        return
    if key in GAINS:
        hit = False
        for r in robots if isinstance(robots, list) else []:
            if isinstance(r, dict) and isinstance(r.get("controller", "vfo"), str):
                ctl = r.get("controller", "vfo")  # the scenario's default law
                if key in CONTROLLER_GAINS.get(ctl, ()):
                    r.setdefault("gains", {})[key] = value
                    hit = True
        if not hit:
            raise ConfigError(f"--grid {key}: no robot's law has the gain {key!r} (lab params list)")
        return
    if key in LIMITS:
        data.setdefault("limits", {})[key] = value
        return
    if key.startswith("params."):
        name = key.removeprefix("params.")
        hit = False
        for r in robots if isinstance(robots, list) else []:
            ctl = r.get("controller") if isinstance(r, dict) else None
            if isinstance(ctl, dict):
                ctl.setdefault("params", {})[name] = value
                hit = True
        if not hit:
            raise ConfigError(f"--grid {key}: no robot runs a law of its own (controller: {{use:, params:}})")
        return
    if key == "faults.seed":
        faults = data.get("faults")
        if not isinstance(faults, dict):
            raise ConfigError("--grid faults.seed: the scenario has no faults block")
        faults["seed"] = value
        return
    parts = _path(key)
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        node = _child(node, part, key, parts[: depth + 1])
    last = parts[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or not 0 <= last < len(node):
            raise ConfigError(f"--grid {key}: unknown key ({_show(parts)} is not in the scenario)")
        node[last] = value
    elif isinstance(node, dict):
        if last not in node and parts[0] not in OPEN_MAPPINGS:
            raise ConfigError(f"--grid {key}: unknown key ({_show(parts)} is not in the scenario)")
        node[last] = value
    else:
        raise ConfigError(f"--grid {key}: unknown key ({_show(parts[:-1])} is not a mapping)")


def _child(node: Any, part: str | int, key: str, upto: list[str | int]) -> Any:
    if isinstance(part, int):
        if isinstance(node, list) and 0 <= part < len(node):
            return node[part]
    elif isinstance(node, dict) and part in node:
        return node[part]
    raise ConfigError(f"--grid {key}: unknown key ({_show(upto)} is not in the scenario)")


def _show(parts: list[str | int]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "the scenario"
