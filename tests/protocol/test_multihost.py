"""Multi-host: router and a service in two network namespaces joined by a veth pair.

Data flows through the configured endpoints only: multicast scouting is off, and a publisher
without the router's address in its endpoints reaches nobody.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Iterator

import pytest

from tests.conftest import Procs
from tests.helpers.netns import HostPair, provisioned

pytestmark = [pytest.mark.live, pytest.mark.netns, pytest.mark.kernel_free]


@pytest.fixture
def hosts() -> Iterator[HostPair]:
    with provisioned(HostPair.create) as hp:
        yield hp


def _run_in(procs: Procs, hp: HostPair, ns: str, args: list[str], env: dict[str, str], **kw) -> subprocess.Popen:  # noqa: ANN003
    return procs.start([*hp.exec_prefix(ns), sys.executable, *args], env=env, **kw)


def test_router_and_service_on_two_hosts_exchange_data(procs: Procs, hosts: HostPair) -> None:
    port = 7447
    router_ep = f"tcp/{hosts.addr_a}:{port}"
    _run_in(procs, hosts, hosts.a, ["-m", "mechalab.protocol.router"], {"LAB_ROUTER_LISTEN": router_ep},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    common = {"LAB_FLEET": "mh", "LAB_ZENOH_CONNECT": router_ep, "LAB_RERUN": "off"}
    sub = _run_in(procs, hosts, hosts.a, ["-m", "tests.helpers.bus_peer", "sub", "1k", "100", "40"],
                  {**common, "LAB_ZENOH_LISTEN": f"tcp/{hosts.addr_a}:0"}, stdout=subprocess.PIPE)
    pub = _run_in(procs, hosts, hosts.b, ["-m", "tests.helpers.bus_peer", "pub", "1k", "100", "0.005"],
                  {**common, "LAB_ZENOH_LISTEN": f"tcp/{hosts.addr_b}:0"})
    out, _ = sub.communicate(timeout=60)
    assert pub.wait(timeout=30) == 0
    res = json.loads(out.decode().strip().splitlines()[-1])
    assert res["received"] == 100 and res["intact"] and res["in_order"]


def test_without_the_endpoint_nothing_is_discovered(procs: Procs, hosts: HostPair) -> None:
    router_ep = f"tcp/{hosts.addr_a}:7447"
    _run_in(procs, hosts, hosts.a, ["-m", "mechalab.protocol.router"], {"LAB_ROUTER_LISTEN": router_ep},
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sub = _run_in(procs, hosts, hosts.a, ["-m", "tests.helpers.bus_peer", "sub", "small", "10", "4"],
                  {"LAB_FLEET": "mh", "LAB_ZENOH_CONNECT": router_ep, "LAB_ZENOH_LISTEN": f"tcp/{hosts.addr_a}:0"},
                  stdout=subprocess.PIPE)
    # a publisher on host B that knows only its own loopback: multicast is off, so it never sees the
    # subscriber's token (and gives up), and the subscriber receives nothing
    lonely = _run_in(procs, hosts, hosts.b, ["-m", "tests.helpers.bus_peer", "pub", "small", "10", "0.01"],
                     {"LAB_FLEET": "mh", "LAB_ZENOH_CONNECT": "tcp/127.0.0.1:7447",
                      "LAB_ZENOH_LISTEN": f"tcp/{hosts.addr_b}:0", "BUS_PEER_READY_TIMEOUT": "3"},
                     stderr=subprocess.PIPE)
    _, err = lonely.communicate(timeout=30)
    assert lonely.returncode == 1 and b"never became ready" in err
    out, _ = sub.communicate(timeout=30)
    assert json.loads(out.decode().strip().splitlines()[-1])["received"] == 0
