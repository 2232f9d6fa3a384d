"""Live manipulator swarm: one process per 2-link mobile manipulator (``python -m
mechalab.services.manipulator --scenario F --robot ID``, the compose service ``manipulator``), one
per member of a ``kind: manipulator`` scenario, started by ``lab up`` — the one supervisor.

Each agent owns its 9-state. The scenario's ``sync`` says how agents keep time. ``free`` (the
default): :class:`FreeAgent` steps its control loop at 1/dt on lab time and never waits; it
predicts its peers by the law and corrects them by their messages (``free.py`` says why and what
a silent peer does). ``lockstep``: :class:`ManipulatorAgent`, on the swarm's step k: it advances from k to k + 1 only
when it holds every other member's ``ManipulatorState`` of step k, publishes its step k + 1, and
republishes its previous step (a copy dropped on the way is never more than one step behind).
Over the step it integrates the closed loop (1) + (15) of the whole swarm from the states it
received — the others' accelerations are those of the law (15), which every member runs, at
their received states — and keeps its own row; at k + 1 the others' rows are again replaced by
their messages. So the result neither depends on network timing nor differs from ``lab sim``'s:
the test finds the live trajectories equal to the centralised ones to the last bit.
"""

from __future__ import annotations

import argparse
import logging
import time

import numpy as np

from mechalab.protocol import keys
from mechalab.protocol.errors import ConfigError, ScenarioError
from mechalab.protocol.messages import ManipulatorState
from mechalab.protocol.node import ServiceNode, setup_logging
from mechalab.protocol.recording import archetypes, start_recording
from mechalab.services.manipulator.free import FreeMember, row_step
from mechalab.services.manipulator.kernel import controls_and_lyapunov
from mechalab.services.manipulator.law import SwarmLaw
from mechalab.services.manipulator.scenario import ManipulatorScenario, load_manipulator_scenario
from mechalab.services.manipulator.stall import Stall, StallDetector
from mechalab.services.manipulator.swarm import Integrator, LeftDomainError, terms

log = logging.getLogger("mechalab.manipulator")
TICK_HZ = 20.0  # [Hz] of lab time


