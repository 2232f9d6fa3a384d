"""Reference-signal parameters: the shared contract of ``lab task`` / ``lab params reference``,
scenarios and the robot agent (which evaluates them, see ``mechalab/services/robot_agent/references.py``).

On the wire a reference is ``kind`` + flat float ``params``; scenarios may write the 2-vectors
``center`` / ``start`` instead of ``cx, cy`` / ``x0, y0``.
"""

from __future__ import annotations

import math
from typing import Any

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.gains import GainSpec

__all__ = ["REFERENCE_PARAMS", "flatten_reference_params", "validate_reference_params"]

_POS = (-50.0, 50.0)
REFERENCE_PARAMS: dict[str, dict[str, GainSpec]] = {
    "setpoint": {},
    "circle": {
        "cx": GainSpec(*_POS, 0.0, "m", "centre x"),
        "cy": GainSpec(*_POS, 0.0, "m", "centre y"),
        "radius": GainSpec(0.05, 20.0, 1.0, "m", "radius"),
        "period": GainSpec(1.0, 3600.0, 30.0, "s", "time for one lap"),
        "phase": GainSpec(-2 * math.pi, 2 * math.pi, 0.0, "rad", "angle at s = 0"),
        "direction": GainSpec(-1.0, 1.0, 1.0, "-", "+1 counter-clockwise, -1 clockwise"),
    },
    "lemniscate": {
        "cx": GainSpec(*_POS, 0.0, "m", "centre x"),
        "cy": GainSpec(*_POS, 0.0, "m", "centre y"),
        "a": GainSpec(0.05, 20.0, 1.2, "m", "half width along x"),
        "b": GainSpec(0.05, 20.0, 0.6, "m", "half height along y"),
        "period": GainSpec(1.0, 3600.0, 40.0, "s", "time for one figure eight"),
        "phase": GainSpec(-2 * math.pi, 2 * math.pi, 0.0, "rad", "phase at s = 0"),
    },
    "sinusoid": {
        "x0": GainSpec(*_POS, 0.0, "m", "start x"),
        "y0": GainSpec(*_POS, 0.0, "m", "start y"),
        "heading": GainSpec(-2 * math.pi, 2 * math.pi, 0.0, "rad", "direction of travel"),
        "speed": GainSpec(0.0, 1.0, 0.2, "m/s", "speed along the axis"),
        "amplitude": GainSpec(0.0, 10.0, 0.3, "m", "lateral amplitude"),
        "period": GainSpec(1.0, 3600.0, 20.0, "s", "period of the lateral oscillation"),
    },
    "line": {
        "x0": GainSpec(*_POS, 0.0, "m", "start x"),
        "y0": GainSpec(*_POS, 0.0, "m", "start y"),
        "heading": GainSpec(-2 * math.pi, 2 * math.pi, 0.0, "rad", "direction of travel"),
        "speed": GainSpec(0.0, 1.0, 0.2, "m/s", "speed"),
    },
}

_VECTORS = {"center": ("cx", "cy"), "start": ("x0", "y0")}


def flatten_reference_params(kind: str, raw: dict[str, Any], what: str = "reference") -> dict[str, Any]:
    """``center: [x, y]`` -> ``cx, cy``; ``start: [x, y]`` -> ``x0, y0``."""
    out = {}
    for k, v in raw.items():
        if k in _VECTORS:
            names = _VECTORS[k]
            if not (isinstance(v, list | tuple) and len(v) == 2):
                raise ConfigError(f"{what}.{k}: expected [x, y], got {v!r}")
            out[names[0]], out[names[1]] = v
        else:
            out[k] = v
    return out


def validate_reference_params(kind: str, params: dict[str, Any], what: str = "reference") -> dict[str, float]:
    """Checked params of ``kind``, defaults filled in."""
    if kind not in REFERENCE_PARAMS:
        raise ConfigError(f"{what}.kind: {kind!r} unknown; one of {', '.join(REFERENCE_PARAMS)}")
    table = REFERENCE_PARAMS[kind]
    out = {k: spec.default for k, spec in table.items()}
    for k, v in flatten_reference_params(kind, params, what).items():
        if k not in table:
            raise ConfigError(f"{what}: {kind} has no parameter {k!r} (it has: {', '.join(table) or 'none'})")
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ConfigError(f"{what}.{k}: {v!r} is not a number")
        spec = table[k]
        if not spec.lo <= float(v) <= spec.hi:
            raise ConfigError(f"{what}.{k}: {v} outside [{spec.lo:g}, {spec.hi:g}] {spec.unit}")
        out[k] = float(v)
    if kind == "circle" and out["direction"] not in (-1.0, 1.0):
        raise ConfigError(f"{what}.direction: must be +1 or -1, got {out['direction']}")
    return out
