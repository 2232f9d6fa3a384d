"""Fault specification: which faults apply to which key expressions.

Given as YAML (a scenario's ``faults:`` block, a file, or the ``LAB_FAULTS`` environment variable
holding a path or the YAML text itself)::

    seed: 7
    rules:
      - key: lab/*/poses            # any Zenoh key expression; the fault applies where it intersects
        loss: 10%                   # Bernoulli (netem: loss random 10%)
        gemodel: [1%, 20%, 100%, 0%]   # netem: loss gemodel p r 1-h 1-k (or a map p/r/1-h/1-k)
        delay_ms: 50
        jitter_ms: 20
        distribution: uniform       # or normal
        reorder: 5%                 # needs delay_ms
        duplicate: 1%
        corrupt: 0.1%               # one bit flipped per packet with this probability
        ber: 1e-3                   # independent bit error rate
        window_s: [20, 21]          # active only in this lab-time window [start, end) (default: always)
        receiver: robot_agent.*     # only for these receivers (fnmatch on "<service>.<instance>"; default all)
      - key: lab/*/link/rs232/*/**   # the serial links use the same spec (see keys.serial_link)
        ber: 1e-3

Probabilities are fractions in [0, 1] or strings with a percent sign.  Unknown keys and bad values
raise :class:`ConfigError` naming the key.  Every (rule, receiver, key) gets its own generator
seeded from ``seed``, the rule index and stable hashes of the receiver and key, so a run is
reproducible and receivers of a broadcast lose packets independently.
"""

from __future__ import annotations

import fnmatch
import os
import zlib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml
import zenoh

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults.bernoulli import BernoulliLoss
from mechalab.protocol.faults.chain import FaultChain, Stage
from mechalab.protocol.faults.corruption import Corruption
from mechalab.protocol.faults.delay import DelayJitter
from mechalab.protocol.faults.duplication import Duplication
from mechalab.protocol.faults.gilbert_elliott import GilbertElliott

__all__ = ["FaultRule", "FaultSpec", "faults_from_env", "probability"]


def probability(value: Any, what: str) -> float:
    """``0.1``, ``"10%"`` -> 0.1; anything outside [0, 1] is an error naming ``what``."""
    if isinstance(value, bool):
        raise ConfigError(f"{what}: expected a probability, got {value!r}")
    try:
        if isinstance(value, str):
            s = value.strip()
            p = float(s[:-1]) / 100.0 if s.endswith("%") else float(s)
        else:
            p = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{what}: {value!r} is not a probability (use 0.1 or '10%')") from None
    if not 0.0 <= p <= 1.0:
        raise ConfigError(f"{what}: {value!r} outside [0, 1]")
    return p


