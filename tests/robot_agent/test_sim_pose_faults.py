"""``lab sim`` applies a scenario's ``faults:`` to the pose frames each robot receives, with the
live bus's fault chains: loss at its rate, the same for a seed, windows on the run's lab time,
bit errors refused as the decoder would, and nothing done by rules on other keys."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from mechalab.protocol.scenario import parse_scenario
from mechalab.services.console.sim import run_scenario

BASE: dict[str, Any] = {
    "name": "pf", "duration": 8.0, "seed": 0, "camera": "ideal", "plant": "kinematic",
    "robots": [{"id": 1, "pose": [-0.5, 0.0, 0.0], "controller": "vfo"},
               {"id": 2, "pose": [0.5, 0.3, 0.0], "controller": "vfo"}],
    "reference": {"kind": "circle", "center": [0.0, 0.0], "radius": 0.6, "period": 20.0,
                  "offsets": {1: [0.0, 0.0], 2: [0.0, 0.45]}},
}


def _run(rules: list[dict[str, Any]], seed: int = 3) -> Any:
    return run_scenario(parse_scenario({**BASE, "faults": {"seed": seed, "rules": rules}}))


def test_bernoulli_loss_drops_its_share_of_each_robots_frames_the_same_for_a_seed() -> None:
    r = _run([{"key": "lab/*/poses", "loss": 0.3}])
    pf = r.metrics["pose_faults"]
    frames = 8.0 * 25 * 2  # 8 s at 25 Hz, each of two robots its own copy
    assert pf["packets"] == frames
    sigma = math.sqrt(0.3 * 0.7 / frames)
    assert abs(pf["loss.dropped"] / frames - 0.3) < 4 * sigma, pf  # 4 sigma: fails once in ~16000 seeds
    again = _run([{"key": "lab/*/poses", "loss": 0.3}])
    assert again.metrics["pose_faults"] == pf
    assert again.metrics["robots"] == r.metrics["robots"]  # the same run, bit for bit
    other = _run([{"key": "lab/*/poses", "loss": 0.3}], seed=4)
    assert other.metrics["pose_faults"]["loss.dropped"] != pf["loss.dropped"]


def test_a_blackout_window_stops_the_robots_then_they_run_again() -> None:
    """100 % loss in [3, 4) s of lab time: the robots go STALE within the stale limit (180 ms) of
    the window's start (less the 8 ms the last frame was in flight) and run again after it."""
    r = _run([{"key": "lab/*/poses", "loss": 1.0, "window_s": [3.0, 4.0]}])
    t = np.array(r.trace.t)
    states = np.array(r.trace.states)
    stale = t[(states == "STALE").any(axis=1)]
    assert stale.size and 3.0 < stale.min() <= 3.0 + 0.18 + 0.04 and stale.max() < 4.1, (stale.min(), stale.max())
    assert (states[t > 4.2] != "STALE").all() and (states[(t > 4.2) & (t < 5.0)] == "RUN").all()


def test_bit_errors_are_refused_as_the_decoder_would_and_delay_holds_frames_back() -> None:
    r = _run([{"key": "lab/*/poses", "ber": 1e-3}])
    pf = r.metrics["pose_faults"]
    # a frame of two poses is 221 bytes: P(no flip) = (1 - 1e-3)^(8 * 221) = 0.17
    assert 0.75 < pf["crc_rejected"] / pf["packets"] < 0.9, pf
    d = _run([{"key": "lab/*/poses", "delay_ms": 50, "jitter_ms": 20}])
    assert d.metrics["pose_faults"]["delay.delayed"] == d.metrics["pose_faults"]["packets"]
    assert d.metrics["robots"] != _run([]).metrics["robots"]  # the frames came later


@pytest.mark.parametrize("rule", [{"key": "lab/*/robot/*/cmd", "loss": 0.5},
                                  {"key": "lab/*/poses", "loss": 0.5, "receiver": "console.*"}])
def test_rules_on_other_keys_or_receivers_do_nothing_offline(rule: dict[str, Any]) -> None:
    r = _run([rule])
    assert "pose_faults" not in r.metrics
    assert r.metrics["robots"] == run_scenario(parse_scenario(BASE)).metrics["robots"]
