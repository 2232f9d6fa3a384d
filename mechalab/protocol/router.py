"""The lab's Zenoh router: ``python -m mechalab.protocol.router``.

A Python Zenoh session in router mode, so no separate binary is needed.  It listens on
``LAB_ROUTER_LISTEN`` (default ``tcp/127.0.0.1:7447``; comma-separated for several), connects to
other routers in ``LAB_ROUTER_CONNECT`` (none by default), declares its own liveliness token and
publishes a heartbeat like every service.  With ``LAB_SECURE=1`` it applies
``mechalab/protocol/secure/router.json5`` (or the json5 in ``LAB_ZENOH_CONFIG``): user/password for every
session and the lab's access-control rules, applied here where every client's traffic passes.
"""

from __future__ import annotations

import argparse
import logging
import os
from dataclasses import replace

from mechalab.protocol.bus import ROUTER_CONFIG, BusSettings, _endpoints, _flag
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.node import ServiceNode, setup_logging

log = logging.getLogger("mechalab.router")


def router_settings(env: dict[str, str] | None = None, listen: str | None = None) -> BusSettings:
    env = dict(os.environ) if env is None else env
    base = BusSettings.from_env({k: v for k, v in env.items() if k not in ("LAB_ZENOH_MODE", "LAB_ZENOH_CONNECT",
                                                                             "LAB_ZENOH_LISTEN")})
    listen_eps = _endpoints(listen or env.get("LAB_ROUTER_LISTEN", "tcp/127.0.0.1:7447"), "LAB_ROUTER_LISTEN")
    connect_eps = _endpoints(env.get("LAB_ROUTER_CONNECT", ""), "LAB_ROUTER_CONNECT")
    s = replace(base, mode="router", listen=listen_eps, connect=connect_eps)
    if s.config_file is None and _flag(env.get("LAB_SECURE", "0"), "LAB_SECURE"):
        s = replace(s, config_file=ROUTER_CONFIG)  # usrpwd + access control for everyone
    return s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mechalab.protocol.router", description=__doc__.splitlines()[0])
    parser.add_argument("--listen", help="endpoints, comma-separated (default: $LAB_ROUTER_LISTEN or "
                                         "tcp/127.0.0.1:7447)")
    args = parser.parse_args(argv)
    setup_logging("router")
    try:
        settings = router_settings(listen=args.listen)
        node = ServiceNode("router", "0", settings=settings, handle_signals=True)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    with node:  # closed on every path out
        node.info["listen"] = ",".join(settings.listen)
        log.info("router %s listening on %s", node.session.zid(), ", ".join(settings.listen))
        node.wait()
    log.info("router stopped")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