class SwarmMember:
    """One agent's numerical core, free of I/O.

    Lock-step: the swarm's time is the step count k × dt. The agent advances from step k to
    k + 1 only when it holds every other member's state *of step k*; the step is the closed loop
    of the whole swarm (the same ``Integrator`` as ``lab sim``, step control at the barriers
    included) from those states, of which it keeps its own row. No agent runs more than one step
    ahead of another.

    Why the whole swarm and not its own row with the others extrapolated: (15) couples every
    robot's acceleration to every other's state inside the step, so moving the others at their
    step-k rates (the first design here) left the distributed trajectory 3.7 cm from the
    centralised one after 8 s, and its step control had to accept steps at which an avoidance
    function involving a peer had fallen (that peer's actual step was not known); predicting the
    peers by the law they run costs nothing more — evaluating (15) for one row needs the pairwise
    terms of all of them — and makes the distributed run the centralised one, bit for bit."""

    def __init__(self, sc: ManipulatorScenario, robot: int) -> None:
        ids = [r.id for r in sc.robots]
        if robot not in ids:
            raise ConfigError(f"robot {robot} is not in scenario {sc.name} (ids {ids})")
        self.sc, self.robot, self.ids = sc, robot, ids
        self.i = ids.index(robot)
        self.p = sc.params_()
        self.law = SwarmLaw(self.p)  # (15), the controller protocol's shape
        self.law_state = self.law.init()
        self.dt = sc.dt
        self.X = sc.initial_state()  # the others' rows are replaced by what arrives
        self.k = 0
        self.inbox: dict[int, dict[int, np.ndarray]] = {r: {} for r in ids if r != robot}
        self.integ = Integrator(self.p, sc.dt)
        self.u = np.zeros(4)  # own accelerations (15) at the current step
        self.stalls = StallDetector(self.p)  # the same detector as lab sim's, over every step
        self.new_stall: Stall | None = None  # set at the step a stall is detected, until taken
        self._evaluate()
        self.previous: tuple[float, np.ndarray, np.ndarray, float] | None = None  # the message of step k − 1

    def receive(self, robot: int, t: float, state: list[float]) -> None:
        """A peer's state at swarm time ``t`` (older steps than the current one are dropped)."""
        if robot in self.inbox:
            step = round(t / self.dt)
            if step >= self.k:
                self.inbox[robot][step] = np.asarray(state, float)

    @property
    def ready(self) -> bool:
        """Every other member's state of the current step is here."""
        return all(self.k in box for box in self.inbox.values())

    @property
    def L(self) -> float:
        """L (14) at the current step, as the law reported it."""
        return self.law_state.lyapunov

    def message(self) -> tuple[float, np.ndarray, np.ndarray, float]:
        """(swarm time, own state, own accelerations, L) of the current step."""
        return self.k * self.dt, self.X[self.i].copy(), self.u.copy(), self.L

    def advance(self) -> None:
        """One step, k → k + 1 (call when :attr:`ready`)."""
        self.previous = self.message()
        for robot, box in self.inbox.items():
            self.X[self.ids.index(robot)] = box[self.k]
        self.X = self.integ.advance(self.X)
        self.k += 1
        for box in self.inbox.values():
            for old in [s for s in box if s < self.k]:
                del box[old]
        self._evaluate()

    def _evaluate(self) -> None:
        """Own accelerations and L at the current step, from one evaluation of the terms of (14)
        (the compiled kernel under ``law: gradient``)."""
        self.law_state, U = self.law.step(self.law_state, self.X, None, self.dt)
        self.u = U[self.i]
        X = self.X
        st = self.stalls.update(self.k * self.dt, X, lambda: terms(X, self.p))
        if st is not None:
            self.new_stall = st

    def lyapunov(self) -> float:
        """L of the swarm at the current step, in this agent's view (the peers' states predicted by
        the law, which their messages of this step confirm)."""
        return self.L


