"""Fault models: their measured rates and burst lengths match their parameters.

Tolerances are 5 standard errors of the estimate for the sample size used, so a correct model
fails with probability < 1e-6 and a model off by a few percent fails for sure.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mechalab.protocol.errors import ConfigError
from mechalab.protocol.faults import (
    BernoulliLoss,
    Corruption,
    DelayJitter,
    Duplication,
    FaultChain,
    FaultSpec,
    GilbertElliott,
    faults_from_env,
)

N = 200_000


def _loss_pattern(chain: FaultChain, n: int) -> np.ndarray:
    return np.array([not chain.process(b"x") for _ in range(n)])


def _bursts(lost: np.ndarray) -> np.ndarray:
    """Lengths of runs of consecutive losses."""
    padded = np.concatenate([[False], lost, [False]]).astype(np.int8)
    d = np.diff(padded)
    return np.flatnonzero(d == -1) - np.flatnonzero(d == 1)


@pytest.mark.parametrize("p", [0.1, 0.3])
def test_bernoulli_rate(p: float) -> None:
    chain = FaultChain([BernoulliLoss(p)], seed=1)
    lost = _loss_pattern(chain, N)
    se = math.sqrt(p * (1 - p) / N)
    assert abs(lost.mean() - p) < 5 * se
    assert chain.counts["loss.dropped"] == lost.sum()
    # independence: the loss after a loss is as likely as any loss
    after = lost[1:][lost[:-1]]
    assert abs(after.mean() - p) < 5 * math.sqrt(p * (1 - p) / after.size)


def test_gilbert_elliott_netem_defaults_rate_and_bursts() -> None:
    """gemodel p=2% r=20% (1-h=100%, 1-k=0%): loss rate p/(p+r), mean burst 1/r = 5 frames."""
    ge = GilbertElliott(p=0.02, r=0.2)
    chain = FaultChain([ge], seed=2)
    lost = _loss_pattern(chain, N)
    bursts = _bursts(lost)
    assert ge.loss_rate == pytest.approx(0.02 / 0.22)
    # a Markov chain's samples are correlated: standard error from the number of bursts
    assert abs(lost.mean() - ge.loss_rate) < 5 * ge.loss_rate / math.sqrt(bursts.size)
    sd_burst = math.sqrt(1 - ge.r) / ge.r  # geometric distribution
    assert abs(bursts.mean() - ge.mean_burst) < 5 * sd_burst / math.sqrt(bursts.size)
    # burst lengths are geometric: P(L = 1) = r
    assert abs((bursts == 1).mean() - ge.r) < 5 * math.sqrt(ge.r * (1 - ge.r) / bursts.size)


def test_gilbert_elliott_general_loss_rate() -> None:
    ge = GilbertElliott(p=0.05, r=0.3, one_minus_h=0.7, one_minus_k=0.02)
    lost = _loss_pattern(FaultChain([ge], seed=3), N)
    pi_b = 0.05 / 0.35
    expected = pi_b * 0.7 + (1 - pi_b) * 0.02
    assert ge.loss_rate == pytest.approx(expected)
    assert abs(lost.mean() - expected) < 0.01


def test_delay_uniform_jitter_mean_and_range() -> None:
    stage = DelayJitter(delay=0.05, jitter=0.02)
    chain = FaultChain([stage], seed=4)
    delays = np.array([chain.process(b"x")[0].delay for _ in range(50_000)])
    assert delays.min() >= 0.03 - 1e-12 and delays.max() <= 0.07 + 1e-12
    assert abs(delays.mean() - 0.05) < 5 * (0.04 / math.sqrt(12)) / math.sqrt(delays.size)
    assert abs(delays.std() - 0.04 / math.sqrt(12)) < 5e-4


def test_delay_normal_jitter_never_negative() -> None:
    chain = FaultChain([DelayJitter(delay=0.01, jitter=0.02, distribution="normal")], seed=5)
    delays = np.array([chain.process(b"x")[0].delay for _ in range(20_000)])
    assert delays.min() >= 0.0
    assert (delays == 0.0).mean() == pytest.approx(0.3085, abs=0.02)  # P(N(0.01, 0.02) < 0)


def test_reorder_fraction_and_effect() -> None:
    """netem reorder: a fraction p goes at once and overtakes packets held back by the delay."""
    p = 0.25
    chain = FaultChain([DelayJitter(delay=0.05, reorder=p)], seed=6)
    spacing = 0.01  # [s] packets sent every 10 ms, delayed 50 ms
    arrivals = []
    for i in range(20_000):
        d = chain.process(i.to_bytes(4, "big"))[0]
        arrivals.append((i * spacing + d.delay, i))
    order = [i for _, i in sorted(arrivals)]
    overtaking = chain.counts["delay.reordered"] / 20_000
    assert abs(overtaking - p) < 5 * math.sqrt(p * (1 - p) / 20_000)
    inversions = sum(1 for a, b in itertools.pairwise(order) if b < a)
    assert inversions > 0.5 * p * 20_000  # the receiver really sees reordered packets


def test_duplication_rate() -> None:
    chain = FaultChain([Duplication(0.1)], seed=7)
    total = sum(len(chain.process(b"x")) for _ in range(N))
    assert abs((total - N) / N - 0.1) < 5 * math.sqrt(0.09 / N)


def test_bit_error_rate() -> None:
    ber = 1e-3
    chain = FaultChain([Corruption(ber=ber)], seed=8)
    payload = bytes(range(64))
    flipped = 0
    for _ in range(5_000):
        out = chain.process(payload)[0].payload
        flipped += sum(bin(a ^ b).count("1") for a, b in zip(out, payload, strict=True))
    nbits = 5_000 * 64 * 8
    assert flipped == chain.counts["corrupt.bits"]
    assert abs(flipped / nbits - ber) < 5 * math.sqrt(ber / nbits)


def test_packet_corruption_flips_exactly_one_bit() -> None:
    chain = FaultChain([Corruption(packet_p=0.5)], seed=9)
    n1 = 0
    for _ in range(10_000):
        out = chain.process(b"\x00" * 16)[0].payload
        bits = sum(bin(b).count("1") for b in out)
        assert bits in (0, 1)
        n1 += bits
    assert abs(n1 / 10_000 - 0.5) < 5 * 0.5 / 100


def test_chain_is_deterministic_for_a_seed() -> None:
    def run(seed: int) -> list[int]:
        c = FaultChain([BernoulliLoss(0.3), Duplication(0.2), DelayJitter(0.01, 0.01)], seed=seed)
        return [len(c.process(b"ab")) for _ in range(1000)]

    assert run(11) == run(11)
    assert run(11) != run(12)


SPEC = """
seed: 7
rules:
  - key: lab/*/poses
    loss: 10%
    gemodel: [2%, 20%]
    delay_ms: 50
    jitter_ms: 20
    reorder: 5%
  - key: lab/*/robot/*/cmd
    duplicate: 0.01
    corrupt: 0.1%
"""


def test_spec_parses_netem_vocabulary_and_matches_keys() -> None:
    spec = FaultSpec.from_yaml(SPEC)
    assert spec.seed == 7 and len(spec.rules) == 2
    assert spec.rules[0].gemodel == (0.02, 0.2, 1.0, 0.0)
    poses = spec.chain_for("lab/f1/poses", "robot_agent.1")
    assert poses is not None and [s.name for s in poses.stages] == ["loss", "gemodel", "delay"]
    assert spec.chain_for("lab/f1/robot/3/cmd", "robot_agent.3") is not None
    assert spec.chain_for("lab/f1/robot/3/telemetry", "console") is None
    # receivers of a broadcast get independent (but reproducible) loss patterns
    a, b = spec.chain_for("lab/f1/poses", "r.1"), spec.chain_for("lab/f1/poses", "r.2")
    pa = [bool(a.process(b"x")) for _ in range(200)]
    pb = [bool(b.process(b"x")) for _ in range(200)]
    assert pa != pb
    a2 = spec.chain_for("lab/f1/poses", "r.1")
    assert [bool(a2.process(b"x")) for _ in range(200)] == pa
    assert FaultSpec.from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("rules: [{key: lab/x, los: 0.1}]", "unknown key 'los'"),
        ("rules: [{key: lab/x, loss: 1.5}]", "rules[0].loss"),
        ("rules: [{key: lab/x, loss: ten}]", "not a probability"),
        ("rules: [{loss: 0.1}]", "'key'"),
        ("rules: [{key: 'lab//x', loss: 0.1}]", "not a valid key expression"),
        ("rules: [{key: lab/x, reorder: 0.1}]", "reorder needs a delay"),
        ("rules: [{key: lab/x, delay_ms: -1}]", "delay_ms"),
        ("rules: [{key: lab/x, gemodel: {p: 1%, q: 2%}}]", "gemodel"),
        ("rules: [{key: lab/x, distribution: pareto, delay_ms: 1}]", "distribution"),
        ("seed: -1", "seed"),
        ("colour: red", "unknown key"),
        ("rules: {key: x}", "expected a list"),
        ("rules: [", "not valid YAML"),
    ],
)
def test_spec_errors_name_the_key(text: str, needle: str) -> None:
    with pytest.raises(ConfigError) as ei:
        FaultSpec.from_yaml(text)
    assert needle in str(ei.value)


def test_faults_from_env_text_and_file(tmp_path) -> None:  # noqa: ANN001
    assert not faults_from_env({})
    assert len(faults_from_env({"LAB_FAULTS": SPEC}).rules) == 2
    f = tmp_path / "f.yaml"
    f.write_text(SPEC)
    assert len(faults_from_env({"LAB_FAULTS": str(f)}).rules) == 2
    with pytest.raises(ConfigError, match="no such file"):
        faults_from_env({"LAB_FAULTS": str(tmp_path / "missing.yaml")})
