"""Robot agent process (skeleton: one bus identity per hosted robot, each with a heartbeat)."""

from __future__ import annotations

import argparse
import logging

from protocol.errors import ConfigError
from protocol.keys import parse_id_ranges
from protocol.node import ServiceNode, setup_logging

log = logging.getLogger("mechalab.robot_agent")
CONTROL_HZ = 100.0  # [Hz] high-level loop


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.robot_agent")
    parser.add_argument("--robots", default="1", help="ids hosted by this process, e.g. 1-4,7")
    args = parser.parse_args(argv)
    setup_logging("robots")
    try:
        ids = parse_id_ranges(args.robots)
        agents = [ServiceNode("robot_agent", str(i)) for i in ids]
        host = ServiceNode("robots", args.robots.replace(",", "_"), handle_signals=True)  # last: live means all agents are up
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    log.info("hosting robots %s", ids)
    for _k, _t in host.rate_loop("control", CONTROL_HZ):
        pass
    for a in agents:
        a.close()
    host.close()
    return 0
