"""Service process of the 3-DOF helicopter rig.

Runs :class:`mechalab.services.heli.rig.HeliRig` — the rig's 1 kHz controller and plant — in ticks of 20
periods at 50 Hz of lab time, so the simulated loop keeps 1 kHz exactly whatever Python's
scheduling does; publishes ``HeliState`` every tick and acknowledges every ``HeliCommand``
(reference, start, stop, adapt, gust, reset) on ``rig/heli/ack``.  Logs to Rerun: angles against
the model outputs, errors, voltages and the parameter estimates.
"""

from __future__ import annotations

import logging

import numpy as np

from mechalab.protocol.messages import HeliCommand, HeliState
from mechalab.protocol.node import ServiceNode
from mechalab.protocol.recording import archetypes
from mechalab.protocol.rig_service import RigService, run_rig_service
from mechalab.services.heli.limits import check_reference
from mechalab.services.heli.model import DT, HeliPlant
from mechalab.services.heli.reference import Reference
from mechalab.services.heli.rig import HeliRig

log = logging.getLogger("mechalab.heli")
TICK_HZ = 50.0  # [Hz] service ticks; each steps the rig 1/(TICK_HZ·DT) = 20 control periods
RATE_HZ = 1.0 / DT


RERUN_EVERY = 5  # ticks per Rerun sample (10 Hz, as the robots'): Rerun's cost is the camera's on 2 cores


class HeliService(RigService[HeliCommand, HeliState]):
    """The heli rig on the bus (the skeleton: ``mechalab/protocol/rig_service.py``)."""

    def __init__(self, node: ServiceNode, rig: HeliRig | None = None) -> None:
        super().__init__(node, "heli", HeliCommand, HeliState, TICK_HZ, round(1.0 / (TICK_HZ * DT)), RERUN_EVERY,
                         "heli")
        self.rig = rig or HeliRig(HeliPlant())
        if rig is None:  # the rig rests on its stops, motors off, until an experiment asks for it
            self.rig.running = False
        node.add_stats_hook(lambda: {"cmd.executed": self.executed, "ctrl.singular": self.rig.ctrl.singular})

    def execute(self, c: HeliCommand) -> tuple[bool, str]:
        rig = self.rig
        if c.action == "reference":
            assert c.reference is not None
            ref = Reference.of(c.reference)  # the wire's reference, as the core takes it
            why = check_reference(ref)
            if why is not None:
                return False, why  # refused: the rig keeps its reference
            rig.start()  # a reference is an experiment: motors on
            rig.set_reference(ref)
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
            p_guess = np.array(rig.ctrl.p)
            self.rig = HeliRig(HeliPlant(), p_guess=p_guess, adapt=rig.adapt)
            self.rig.running = False
        return True, ""

    def mode(self) -> str:
        return "running" if self.rig.running else "stopped"

    def step(self, n: int) -> None:
        self.rig.step(n)

    def snapshot(self) -> HeliState:
        rig = self.rig
        enc = rig.plant.encoders()
        return HeliState(t=rig.plant.t, mode=self.mode(), adapt=rig.adapt, angles=[float(a) for a in enc],
                         rates=[float(r) for r in rig.rates.dq], voltages=[float(v) for v in rig.volts],
                         reference=[float(y) for y in rig.model.output], error=[float(e) for e in rig.errors],
                         params=[float(p) for p in rig.ctrl.p])

    def resting(self) -> bool:
        return self.rig._resting()

    def log(self, st: HeliState) -> None:
        rr = archetypes(self.rec)

        from mechalab.protocol.rerun_log import TIMELINE

        rec = self.rec
        rec.set_time(TIMELINE, duration=st.t)
        for i, name in enumerate(("elevation", "pitch", "travel")):
            rec.log(f"heli/angles/{name}", rr.Scalars(st.angles[i]))
        rec.log("heli/angles/model_elevation", rr.Scalars(st.reference[0]))
        rec.log("heli/angles/model_travel", rr.Scalars(st.reference[1]))
        rec.log("heli/error", rr.Scalars(np.asarray(st.error)))
        rec.log("heli/voltage", rr.Scalars(np.asarray(st.voltages)))
        rec.log("heli/params", rr.Scalars(np.asarray(st.params)))


def main(argv: list[str] | None = None) -> int:
    return run_rig_service("heli", HeliService, f"heli up: 1 kHz rig loop in {round(1 / (TICK_HZ * DT))}-period "
                                                f"ticks at {TICK_HZ:.0f} Hz", log)
