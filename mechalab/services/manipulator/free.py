"""``sync: free`` — the swarm as a real one runs: every member steps its own control loop at a
fixed rate on lab time and never waits for a peer. Free of I/O (the live agent and the offline
model :func:`run_free` share it).

Each member keeps a *belief* of the whole swarm and advances it one control period at a time with
the closed loop (1) + (15) — the same step-controlled integrator as ``lab sim`` (compiled kernel)
— of which only its own row is its plant; every peer's row is that peer predicted by the law it
runs. A peer's message (its state at step k) corrects the belief: the difference between the
message and the belief's row of step k is added to the row now (and to the kept history, so a
later, older copy is not counted twice); a message ahead of the member waits for its step.

Why predict the peers by the law instead of holding their last state (zero-order hold): (15)
couples every robot's acceleration to every other's state, and the seed's start is violent
(accelerations of 100–190 m/s² and rad/s² in the first 0.2 s, the velocity bounds reached in
80 ms, ``lab sim``'s step control down to 10 µs). Measured with this module's first version —
each member sampling (15) on held peer states every 10 ms, its own period halved near a barrier —
Scenario 1 left D(L) at 0.09 s from the Tables' start, and at 6.7 s when started from ``lab
sim``'s state at 1 s (the heading barrier Q_3, ω̇1 = −1987 rad/s²): the barrier guarantee of (14)
is a continuous-time one, and a sampled law on stale peer states steps across it. Predicting by
the law makes the belief exact as long as every member runs the same law from the same state, so
the free swarm reproduces ``lab sim`` whatever the network does (shown bit for bit by the tests),
and a member that was disturbed, restarted or halted is corrected by its own messages.

A peer not heard for ``stale_after`` seconds of swarm time stops the member: it brakes
(u = −δ·velocity, the law's own damping) and holds until every peer is fresh again. Why stop
rather than go on with the silent peer predicted (or treated as the seed's unknown obstacle at
its last pose): the prediction is only as good as the assumption that the peer still runs the
law, which its silence puts in doubt. A member that cannot keep its belief in D(L)
(:class:`LeftDomainError`) halts the same way: it brakes to rest, reports why, and stays halted.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mechalab.services.manipulator.law import SwarmLaw
from mechalab.services.manipulator.scenario import STALE_AFTER, ManipulatorScenario
from mechalab.services.manipulator.stall import Stall, StallDetector
from mechalab.services.manipulator.swarm import V_, Integrator, LeftDomainError, SwarmParams, rhs, terms


def row_step(x: np.ndarray, u: np.ndarray, p: SwarmParams, h: float) -> np.ndarray:
    """One member's state after ``h`` seconds of (1) with accelerations ``u`` held (RK4)."""
    X, U = x[None, :], u[None, :]
    k1 = rhs(X, U, p)
    k2 = rhs(X + 0.5 * h * k1, U, p)
    k3 = rhs(X + 0.5 * h * k2, U, p)
    k4 = rhs(X + h * k3, U, p)
    return (X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))[0]


