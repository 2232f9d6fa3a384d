"""Seeded link-fault models, applied per key expression (see :mod:`mechalab.protocol.faults.spec`).

The models are pure: they take a packet (bytes) and return the deliveries it becomes, each a
``(delay_s, bytes)`` pair, using only their own random generator.  The bus applies them on the
receive side of a subscription (every receiver of a broadcast loses packets independently, like
UDP broadcast over WiFi); the serial and radio links apply them to their frames.
"""

from mechalab.protocol.faults.bernoulli import BernoulliLoss
from mechalab.protocol.faults.chain import Delivery, FaultChain
from mechalab.protocol.faults.corruption import Corruption
from mechalab.protocol.faults.delay import DelayJitter
from mechalab.protocol.faults.duplication import Duplication
from mechalab.protocol.faults.gilbert_elliott import GilbertElliott
from mechalab.protocol.faults.spec import FaultRule, FaultSpec, faults_from_env

__all__ = [
    "BernoulliLoss",
    "Corruption",
    "DelayJitter",
    "Delivery",
    "Duplication",
    "FaultChain",
    "FaultRule",
    "FaultSpec",
    "GilbertElliott",
    "faults_from_env",
]
