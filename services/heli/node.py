"""Service process of the 3-DOF helicopter rig.

Runs :class:`services.heli.rig.HeliRig` — the rig's 1 kHz controller and plant — in ticks of 20
periods at 50 Hz of lab time, so the simulated loop keeps 1 kHz exactly whatever Python's
scheduling does; publishes ``HeliState`` every tick and acknowledges every ``HeliCommand``
(reference, start, stop, adapt, gust, reset) on ``rig/heli/ack``.  Logs to Rerun: angles against
the model outputs, errors, voltages and the parameter estimates.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from protocol import keys
from protocol.errors import ConfigError
from protocol.messages import Ack, HeliCommand, HeliState
from protocol.node import ServiceNode, setup_logging
from protocol.recording import start_recording
from services.heli.limits import check_reference
from services.heli.model import DT, HeliPlant
from services.heli.rig import HeliRig

log = logging.getLogger("mechalab.heli")
TICK_HZ = 50.0  # [Hz] service ticks; each steps the rig 1/(TICK_HZ·DT) = 20 control periods
RATE_HZ = 1.0 / DT


def rerun_blueprint() -> Any:
    import rerun.blueprint as rrb

    return rrb.Blueprint(rrb.Vertical(
        rrb.TimeSeriesView(origin="/heli/angles", name="angles vs model"),
        rrb.TimeSeriesView(origin="/heli/error", name="errors e1, e2"),
        rrb.TimeSeriesView(origin="/heli/voltage", name="motor voltages"),
        rrb.TimeSeriesView(origin="/heli/params", name="parameter estimates"),
    ))


RERUN_EVERY = 5  # ticks per Rerun sample (10 Hz, as the robots'): Rerun's cost is the camera's on 2 cores


class HeliService:
    def __init__(self, node: ServiceNode, rig: HeliRig | None = None) -> None:
        self.node = node
        self.rig = rig or HeliRig(HeliPlant())
        if rig is None:  # the rig rests on its stops, motors off, until an experiment asks for it
            self.rig.running = False
        fleet = node.fleet
        self.cmds = node.subscriber(keys.rig_cmd(fleet, "heli"), HeliCommand, mode="queue", order="dedupe",
                                    name="cmd")
        self.ack = node.publisher(keys.rig_ack(fleet, "heli"), Ack)
        self.state = node.publisher(keys.rig_state(fleet, "heli"), HeliState, express=False)
        self.rec = start_recording("heli", blueprint=rerun_blueprint())
        self.executed = 0
        self.ticks = 0
        self.logged_rest = False  # the resting state is in the recording already
        node.add_stats_hook(lambda: {"cmd.executed": self.executed, "ctrl.singular": self.rig.ctrl.singular})

    def command(self, c: HeliCommand) -> tuple[bool, str]:
        rig = self.rig
        if c.action == "reference":
            assert c.reference is not None
            why = check_reference(c.reference)
            if why is not None:
                return False, why  # refused: the rig keeps its reference
            rig.start()  # a reference is an experiment: motors on
            rig.set_reference(c.reference)
        elif c.action == "start":
            rig.start()
        elif c.action == "stop":
            rig.running = False
        elif c.action == "adapt":
            assert c.adapt is not None
            rig.set_adapt(c.adapt)
        elif c.action == "gust":
            rig.plant.gust = float(c.gust or 0.0)
        elif c.action == "reset":
            p_guess = rig.ctrl.p.copy()
            self.rig = HeliRig(HeliPlant(), p_guess=p_guess, adapt=rig.adapt)
            self.rig.running = False
        return True, ""

    def tick(self, periods: int = 1) -> HeliState:
        """Commands, then ``periods`` ticks of the rig (more than one when the loop skipped slots:
        the rig keeps lab time, as a real one does), then its state."""
        for env in self.cmds.drain():
            ok, why = self.command(env.body)
            self.executed += 1
            self.ack.put(Ack(cmd_id=env.body.cmd_id, ok=ok, state=self._mode(), reason=why))
        rig = self.rig
        rig.step(periods * round(1.0 / (TICK_HZ * rig.dt)))
        enc = rig.plant.encoders()
        st = HeliState(t=rig.plant.t, mode=self._mode(), adapt=rig.adapt, angles=[float(a) for a in enc],
                       rates=[float(r) for r in rig.rates.dq], voltages=[float(v) for v in rig.volts],
                       reference=[float(y) for y in rig.model.output], error=[float(e) for e in rig.errors],
                       params=[float(p) for p in rig.ctrl.p])
        self.state.put(st)
        self.ticks += 1
        resting = rig._resting()
        if self.rec is not None and self.ticks % RERUN_EVERY == 0 and not (resting and self.logged_rest):
            self._log(st)
            self.logged_rest = resting
        return st

    def _mode(self) -> str:
        return "running" if self.rig.running else "stopped"

    def _log(self, st: HeliState) -> None:
        import rerun as rr

        from protocol.rerun_log import TIMELINE

        rec = self.rec
        rec.set_time(TIMELINE, duration=st.t)
        for i, name in enumerate(("elevation", "pitch", "travel")):
            rec.log(f"heli/angles/{name}", rr.Scalars(st.angles[i]))
        rec.log("heli/angles/model_elevation", rr.Scalars(st.reference[0]))
        rec.log("heli/angles/model_travel", rr.Scalars(st.reference[1]))
        rec.log("heli/error", rr.Scalars(np.asarray(st.error)))
        rec.log("heli/voltage", rr.Scalars(np.asarray(st.voltages)))
        rec.log("heli/params", rr.Scalars(np.asarray(st.params)))

    def run(self) -> None:
        """Ticks on lab time: a late tick steps the rig through every slot it owes (up to 0.2 s
        at once; a stall past 2 s is written off and reported)."""
        self.node.run_on_lab_time("tick", TICK_HZ, self.tick)


def main(argv: list[str] | None = None) -> int:
    setup_logging("heli")
    try:
        node = ServiceNode("heli", handle_signals=True, announce=False)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    with node:  # closed on every path out, an exception's too
        svc = HeliService(node)
        # the line first, then live: a supervisor that sees it live and kills it finds the line in its log
        log.info("heli up: 1 kHz rig loop in %d-period ticks at %.0f Hz", round(1 / (TICK_HZ * DT)), TICK_HZ)
        node.announce()
        svc.run()
    return 0
