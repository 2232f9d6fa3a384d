"""Two network namespaces joined by a veth pair: test hosts on one machine (root only)."""

from __future__ import annotations

import os
import random
import shutil
import subprocess
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Protocol, TypeVar


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def netns_unavailable() -> str | None:
    """A reason to skip, or None when namespaces can be made here."""
    if shutil.which("ip") is None:
        return "iproute2 'ip' not installed"
    if os.geteuid() != 0:
        return "network namespaces need root"
    name = f"mlprobe{os.getpid()}"
    try:
        _ip("netns", "add", name)
    except subprocess.CalledProcessError as exc:
        return f"ip netns add not permitted here: {exc.stderr.strip()}"
    _ip("netns", "del", name)
    return None


def _fresh() -> tuple[str, str]:
    """A name tag and a /24 (``10.x.y``) unlikely to collide with another test's."""
    tag = f"{os.getpid() % 10000}{random.randrange(100):02d}"
    return tag, f"10.{random.randrange(64, 250)}.{random.randrange(1, 250)}"


class _Topology(Protocol):
    def destroy(self) -> None: ...


T = TypeVar("T", bound=_Topology)


@contextmanager
def provisioned(create: Callable[[], T]) -> Iterator[T]:
    """The topology ``create()`` makes, for one test (skipped where namespaces can't be made),
    destroyed afterwards whatever happens."""
    import pytest

    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    topo = create()
    try:
        yield topo
    finally:
        topo.destroy()


@dataclass
class HostPair:
    """Namespaces ``a`` and ``b`` with addresses ``addr_a``/``addr_b`` on one /24, link up."""

    a: str
    b: str
    veth_a: str
    veth_b: str
    addr_a: str
    addr_b: str

    @classmethod
    def create(cls) -> HostPair:
        tag, net = _fresh()
        hp = cls(f"mlA{tag}", f"mlB{tag}", f"vA{tag}", f"vB{tag}", f"{net}.1", f"{net}.2")
        _ip("netns", "add", hp.a)
        _ip("netns", "add", hp.b)
        try:
            _ip("link", "add", hp.veth_a, "type", "veth", "peer", "name", hp.veth_b)
            _ip("link", "set", hp.veth_a, "netns", hp.a)
            _ip("link", "set", hp.veth_b, "netns", hp.b)
            for ns, dev, addr in ((hp.a, hp.veth_a, hp.addr_a), (hp.b, hp.veth_b, hp.addr_b)):
                _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
                _ip("-n", ns, "link", "set", dev, "up")
                _ip("-n", ns, "link", "set", "lo", "up")
        except subprocess.CalledProcessError:
            hp.destroy()
            raise
        return hp

    def exec_prefix(self, ns: str) -> list[str]:
        return ["ip", "netns", "exec", ns]

    def set_link(self, up: bool) -> None:
        """Cut or restore the wire (the kernel here has no netem; link down works)."""
        _ip("-n", self.a, "link", "set", self.veth_a, "up" if up else "down")

    def destroy(self) -> None:
        for ns in (self.a, self.b):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@dataclass
class Island:
    """One namespace ``ns`` joined to the root namespace by a veth pair: ``addr_root`` on the root
    side (``veth_root``), ``addr_ns`` inside.  A process in the root namespace (the router) listens
    on ``addr_root``; one in ``ns`` (a robot agent) connects to it; :meth:`set_link` cuts the wire."""

    ns: str
    veth_root: str
    veth_ns: str
    addr_root: str
    addr_ns: str

    @classmethod
    def create(cls) -> Island:
        tag, net = _fresh()
        isl = cls(f"mlI{tag}", f"vR{tag}", f"vI{tag}", f"{net}.1", f"{net}.2")
        _ip("netns", "add", isl.ns)
        try:
            _ip("link", "add", isl.veth_root, "type", "veth", "peer", "name", isl.veth_ns)
            _ip("link", "set", isl.veth_ns, "netns", isl.ns)
            _ip("addr", "add", f"{isl.addr_root}/24", "dev", isl.veth_root)
            _ip("link", "set", isl.veth_root, "up")
            _ip("-n", isl.ns, "addr", "add", f"{isl.addr_ns}/24", "dev", isl.veth_ns)
            _ip("-n", isl.ns, "link", "set", isl.veth_ns, "up")
            _ip("-n", isl.ns, "link", "set", "lo", "up")
        except subprocess.CalledProcessError:
            isl.destroy()
            raise
        return isl

    def exec_prefix(self) -> list[str]:
        return ["ip", "netns", "exec", self.ns]

    def set_link(self, up: bool) -> None:
        _ip("link", "set", self.veth_root, "up" if up else "down")

    def destroy(self) -> None:
        subprocess.run(["ip", "link", "del", self.veth_root], capture_output=True)
        subprocess.run(["ip", "netns", "del", self.ns], capture_output=True)
