"""The console's one command/ack/retry loop, offline: a fake link that loses what it is told to,
acks of other commands and repeats mixed in. (The live paths — robots, rigs, recorder — are the
live tests' and ``tests/faults/test_command_loss.py``'s.)"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from mechalab.protocol.codec import Envelope
from mechalab.protocol.messages import Ack
from mechalab.services.console.commands import AckCollector, send_until_acked


@dataclass
class FakeLink:
    """Responders that ack every send they hear, but each one's first ``lose[r]`` sends are lost;
    ``noise`` acks (another command's, and repeats) arrive before every real one."""

    lose: dict[int, int]
    cmd_id: int = 7
    queue: deque[Envelope[Ack]] = field(default_factory=deque)
    heard: list[list[int]] = field(default_factory=list)

    def send(self, robots: list[int]) -> None:
        self.heard.append(list(robots))
        for r in robots:
            if self.lose.get(r, 0) > 0:
                self.lose[r] -= 1
                continue
            # another command's ack first
            self.queue.append(self._env(Ack(cmd_id=self.cmd_id + 1, robot=r, ok=True, state="IDLE")))
            self.queue.append(self._env(Ack(cmd_id=self.cmd_id, robot=r, ok=True, state="IDLE")))
            self.queue.append(self._env(Ack(cmd_id=self.cmd_id, robot=r, ok=True, state="IDLE")))  # a repeat

    def _env(self, a: Ack) -> Envelope[Ack]:
        return Envelope(tag="ack", version=1, sender="robot", incarnation=1, seq=len(self.queue),
                        stamp=float(len(self.queue)), body=a)

    def get(self, timeout: float) -> Envelope[Ack] | None:  # the Subscriber's queue interface
        return self.queue.popleft() if self.queue else None


def test_silent_responders_get_the_command_again_and_only_they() -> None:
    link = FakeLink(lose={2: 1, 3: 2})
    acks = AckCollector(link, link.cmd_id, [1, 2, 3], lambda a: a.robot)  # type: ignore[arg-type]
    sends = send_until_acked(link.send, acks, timeout=0.5, retries=3)
    assert link.heard == [[1, 2, 3], [2, 3], [3]]
    assert sends == 3 and acks.missing == [] and sorted(acks.got) == [1, 2, 3]
    assert all(a.cmd_id == link.cmd_id for a in acks.got.values())


def test_retries_run_out_and_the_silent_one_is_missing() -> None:
    link = FakeLink(lose={2: 10})
    seen: list[int] = []
    acks = AckCollector(link, link.cmd_id, [1, 2], lambda a: a.robot,  # type: ignore[arg-type]
                        on_ack=lambda r, env: seen.append(r))
    sends = send_until_acked(link.send, acks, timeout=0.5, retries=2)
    assert sends == 3 and link.heard == [[1, 2], [2], [2]]
    assert acks.missing == [2] and seen == [1]  # each responder reported once, repeats skipped


def test_nothing_expected_is_sent_once_and_done() -> None:
    link = FakeLink(lose={})
    acks = AckCollector(link, link.cmd_id, [], lambda a: a.robot)  # type: ignore[arg-type]
    assert send_until_acked(link.send, acks, timeout=0.5, retries=3) == 1 and link.heard == [[]]


def test_a_broadcast_roster_grows_by_the_responders_that_ack_it() -> None:
    """A liveliness answer can list fewer robots than are live; with ``grow`` a robot that acks
    the broadcast joins the roster (its ack counted, nobody else's command mistaken for it)."""
    link = FakeLink(lose={})
    strict = AckCollector(link, link.cmd_id, [1], lambda a: a.robot)  # type: ignore[arg-type]
    link.send([1, 2])
    strict.collect(until=float("inf"))
    assert sorted(strict.got) == [1] and strict.expected == [1]
    link = FakeLink(lose={})
    grown = AckCollector(link, link.cmd_id, [1], lambda a: a.robot, grow=True)  # type: ignore[arg-type]
    link.send([1, 2, 3])
    grown.collect(until=float("inf"))
    assert sorted(grown.got) == [1, 2, 3] and sorted(grown.expected) == [1, 2, 3] and not grown.missing