class ManipulatorAgent:
    """A :class:`SwarmMember` on the bus, paced by lab time: at each tick it runs the steps the
    lab clock calls for (swarm time = lab time since the whole swarm was heard), one exchange with
    the others per step, and republishes its newest state (a member that starts late catches up)."""

    def __init__(self, node: ServiceNode, sc: ManipulatorScenario, robot: int) -> None:
        self.node = node
        self.member = SwarmMember(sc, robot)
        self.sub = node.subscriber(keys.manipulator(node.fleet, "*"), ManipulatorState, mode="queue", order="all",
                                   name="swarm")
        self.pub = node.publisher(keys.manipulator(node.fleet, robot), ManipulatorState)
        self.t0: float | None = None
        self.rec = start_recording(f"manipulator{robot}", node=node)
        node.add_stats_hook(lambda: {"manip.step": self.member.k, "manip.rk4_steps": self.member.integ.steps,
                                     "manip.rejected": self.member.integ.rejected,
                                     "manip.stalled": int(self.member.stalls.stall is not None)})
        node.info["swarm"] = "moving"
        self.halted: LeftDomainError | None = None  # the law left D(L): the agent holds its last state

    def _take(self) -> None:
        for env in self.sub.drain():
            b = env.body
            self.member.receive(b.robot, b.t, b.state)

    def _publish(self, msg: tuple[float, np.ndarray, np.ndarray, float] | None = None) -> None:
        """A step's message (default the current one; the republished previous one carries its own L)."""
        t, x, u, L = msg or self.member.message()
        self.pub.put(ManipulatorState(robot=self.member.robot, t=t, state=[float(v) for v in x],
                                      control=[float(v) for v in u], lyapunov=L))

    def tick(self, now: float, deadline: float) -> None:
        """Run the steps due by lab time ``now``, waiting for the others until wall ``deadline``."""
        m = self.member
        self._take()
        if self.t0 is None:
            if not m.ready:  # step 0 of everyone not here yet: keep announcing ours
                self._publish()
                return
            self.t0 = now
            log.info("robot %d: heard the whole swarm, moving", m.robot)
        due = int((now - self.t0) / m.dt)
        version = 0
        while (m.k < due and self.halted is None and time.monotonic() < deadline
               and not self.node.stop_event.is_set()):
            self._take()
            if m.ready:
                try:
                    m.advance()
                except LeftDomainError as exc:  # every member computes the same: all of them halt here
                    self.halted = exc
                    self.node.info["swarm"] = f"HALTED — {exc}"
                    self.node.event("error", f"robot {m.robot}: {exc}; holding step {m.k}", robot=m.robot,
                                    function=exc.function)
                    break
                self._publish()
            else:
                version = self.sub.wait_newer(version, max(0.0, min(0.01, deadline - time.monotonic())))
        # again, whoever missed it: the current step and the one before — a member still waiting for
        # step k − 1 (its copy was dropped on the way) is never more than one step behind
        if self.member.previous is not None:
            self._publish(self.member.previous)
        self._publish()
        self._report_stall()
        if self.rec is not None:
            self._log()

    def _report_stall(self) -> None:
        """A stall as an event (once, when it starts) and as this agent's swarm state (in its
        heartbeat's info: ``lab status`` shows it) for as long as it lasts."""
        m = self.member
        st, m.new_stall = m.new_stall, None
        if st is not None:
            self.node.event("warning", f"swarm {st.text()}", since_s=st.since, L=st.L,
                            outside=",".join(f"A{i}" for i in st.outside),
                            held_by=", ".join(f"{k} {v:.3g}" for k, v in st.held_by[:3]))
        self.node.info["swarm"] = "moving" if m.stalls.stall is None else m.stalls.stall.text()[:200]

    def _log(self) -> None:
        m = self.member
        _log_member(self.rec, m.X, m.p, m.i, m.k * m.dt, m.lyapunov())

    def run(self) -> None:
        period = 1.0 / TICK_HZ
        for _k, t in self.node.rate_loop("swarm", TICK_HZ):
            self.tick(t, time.monotonic() + 0.8 * period / self.node.clock.time_scale)


class FreeAgent:
    """A :class:`~mechalab.services.manipulator.free.FreeMember` on the bus (``sync: free``): its control
    loop runs at 1/dt on lab time (swarm time = lab time since it heard the whole swarm), takes the
    step each tick calls for (more to catch up after a late tick), publishes each new state, and
    never waits for a peer."""

    def __init__(self, node: ServiceNode, sc: ManipulatorScenario, robot: int) -> None:
        self.node = node
        self.member = FreeMember(sc, robot, stale_after=sc.stale_after)
        self.sub = node.subscriber(keys.manipulator(node.fleet, "*"), ManipulatorState, mode="queue", order="all",
                                   name="swarm")
        self.pub = node.publisher(keys.manipulator(node.fleet, robot), ManipulatorState)
        self.t0: float | None = None
        self.seen: set[int] = set()
        self.ready: set[int] = set()  # peers that said they have heard every member
        self.rec = start_recording(f"manipulator{robot}", node=node)
        m = self.member
        node.add_stats_hook(lambda: {"manip.step": m.k, "manip.rk4_steps": m.integ.steps,
                                     "manip.rejected": m.integ.rejected, "manip.corrections": m.corrections,
                                     "manip.stops": m.stops, "manip.halted": int(m.halted is not None),
                                     "manip.stalled": int(m.stalls.stall is not None)})
        node.info["swarm"] = "waiting for the swarm"
        self._was = ""

    def _take(self) -> None:
        for env in self.sub.drain():
            b = env.body
            if b.robot != self.member.robot:
                self.seen.add(b.robot)
                if b.ready or b.t > 0.0:
                    self.ready.add(b.robot)
                self.member.receive(b.robot, b.t, b.state)

    def _publish(self, ready: bool = True) -> None:
        t, x, u = self.member.message()
        self.pub.put(ManipulatorState(robot=self.member.robot, t=t, state=[float(v) for v in x],
                                      control=[float(v) for v in u], lyapunov=self.member.L, ready=ready))

    def tick(self, now: float) -> None:
        m = self.member
        self._take()
        if self.t0 is None:
            # a barrier: go when every member has heard every member (each says so: ``ready``), so
            # all start within a tick of each other — going on hearing everyone alone let an agent
            # start while a later one was still loading, and its silence (> stale_after) stopped it
            heard_all = self.seen >= set(m.heard)
            if not (heard_all and self.ready >= set(m.heard)):
                self._publish(ready=heard_all)
                return
            self.t0 = now
            log.info("robot %d: the whole swarm is ready, moving (sync free)", m.robot)
        took = m.advance_to(now - self.t0)
        if took:
            self._publish()
        if m.stopped != self._was:
            if m.stopped:
                self.node.event("error" if m.halted else "warning", f"robot {m.robot}: stopped — {m.stopped}",
                                robot=m.robot)
            else:
                self.node.event("info", f"robot {m.robot}: every peer fresh again, moving", robot=m.robot)
            self._was = m.stopped
        st, m.new_stall = m.new_stall, None
        if st is not None:
            self.node.event("warning", f"swarm {st.text()}", since_s=st.since, L=st.L)
        self.node.info["swarm"] = (m.stopped or ("moving" if m.stalls.stall is None else m.stalls.stall.text()))[:200]
        if self.rec is not None and m.k % 5 == 0 and took:
            _log_member(self.rec, m.X, m.p, m.i, m.t, m.L)

    def run(self) -> None:
        for _k, t in self.node.rate_loop("swarm", 1.0 / self.member.dt):
            self.tick(t)