def _nonneg(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{what}: expected a number, got {value!r}")
    if value < 0:
        raise ConfigError(f"{what}: {value} must be >= 0")
    return float(value)


@dataclass(frozen=True)
class FaultRule:
    key: str
    loss: float = 0.0
    gemodel: tuple[float, float, float, float] | None = None  # p, r, 1-h, 1-k
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    distribution: str = "uniform"
    reorder: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    ber: float = 0.0
    window_s: tuple[float, float] | None = None  # [s lab] active from start to end
    receiver: tuple[str, ...] = ()  # fnmatch patterns of receivers ("robot_agent.*"); empty = every one

    @classmethod
    def from_dict(cls, d: Any, where: str) -> FaultRule:
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: a fault rule must be a mapping, got {type(d).__name__}")
        allowed = {f.name for f in fields(cls)}
        for k in d:
            if k not in allowed:
                raise ConfigError(f"{where}: unknown key {k!r} (allowed: {', '.join(sorted(allowed))})")
        if "key" not in d or not isinstance(d["key"], str):
            raise ConfigError(f"{where}: 'key' (a key expression string) is required")
        try:
            zenoh.KeyExpr.autocanonize(d["key"])
        except Exception as exc:  # zenoh raises ZError for a malformed key expression
            raise ConfigError(f"{where}.key: {d['key']!r} is not a valid key expression ({exc})") from None
        ge = d.get("gemodel")
        ge_t = None
        if ge is not None:
            if isinstance(ge, str):
                ge = ge.split()
            if isinstance(ge, dict):
                unknown = set(ge) - {"p", "r", "1-h", "1-k"}
                if unknown or "p" not in ge:
                    raise ConfigError(f"{where}.gemodel: keys are p, r, 1-h, 1-k (got {sorted(ge)})")
                p = probability(ge["p"], f"{where}.gemodel.p")
                ge = [ge["p"], ge.get("r", 1.0 - p), ge.get("1-h", 1.0), ge.get("1-k", 0.0)]
            if not isinstance(ge, list) or not 1 <= len(ge) <= 4:
                raise ConfigError(f"{where}.gemodel: expected 'p [r [1-h [1-k]]]', got {d['gemodel']!r}")
            vals = [probability(v, f"{where}.gemodel[{i}]") for i, v in enumerate(ge)]
            defaults = [None, 1.0 - vals[0], 1.0, 0.0]  # netem: r defaults to 1-p, 1-h to 100%, 1-k to 0
            full = vals + defaults[len(vals) :]
            ge_t = (full[0], full[1], full[2], full[3])
        dist = d.get("distribution", "uniform")
        if dist not in ("uniform", "normal"):
            raise ConfigError(f"{where}.distribution: {dist!r} must be 'uniform' or 'normal'")
        win = d.get("window_s")
        win_t = None
        if win is not None:
            if not (isinstance(win, list | tuple) and len(win) == 2):
                raise ConfigError(f"{where}.window_s: expected [start, end] in lab seconds, got {win!r}")
            a, b = (_nonneg(v, f"{where}.window_s") for v in win)
            if not a < b:
                raise ConfigError(f"{where}.window_s: start {a} must be before end {b}")
            win_t = (a, b)
        recv = d.get("receiver", ())
        if isinstance(recv, str):
            recv = (recv,)
        if not (isinstance(recv, list | tuple) and all(isinstance(r, str) and r for r in recv)):
            raise ConfigError(f"{where}.receiver: expected a pattern or a list of patterns, got {recv!r}")
        rule = cls(
            key=d["key"],
            window_s=win_t,
            receiver=tuple(recv),
            loss=probability(d.get("loss", 0.0), f"{where}.loss"),
            gemodel=ge_t,
            delay_ms=_nonneg(d.get("delay_ms", 0.0), f"{where}.delay_ms"),
            jitter_ms=_nonneg(d.get("jitter_ms", 0.0), f"{where}.jitter_ms"),
            distribution=dist,
            reorder=probability(d.get("reorder", 0.0), f"{where}.reorder"),
            duplicate=probability(d.get("duplicate", 0.0), f"{where}.duplicate"),
            corrupt=probability(d.get("corrupt", 0.0), f"{where}.corrupt"),
            ber=probability(d.get("ber", 0.0), f"{where}.ber"),
        )
        try:
            rule.stages()
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
        return rule

    def stages(self, clock: Any = None) -> list[Stage]:
        """The rule's fault models in chain order; a window judged on ``clock`` (None: the run's)."""
        out: list[Stage] = []
        if self.loss:
            out.append(BernoulliLoss(self.loss))
        if self.gemodel:
            out.append(GilbertElliott(*self.gemodel))
        if self.corrupt or self.ber:
            out.append(Corruption(self.corrupt, self.ber))
        if self.duplicate:
            out.append(Duplication(self.duplicate))
        if self.delay_ms or self.jitter_ms or self.reorder:
            out.append(DelayJitter(self.delay_ms / 1e3, self.jitter_ms / 1e3, self.distribution, self.reorder))  # type: ignore[arg-type]
        if self.window_s is not None:
            out = [Windowed(st, *self.window_s, clock=clock) for st in out]
        return out


class Windowed:
    """A stage active only in a window of lab time (the run's clock: ``LAB_EPOCH``/``LAB_TIME_SCALE``)."""

    def __init__(self, stage: Stage, start: float, end: float, clock: Any = None) -> None:
        from mechalab.protocol.clock import clock_from_env

        self.stage, self.start, self.end = stage, start, end
        self.name = f"{stage.name}"
        self.clock = clock or clock_from_env()

    def apply(self, items: list[Any], rng: Any, counts: Any) -> list[Any]:
        if self.start <= self.clock.now() < self.end:
            return self.stage.apply(items, rng, counts)
        return items


def _stable(s: str) -> int:
    return zlib.crc32(s.encode())


@dataclass(frozen=True)
class FaultSpec:
    rules: tuple[FaultRule, ...] = ()
    seed: int = 0

    @classmethod
    def from_dict(cls, d: Any, where: str = "faults") -> FaultSpec:
        if d is None:
            return cls()
        if isinstance(d, list):
            d = {"rules": d}
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: expected a mapping with 'rules', got {type(d).__name__}")
        if set(d) == {"faults"}:
            return cls.from_dict(d["faults"], where)
        unknown = set(d) - {"seed", "rules"}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)} (allowed: seed, rules)")
        seed = d.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"{where}.seed: {seed!r} must be a non-negative int")
        rules = d.get("rules", [])
        if not isinstance(rules, list):
            raise ConfigError(f"{where}.rules: expected a list, got {type(rules).__name__}")
        return cls(tuple(FaultRule.from_dict(r, f"{where}.rules[{i}]") for i, r in enumerate(rules)), seed)

    @classmethod
    def from_yaml(cls, text: str, where: str = "faults") -> FaultSpec:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{where}: not valid YAML ({exc})") from None
        return cls.from_dict(data, where)

    def to_dict(self) -> dict[str, Any]:
        rules = []
        for r in self.rules:
            d: dict[str, Any] = {"key": r.key}
            for f in fields(FaultRule):
                v = getattr(r, f.name)
                if f.name != "key" and v != f.default and v is not None and v != ():
                    d[f.name] = list(v) if isinstance(v, tuple) else v
            rules.append(d)
        return {"seed": self.seed, "rules": rules}

    def chain_for(self, key: str, receiver: str, clock: Any = None) -> FaultChain | None:
        """The chain for samples on ``key`` received by ``receiver``; None when no rule applies.
        ``clock`` (``now()`` in lab s) judges the rules' windows: ``lab sim`` passes its own."""
        if not self.rules:
            return None
        ke = zenoh.KeyExpr.autocanonize(key)
        stages: list[Stage] = []
        first = None
        for i, rule in enumerate(self.rules):
            if rule.receiver and not any(fnmatch.fnmatchcase(receiver, pat) for pat in rule.receiver):
                continue
            if zenoh.KeyExpr.autocanonize(rule.key).intersects(ke):
                stages.extend(rule.stages(clock))
                first = i if first is None else first
        if first is None:
            return None
        return FaultChain(stages, seed=[self.seed, first, _stable(receiver), _stable(key)])

    def __bool__(self) -> bool:
        return bool(self.rules)


def faults_from_env(env: dict[str, str] | None = None) -> FaultSpec:
    """``LAB_FAULTS``: a path to a YAML file, or the YAML text itself."""
    env = dict(os.environ) if env is None else env
    raw = env.get("LAB_FAULTS", "").strip()
    if not raw:
        return FaultSpec()
    if "\n" not in raw and (raw.endswith((".yaml", ".yml", ".json")) or Path(raw).is_file()):
        path = Path(raw)
        if not path.is_file():
            raise ConfigError(f"LAB_FAULTS={raw!r}: no such file")
        return FaultSpec.from_yaml(path.read_text(), where=str(path))
    return FaultSpec.from_yaml(raw, where="LAB_FAULTS")
