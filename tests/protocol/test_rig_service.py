"""The rig-service skeleton (``mechalab/protocol/rig_service.py``) on a stand-in node: what a tick does
with commands, periods, state and the recording, without a bus."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest

from mechalab.protocol.messages import Ack
from mechalab.protocol.rig_service import RigService


@dataclass
class Env:
    body: Any


class Queue:
    def __init__(self) -> None:
        self.items: list[Env] = []

    def drain(self) -> list[Env]:
        out, self.items = self.items, []
        return out


class Sent:
    def __init__(self) -> None:
        self.items: list[Any] = []

    def put(self, m: Any) -> None:
        self.items.append(m)


class FakeNode:
    fleet = "test"

    def __init__(self) -> None:
        self.queue = Queue()
        self.sent: dict[str, Sent] = {}

    def subscriber(self, key: str, *_: Any, **__: Any) -> Queue:
        return self.queue

    def publisher(self, key: str, *_: Any, **__: Any) -> Sent:
        return self.sent.setdefault(key.rsplit("/", 1)[-1], Sent())


@dataclass
class Cmd:
    cmd_id: int
    action: str


class Toy(RigService[Cmd, dict]):
    """A rig that counts its periods; 'bad' raises, 'no' refuses, 'rest' brings it to rest."""

    def __init__(self, node: Any) -> None:
        super().__init__(node, "toy", Cmd, dict, tick_hz=50.0, steps_per_tick=20, rerun_every=2)
        self.periods = 0
        self.at_rest = False
        self.logged: list[dict] = []

    def execute(self, c: Cmd) -> tuple[bool, str]:
        if c.action == "bad":
            raise ValueError("x" * 500)
        if c.action == "rest":
            self.at_rest = True
        return (False, "refused") if c.action == "no" else (True, "")

    def mode(self) -> str:
        return "resting" if self.at_rest else "running"

    def step(self, n: int) -> None:
        self.periods += n

    def snapshot(self) -> dict:
        return {"periods": self.periods}

    def resting(self) -> bool:
        return self.at_rest

    def log(self, st: dict) -> None:
        self.logged.append(st)


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> Toy:
    monkeypatch.setenv("LAB_RERUN", "off")
    t = Toy(FakeNode())
    t.rec = object()  # a recording, so that the cadence is exercised (log() is the toy's)
    return t


def test_every_command_is_acked_in_order_and_a_raising_one_is_refused_not_fatal(toy: Toy) -> None:
    toy.node.queue.items = [Env(Cmd(1, "go")), Env(Cmd(2, "bad")), Env(Cmd(3, "no")), Env(Cmd(4, "go"))]
    toy.tick()
    acks: list[Ack] = toy.node.sent["ack"].items
    assert [(a.cmd_id, a.ok) for a in acks] == [(1, True), (2, False), (3, False), (4, True)]
    assert len(acks[1].reason) == 200 and acks[2].reason == "refused"
    assert toy.executed == 4


def test_a_late_tick_steps_every_period_it_owes_and_publishes_one_state(toy: Toy) -> None:
    toy.tick()
    toy.tick(periods=3)
    assert toy.periods == 4 * 20
    assert [s["periods"] for s in toy.node.sent["state"].items] == [20, 80]


def test_the_recording_gets_every_nth_state_and_a_resting_rig_once(toy: Toy) -> None:
    for _ in range(4):
        toy.tick()
    assert [s["periods"] for s in toy.logged] == [40, 80]
    toy.node.queue.items = [Env(Cmd(5, "rest"))]
    for _ in range(6):
        toy.tick()
    assert [s["periods"] for s in toy.logged] == [40, 80, 120]  # the rest logged once, not at 160, 200
