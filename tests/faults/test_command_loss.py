"""30 % loss on commands (robots' receive side) and 30 % on acks (console's receive side): acks and
retries get every unicast command through or the console names the robot that did not ack; a
command that arrives again (a retry after a lost ack) is acknowledged, never executed twice."""

from __future__ import annotations

from pathlib import Path

import pytest

from mechalab.protocol.messages import RobotCommand
from mechalab.services.console.commands import SendResult
from mechalab.services.console.demo import Action, LiveContext
from tests.faults.harness import IDS, chaos, heartbeat_after, report

pytestmark = [pytest.mark.live, pytest.mark.timeout(180)]

PER_ROBOT = 15


def test_retries_get_commands_through_lossy_links_without_double_execution(tmp_path: Path) -> None:
    results: dict[int, list[SendResult]] = {r: [] for r in IDS}
    before: dict[str, dict[str, int]] = {}
    after: dict[str, dict[str, int]] = {}

    def burst(ctx: LiveContext) -> None:
        names = [str(r) for r in IDS]
        before.update(heartbeat_after(ctx, "robot_agent", names, ctx.console.clock.now()))
        t0 = ctx.console.clock.now()
        for k in range(PER_ROBOT):
            for r in IDS:
                kp = round(1.0 + 0.01 * k, 3)
                results[r].append(ctx.console.send(lambda cid, kp=kp, r=r: RobotCommand(
                    cmd_id=cid, action="params", targets=[r], gains={"kp": kp}), [r], retries=3, timeout=0.3))
        assert ctx.console.clock.now() > t0
        after.update(heartbeat_after(ctx, "robot_agent", names, ctx.console.clock.now() + 0.05))

    faults = {"seed": 5, "rules": [
        {"key": "lab/*/robot/*/cmd", "receiver": "robot_agent.*", "loss": "30%"},
        {"key": "lab/*/robot/*/ack", "receiver": "demo.*", "loss": "30%"},
    ]}
    run = chaos(tmp_path, faults, duration=12.0, actions=[Action(2.0, "command burst", burst)])
    assert run.result.task is not None and run.result.task.ok, run.output[-2000:]
    figures: dict[str, object] = {}
    for r in IDS:
        sent = results[r]
        assert len(sent) == PER_ROBOT
        acked = [x for x in sent if x.ok]
        unacked = [x for x in sent if not x.ok]
        for x in unacked:  # what did not get through is named
            assert x.missing == [r] and x.attempts == 4, x
        # the robot's own counters over the burst (heartbeats before it and after it)
        c = {k: after[str(r)].get(k, 0) - before[str(r)].get(k, 0) for k in after[str(r)]}
        executed = c["cmd.executed"]
        # every acked command ran; none ran twice: executions <= distinct commands that reached it
        assert len(acked) <= executed <= PER_ROBOT, (r, executed, len(acked))
        assert c["cmd.refused"] == 0
        figures[str(r)] = {"acked": len(acked), "unacked": len(unacked), "executed": executed,
                           "duplicates_answered": c["cmd.duplicates"],
                           "attempts_mean": sum(x.attempts for x in sent) / len(sent),
                           "cmd_lost": c.get("rx.cmd.fault.loss.dropped", 0)}
    # repeats did arrive (lost acks) and were answered, not re-run: 3-9 per robot in runs, so none
    # at one robot is a ~1 % event (timing decides the retries); over the three robots it is ~1e-6
    assert sum(f["duplicates_answered"] for f in figures.values()) > 0, figures  # type: ignore[index]
    total_acked = sum(f["acked"] for f in figures.values())  # type: ignore[index]
    assert total_acked >= 0.8 * PER_ROBOT * len(IDS)  # P(4 attempts fail) = 0.51^4 = 7 %
    report("command_loss_30", figures)