def _log_member(rec, X: np.ndarray, p, i: int, t: float, L: float) -> None:  # noqa: ANN001
    """One member's bodies, end effector and ghost target in the shared swarm view."""
    rr = archetypes(rec)

    from mechalab.protocol.rerun_log import TIMELINE

    tm = terms(X, p)
    rec.set_time(TIMELINE, duration=t)
    base = f"swarm/A{i}"
    rec.log(f"{base}/bodies", rr.Points2D(tm.C[i], radii=p.radii, colors=[[90, 160, 230]]))
    rec.log(f"{base}/end_effector", rr.Points2D([X[i, :2]], radii=0.15, labels=[f"A{i}"]))
    rec.log(f"{base}/target", rr.Points2D([tm.P[i]], radii=p.target_radius, colors=[[60, 200, 90]]))
    rec.log(f"plots/lyapunov/A{i}", rr.Scalars(L))


def warm_kernels(sc: ManipulatorScenario) -> None:
    """Call every compiled kernel of a step once, on a scratch state, before the agent keeps time:
    a numba kernel loads from its cache at its first call, and the first step of a free swarm
    took 200-280 ms for it (measured in its loop), a stall its peers saw as silence."""
    p, X = sc.params_(), sc.initial_state()
    controls_and_lyapunov(X, p)
    Integrator(p, sc.dt).advance(X.copy())
    terms(X, p)
    row_step(X[0].copy(), np.zeros(4), p, sc.dt)


def agent_main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mechalab.services.manipulator")
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--robot", type=int, required=True)
    a = ap.parse_args(argv)
    setup_logging(f"manip{a.robot}")
    try:
        sc = load_manipulator_scenario(a.scenario)
        node = ServiceNode("manipulator", str(a.robot), handle_signals=True, announce=False)
        agent: ManipulatorAgent | FreeAgent = (FreeAgent if sc.sync == "free" else ManipulatorAgent)(node, sc, a.robot)
    except (ConfigError, ScenarioError) as exc:
        log.error("%s", exc)
        return 2
    with node:  # closed on every path out, an exception's too
        warm_kernels(sc)
        node.announce()  # live = every kernel loaded: the steps keep time from now on
        agent.run()
    return 0
