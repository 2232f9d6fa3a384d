"""Read ``compose.yaml`` as the one source of truth for what the fleet runs.

``lab up`` and ``docker compose up`` run the same services with the same commands and environment.
This module loads the compose file, applies compose's variable interpolation (``${VAR}``,
``${VAR:-default}``, ``${VAR-default}``, ``${VAR:?message}``, ``$$``) with the launcher's own
variables, and turns each service into a :class:`ServiceSpec` the launcher can exec locally.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mechalab.protocol.errors import ConfigError

__all__ = ["ServiceSpec", "interpolate", "load_compose", "local_command"]

REPO_ROOT = Path(__file__).resolve().parents[3]
COMPOSE_FILE = REPO_ROOT / "compose.yaml"

_PLAIN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_BRACED = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)(?:(?P<op>:-|-|:\?|\?|:\+|\+)(?P<arg>.*))?$", re.S)


def interpolate(value: str, variables: Mapping[str, str], where: str = "") -> str:
    """Compose-style interpolation of one string (defaults may nest).

    >>> interpolate("tcp/${HOST:-router}:7447", {})
    'tcp/router:7447'
    >>> interpolate("$${literal} ${A}", {"A": "1"})
    '${literal} 1'
    """
    out: list[str] = []
    i, n = 0, len(value)
    while i < n:
        c = value[i]
        if c != "$" or i + 1 == n:
            out.append(c)
            i += 1
            continue
        nxt = value[i + 1]
        if nxt == "$":
            out.append("$")
            i += 2
        elif nxt == "{":
            depth, j = 1, i + 2
            while j < n and depth:
                depth += {"{": 1, "}": -1}.get(value[j], 0)
                j += 1
            if depth:
                raise ConfigError(f"{where}: unterminated ${{ in {value!r}")
            out.append(_expand(value[i + 2 : j - 1], variables, where))
            i = j
        else:
            m = _PLAIN.match(value, i + 1)
            if m:
                out.append(variables.get(m.group(0), ""))
                i = m.end()
            else:
                out.append("$")
                i += 1
    return "".join(out)


def _expand(inner: str, variables: Mapping[str, str], where: str) -> str:
    bm = _BRACED.match(inner)
    if not bm:
        raise ConfigError(f"{where}: unsupported interpolation ${{{inner}}}")
    name, op, arg = bm.group("name"), bm.group("op"), bm.group("arg") or ""
    val = variables.get(name)
    if op is None:
        return val or ""
    if op == ":-":
        return val if val else interpolate(arg, variables, where)
    if op == "-":
        return val if val is not None else interpolate(arg, variables, where)
    if op in (":?", "?"):
        if (op == ":?" and not val) or val is None:
            raise ConfigError(f"{where}: required variable {name} is not set: {arg}")
        return val
    if op == ":+":
        return interpolate(arg, variables, where) if val else ""
    return interpolate(arg, variables, where) if val is not None else ""  # "+"


def _interp_tree(node: Any, variables: Mapping[str, str], where: str) -> Any:
    if isinstance(node, str):
        return interpolate(node, variables, where)
    if isinstance(node, list):
        return [_interp_tree(v, variables, f"{where}[{i}]") for i, v in enumerate(node)]
    if isinstance(node, dict):
        return {k: _interp_tree(v, variables, f"{where}.{k}") for k, v in node.items()}
    return node


@dataclass(frozen=True)
class ServiceSpec:
    """One compose service, interpolated."""

    name: str
    command: tuple[str, ...]
    environment: dict[str, str] = field(default_factory=dict)
    depends_on: tuple[str, ...] = ()
    profiles: tuple[str, ...] = ()  # compose's: run only when one of these is asked for (empty: always)
    launch: bool = True  # x-lab-launch: false: not a lab service (the sweeps' Dask cluster), lab up leaves it be


def _environment(raw: Any, where: str) -> dict[str, str]:
    if raw is None:
        return {}
    if isinstance(raw, list):  # ["KEY=value", ...]
        out = {}
        for item in raw:
            if not isinstance(item, str) or "=" not in item:
                raise ConfigError(f"{where}: environment entry {item!r} must be KEY=value")
            k, v = item.split("=", 1)
            out[k] = v
        return out
    if isinstance(raw, dict):
        return {str(k): "" if v is None else str(v) for k, v in raw.items()}
    raise ConfigError(f"{where}: environment must be a mapping or a list, got {type(raw).__name__}")


def load_compose(path: Path = COMPOSE_FILE, variables: Mapping[str, str] | None = None) -> dict[str, ServiceSpec]:
    """Services of ``path`` in file order, with ``variables`` interpolated (compose semantics)."""
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"compose file {path} not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("services"), dict):
        raise ConfigError(f"{path}: needs a 'services' mapping")
    variables = variables or {}
    out: dict[str, ServiceSpec] = {}
    for name, svc in doc["services"].items():
        where = f"{path.name}:services.{name}"
        if not isinstance(svc, dict):
            raise ConfigError(f"{where}: must be a mapping")
        svc = _interp_tree(svc, variables, where)
        cmd = svc.get("command")
        if isinstance(cmd, str):
            cmd = cmd.split()
        if not isinstance(cmd, list) or not cmd or not all(isinstance(c, str) for c in cmd):
            raise ConfigError(f"{where}.command: must be a non-empty list of strings")
        deps = svc.get("depends_on", [])
        if isinstance(deps, dict):
            deps = list(deps)
        profiles = svc.get("profiles", [])
        if not isinstance(profiles, list) or not all(isinstance(p, str) for p in profiles):
            raise ConfigError(f"{where}.profiles: must be a list of names")
        launch = svc.get("x-lab-launch", True)
        if not isinstance(launch, bool):
            raise ConfigError(f"{where}.x-lab-launch: true or false")
        out[name] = ServiceSpec(name, tuple(cmd), _environment(svc.get("environment"), f"{where}.environment"),
                                tuple(deps), tuple(profiles), launch)
    return out


def local_command(spec: ServiceSpec) -> list[str]:
    """The command to exec locally: ``python`` becomes this interpreter."""
    cmd = list(spec.command)
    if cmd[0] in ("python", "python3"):
        cmd[0] = sys.executable
    return cmd
