"""The skeleton every rig service shares (the heli and the pkm): commands, acks, ticks, state.

A rig service runs a simulated rig in ticks of lab time.  Each tick:

1. every queued command (deduplicated by ``cmd_id``) is executed and acknowledged on
   ``rig/<name>/ack``; a command the rig refuses — by its answer or by raising ``ValueError`` —
   is acked with ``ok=False`` and the reason, and the service goes on;
2. the rig steps ``periods × steps_per_tick`` of its own periods (``periods`` > 1 when the loop
   skipped slots: the rig keeps lab time, as a real one does);
3. its state is published on ``rig/<name>/state``, and every ``rerun_every`` ticks logged to Rerun
   — once only while the rig rests, so an idle rig does not fill its recording.

A rig says what it is by overriding :meth:`execute`, :meth:`mode`, :meth:`step`, :meth:`snapshot`,
:meth:`resting` and :meth:`log` (and :meth:`after_step` if it reports events);
:func:`run_rig_service` is the process's ``main``.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, Generic, TypeVar

from mechalab.protocol import keys
from mechalab.protocol.errors import ConfigError
from mechalab.protocol.messages import Ack
from mechalab.protocol.node import ServiceNode, setup_logging
from mechalab.protocol.recording import start_recording

__all__ = ["RigService", "run_rig_service"]

C = TypeVar("C")  # the rig's command message
S = TypeVar("S")  # the rig's state message

REASON_MAX = 200  # characters of a refusal's reason on the wire


class RigService(ABC, Generic[C, S]):
    """One rig on the bus; subclasses bind the rig (see the module docstring)."""

    def __init__(self, node: ServiceNode, name: str, command_type: type[C], state_type: type[S], tick_hz: float,
                 steps_per_tick: int, rerun_every: int, blueprint: str | None = None) -> None:
        self.node = node
        self.name = name
        self.tick_hz = tick_hz
        self.steps_per_tick = steps_per_tick
        self.rerun_every = rerun_every
        fleet = node.fleet
        self.cmds = node.subscriber(keys.rig_cmd(fleet, name), command_type, mode="queue", order="dedupe",
                                    name="cmd")
        self.ack = node.publisher(keys.rig_ack(fleet, name), Ack)
        self.state = node.publisher(keys.rig_state(fleet, name), state_type, express=False)
        self.rec = start_recording(name, blueprint=blueprint, node=node)
        self.executed = 0
        self.ticks = 0
        self.logged_rest = False  # the resting state is in the recording already

    # --- what a rig says ---------------------------------------------------------------------
    @abstractmethod
    def execute(self, c: C) -> tuple[bool, str]:
        """Run one command: (ok, reason).  Raising ``ValueError`` refuses it too."""

    @abstractmethod
    def mode(self) -> str:
        """The rig's mode, as acks report it."""

    @abstractmethod
    def step(self, n: int) -> None:
        """``n`` of the rig's own periods."""

    @abstractmethod
    def snapshot(self) -> S:
        """The state message of now."""

    @abstractmethod
    def resting(self) -> bool:
        """The rig is at rest (its state does not change): logged once, not every sample."""

    @abstractmethod
    def log(self, st: S) -> None:
        """One Rerun sample of the state (``self.rec`` is set)."""

    def after_step(self) -> None:
        """Reports after the rig stepped (events); nothing by default."""

    # --- the skeleton ------------------------------------------------------------------------
    def tick(self, periods: int = 1) -> S:
        """Commands, then ``periods`` ticks of the rig, then its state (the module docstring)."""
        for env in self.cmds.drain():
            try:
                ok, why = self.execute(env.body)
            except ValueError as exc:
                ok, why = False, str(exc)
            self.executed += 1
            self.ack.put(Ack(cmd_id=env.body.cmd_id, ok=ok, state=self.mode(), reason=why[:REASON_MAX]))
        self.step(periods * self.steps_per_tick)
        self.after_step()
        st = self.snapshot()
        self.state.put(st)
        self.ticks += 1
        resting = self.resting()
        if self.rec is not None and self.ticks % self.rerun_every == 0 and not (resting and self.logged_rest):
            self.log(st)
            self.logged_rest = resting
        return st

    def run(self) -> None:
        """Ticks on lab time: a late tick steps the rig through every slot it owes (up to 0.2 s
        at once; a stall past 2 s is written off and reported)."""
        self.node.run_on_lab_time("tick", self.tick_hz, self.tick)


def run_rig_service(name: str, make: Callable[[ServiceNode], RigService[Any, Any]], up_line: str,
                    log: logging.Logger) -> int:
    """A rig service's ``main``: its node (exit 2 on a bad configuration), the service, the
    readiness line, then ticks until stopped; the node is closed on every path out."""
    setup_logging(name)
    try:
        node = ServiceNode(name, handle_signals=True, announce=False)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    with node:
        svc = make(node)
        # the line first, then live: a supervisor that sees it live and kills it finds the line in its log
        log.info("%s", up_line)
        node.announce()
        svc.run()
    return 0
