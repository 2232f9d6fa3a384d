"""Service process of the Robotenis parallel robot rig: bus wiring only (skeleton: heartbeat and its nominal loop)."""

from __future__ import annotations

import logging

from protocol.errors import ConfigError
from protocol.node import ServiceNode, setup_logging

log = logging.getLogger("mechalab.pkm")
RATE_HZ = 2000.0  # [Hz] nominal loop rate


def main(argv: list[str] | None = None) -> int:
    setup_logging("pkm")
    try:
        node = ServiceNode("pkm", handle_signals=True)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    log.info("pkm up")
    for _k, _t in node.rate_loop("main", RATE_HZ):
        pass
    node.close()
    return 0