@dataclass
class FreeMember:
    """One member under ``sync: free``: :meth:`receive` peers' messages, :meth:`advance_to` the
    step the lab clock calls for, publish :meth:`message` after each step."""

    sc: ManipulatorScenario
    robot: int
    stale_after: float = STALE_AFTER
    p: SwarmParams = field(init=False)
    ids: list[int] = field(init=False)
    i: int = field(init=False)
    X: np.ndarray = field(init=False)  # (N, 9) belief at step k; row i is the own plant
    k: int = 0  # step: swarm time k·dt
    u: np.ndarray = field(init=False)  # own accelerations at step k
    heard: dict[int, int] = field(default_factory=dict)  # peer -> newest step heard
    pending: dict[int, list[tuple[int, np.ndarray]]] = field(default_factory=dict)  # messages ahead of k
    corrections: int = 0  # messages that changed the belief
    largest_correction: float = 0.0  # largest change of any state a message made
    stopped: str = ""  # why the member brakes ("" while it runs the law)
    stops: int = 0  # times it stopped for a silent peer
    halted: LeftDomainError | None = None
    new_stall: Stall | None = None  # set at the step a stall is detected, until taken

    def __post_init__(self) -> None:
        self.ids = [r.id for r in self.sc.robots]
        if self.robot not in self.ids:
            raise ValueError(f"robot {self.robot} is not in scenario {self.sc.name} (ids {self.ids})")
        self.p = self.sc.params_()
        self.law = SwarmLaw(self.p)  # (15), the controller protocol's shape
        self.law_state = self.law.init()
        self.i = self.ids.index(self.robot)
        self.X = self.sc.initial_state()
        self.integ = Integrator(self.p, self.sc.dt)
        self.history: deque[tuple[int, np.ndarray]] = deque(maxlen=max(2, round(self.stale_after / self.sc.dt)) + 1)
        self.history.append((0, self.X.copy()))
        self.heard = {r: 0 for r in self.ids if r != self.robot}  # the Tables' start is known to all
        self.pending = {r: [] for r in self.heard}
        self.u = np.zeros(4)
        self.stalls = StallDetector(self.p)  # the same detector as lab sim's, over every step
        self._evaluate()

    @property
    def dt(self) -> float:
        return self.sc.dt

    @property
    def L(self) -> float:
        """L (14) of the belief at step k, as the law reported it."""
        return self.law_state.lyapunov

    @property
    def t(self) -> float:
        return self.k * self.sc.dt

    def ages(self) -> dict[int, float]:
        """[s] of swarm time since each peer's newest state."""
        return {r: (self.k - k) * self.dt for r, k in self.heard.items()}

    def receive(self, robot: int, t: float, state: list[float]) -> None:
        """A peer's state at swarm time ``t``: corrects the belief (now, or when the member
        reaches that step); a copy older than the kept history is ignored."""
        if robot not in self.heard:
            return
        step = round(t / self.dt)
        x = np.asarray(state, float)
        self.heard[robot] = max(self.heard[robot], step)
        if step > self.k:
            self.pending[robot].append((step, x))
            return
        self._correct(robot, step, x)

    def _correct(self, robot: int, step: int, x: np.ndarray) -> None:
        j = self.ids.index(robot)
        for k, Xk in self.history:
            if k == step:
                delta = x - Xk[j]
                break
        else:
            return  # older than the history: a newer copy has been or will be applied
        if not delta.any():
            return
        for k, Xk in self.history:
            if k >= step:
                Xk[j] += delta
        self.X[j] += delta
        self.corrections += 1
        self.largest_correction = max(self.largest_correction, float(np.abs(delta).max()))

    def advance_to(self, t_now: float, max_steps: int = 50) -> int:
        """Take every step due by swarm time ``t_now`` (at most ``max_steps``: a member that fell
        further behind stays behind and says so by its time); returns how many it took."""
        n = 0
        while (self.k + 1) * self.dt <= t_now + 1e-9 and n < max_steps:
            self.step()
            n += 1
        return n

    def step(self) -> None:
        """One control period, k → k + 1."""
        ages = self.ages()
        stale = [r for r, a in ages.items() if a > self.stale_after]
        if self.halted is None and not stale:
            self.stopped = ""
            try:
                self.X = self.integ.advance(self.X)
            except LeftDomainError as exc:
                self.halted = LeftDomainError(self.t + exc.t, exc.function, exc.value)
        if self.halted is not None or stale:
            if not self.stopped and stale:
                self.stops += 1
            self.stopped = f"halted: {self.halted}" if self.halted is not None else \
                "peer " + ", ".join(f"{r} silent {ages[r]:.2f} s" for r in stale)
            self.u = -np.asarray(self.p.delta) * self.X[self.i, V_:]
            self.X[self.i] = row_step(self.X[self.i], self.u, self.p, self.dt)
        self.k += 1
        self.history.append((self.k, self.X.copy()))
        for robot, box in self.pending.items():
            due = [m for m in box if m[0] <= self.k]
            if due:
                box[:] = [m for m in box if m[0] > self.k]
                for step, x in due:
                    self._correct(robot, step, x)
        if not self.stopped:
            self._evaluate()

    def _evaluate(self) -> None:
        self.law_state, U = self.law.step(self.law_state, self.X, None, self.dt)
        self.u = U[self.i]
        X = self.X
        st = self.stalls.update(self.t, X, lambda: terms(X, self.p))
        if st is not None:
            self.new_stall = st

    def message(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(swarm time, own state, own accelerations) of the current step."""
        return self.t, self.X[self.i].copy(), self.u.copy()


def run_free(sc: ManipulatorScenario, span: float, latency: float = 0.0, loss: float = 0.0, seed: int = 0,
             silent: dict[int, float] | None = None, stale_after: float = STALE_AFTER,
             ) -> tuple[np.ndarray, np.ndarray, list[FreeMember]]:
    """The free-running swarm offline: every member on one virtual clock, each message delivered
    ``latency`` seconds after it was sent (whole steps), a fraction ``loss`` dropped (seeded);
    ``silent`` {robot: swarm time} stops a member's messages from then on (its link died).
    Returns (t (K + 1,), X (K + 1, N, 9) the members' own states, the members)."""
    rng = np.random.default_rng(seed)
    members = [FreeMember(sc, r.id, stale_after=stale_after) for r in sc.robots]
    silent = silent or {}
    lag = max(0, round(latency / sc.dt))
    pipe: deque[list[tuple[int, float, list[float]]]] = deque([[] for _ in range(lag)])
    K = round(span / sc.dt)
    t = np.arange(K + 1) * sc.dt
    X = np.empty((K + 1, len(members), 9))
    X[0] = [m.X[m.i] for m in members]
    for k in range(1, K + 1):
        for m in members:
            m.advance_to(t[k])
        pipe.append([(m.robot, m.t, m.X[m.i].tolist()) for m in members if m.t < silent.get(m.robot, np.inf)])
        for robot, tm, x in pipe.popleft():
            for m in members:
                if m.robot != robot and rng.random() >= loss:
                    m.receive(robot, tm, x)
        X[k] = [m.X[m.i] for m in members]
    return t, X, members
