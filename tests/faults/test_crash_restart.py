"""kill -9 mid-formation: a robot agent (the others keep formation and see it go; restarted, it
rejoins its slot), the localizer (every robot stops; restarted, they resume), the router (the
services reconnect by themselves); and a robot agent stalled by the machine (SIGSTOP/SIGCONT),
whose reference stays on lab time."""

from __future__ import annotations

import math
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol import keys
from mechalab.protocol.priority import niceness_of_threads
from mechalab.protocol.scenario import load_scenario
from mechalab.services.console.commands import scenario_task
from mechalab.services.console.demo import Action, LiveContext
from mechalab.services.robot_agent.references import make_reference
from tests.faults.harness import SCENARIO, chaos, report
from tests.helpers.stall import stall

pytestmark = [pytest.mark.live, pytest.mark.timeout(240)]


def test_a_killed_robot_agent_is_seen_gone_and_rejoins_when_restarted(tmp_path: Path) -> None:
    marks: dict[str, float] = {}

    def kill_robot3(ctx: LiveContext) -> None:
        name = ctx.fleet.process_of(3).name
        token = keys.alive(ctx.console.fleet, "robot_agent", "3")
        t = time.monotonic()
        ctx.fleet.kill(name, signal.SIGKILL)  # its exit expected: the launcher reports no crash
        marks["kill"] = ctx.console.clock.now()
        assert ctx.monitor.presence.wait_until(lambda a: token not in a, 5.0), "robot 3 still live"
        marks["seen_gone_s"] = time.monotonic() - t

    def restart_robot3(ctx: LiveContext) -> None:
        ctx.fleet.restart(ctx.fleet.process_of(3).name, wait_live=False)  # its own command again
        assert 3 in ctx.console.wait_for_robots([3], timeout=20.0)
        marks["restart"] = ctx.console.clock.now()
        # it started behind the running fleet (protocol.priority) and, live, runs at the robots' own
        marks["niceness"] = sorted(set(niceness_of_threads(ctx.fleet.process_of(3).proc.pid).values()))
        res = ctx.console.send(lambda cid: scenario_task(cid, ctx.scenario, ctx.t0, [3]), [3])
        assert res.ok, res  # it takes its slot in the running formation (same reference, same t0)

    run = chaos(tmp_path, None, duration=26.0, per_process=1,
                actions=[Action(6.0, "kill -9 robot 3", kill_robot3), Action(10.0, "restart robot 3", restart_robot3)])
    out = run.output
    assert run.result.task is not None and run.result.task.ok, out[-3000:]
    assert run.result.crashed == {}, run.result.crashed
    s = run.summary
    # the others kept formation: never stopped, small errors. Bound on the worst excursion: what
    # the reference travels within the stale limit (0.147 m/s x 0.18 s = 26 mm) plus 5 mm of steady
    # error, plus what it travels while the machine stalls the robot's own loops (a killed and
    # restarted process next to them): on a stall longer than its watchdog the firmware brakes and
    # the plant falls that far behind. Measured on the 2-core VM: 2-11 mm over 5 runs with the
    # harness's fleet (no rigs); CI once 36 mm, a stall the heartbeats did not yet report.
    v_ref = 2 * math.pi * 0.7 / 30.0  # faults_3_circle: radius 0.7 m, period 30 s
    lags = {}
    for r in (1, 2):
        # never stopped, unless the machine held their poses back past the stale limit
        assert run.unexplained_stale(r, after=marks["kill"]) == [], run.transitions()
        m = s["robots"][str(r)]
        # the stall: the robot's heartbeats' late_max_ms over the judged window
        lags[r] = run.loop_lag_s("robot_agent", (str(r),), m["judged_from"])
        assert m["max_position_error_m"] < v_ref * (0.18 + lags[r]) + 0.005 and m["converged"], (m, lags)
        assert m["rms_position_error_m"] < 0.01, m
    assert marks["niceness"] == [0], marks
    assert marks["seen_gone_s"] < 2.5, marks  # the Zenoh lease (1 s) and the router's notice
    e3 = run.run.robots[3]
    e_pos, _ = e3.errors()
    late = e3.t > e3.t[-1] - 3.0
    assert e_pos[late].max() < 0.03, e_pos[late].max()  # back in its slot
    assert not s["collision"]
    report("kill_robot_agent", {"seen_gone_after_s": marks["seen_gone_s"],
                                "others_max_error_mm": max(s["robots"][str(r)]["max_position_error_m"]
                                                           for r in (1, 2)) * 1e3,
                                "rejoined_final_error_mm": float(e_pos[-1]) * 1e3,
                                "others_loop_lag_max_ms": max(lags.values()) * 1e3,
                                "min_distance_m": s["min_robot_distance_m"]})


def _robot_process(ctx: LiveContext, rid: int) -> int:
    """The pid of the process simulating robot ``rid`` alone (one robot a process: the launcher
    runs ``robots-1``, ``robots-2``, ...)."""
    return ctx.fleet.process_of(rid).proc.pid


STALLS, STALL_S, EVERY_S = 6, 0.1, 0.5  # the machine's stalls: 100 ms, under the 180 ms stale limit


def test_a_stalled_robot_agent_keeps_its_reference_on_lab_time(tmp_path: Path) -> None:
    """A process the machine stops for 100 ms six times (its loops skip those slots): the laws'
    clocks advance by the lab time that passed, so the reference the robot tracks is the
    scenario's at the lab time of every tick (before: one period a tick, 80 ms lost a stall)."""
    marks: dict[str, float] = {}

    def stall_robot2(ctx: LiveContext) -> None:
        marks["t0"], marks["from"] = ctx.t0, ctx.console.clock.now()
        stall(_robot_process(ctx, 2), STALLS, STALL_S, EVERY_S)
        marks["to"] = ctx.console.clock.now()

    run = chaos(tmp_path, None, duration=16.0, per_process=1, actions=[Action(6.0, "stall robot 2", stall_robot2)])
    assert run.result.task is not None and run.result.task.ok, run.output[-3000:]
    stalled = run.loop_lag_s("robot_agent", ("2",), marks["from"])
    assert stalled >= STALL_S * 0.9, stalled  # the stalls happened (its loops say so)
    ref_spec = load_scenario(SCENARIO).reference
    reference = make_reference(ref_spec.kind, ref_spec.params)
    offset = np.array(ref_spec.offsets[2])
    e2 = run.run.robots[2]
    judged = np.array([st == "RUN" and m == "formation" for st, m in zip(e2.state, e2.mode, strict=True)])
    until = marks["to"] + 2.0
    stale = run.stale_entries(2, after=marks["from"])
    if stale:  # the machine's own stall on top of a test stall may pass the stale limit; only then.
        # The stopped robot's reference is held while it is STALE and caught up after (VFO's
        # reference time): from there on it is behind lab time by design, not judged here
        assert run.unexplained_stale(2, after=marks["from"]) == [], run.transitions()
        until = min(until, stale[0])
    judged &= (e2.t > marks["from"]) & (e2.t < until)
    if not stale:
        assert judged.sum() >= 0.8 * (until - marks["from"]) * 10, judged.sum()  # telemetry at 10 Hz
    p_d = reference.evaluate(e2.t[judged] - marks["t0"])[0] + offset
    off_time = np.hypot(*(e2.reference[judged, :2] - p_d).T)
    assert off_time.max() < 1e-3, off_time.max()  # on lab time: the float rounding of its stamps only
    s = run.summary
    assert s["converged"] and not s["collision"], s["robots"]
    report("stall_robot_agent", {"stalls": STALLS, "stall_ms": STALL_S * 1e3, "loop_lag_max_ms": stalled * 1e3,
                                 "reference_off_lab_time_max_mm": float(off_time.max()) * 1e3,
                                 "max_position_error_mm": s["robots"]["2"]["max_position_error_m"] * 1e3})


def test_killing_the_localizer_stops_every_robot_and_a_restart_resumes_them(tmp_path: Path) -> None:
    marks: dict[str, float] = {}

    def kill(ctx: LiveContext) -> None:
        marks["kill"] = ctx.console.clock.now()
        ctx.fleet.kill("localizer", signal.SIGKILL)

    def restart(ctx: LiveContext) -> None:
        marks["restart"] = ctx.console.clock.now()
        ctx.fleet.restart("localizer")
        marks["live"] = ctx.console.clock.now()

    run = chaos(tmp_path, None, duration=16.0,
                actions=[Action(5.0, "kill -9 localizer", kill), Action(8.0, "restart localizer", restart)])
    assert run.result.task is not None and run.result.task.ok, run.output[-3000:]
    figures = {}
    for r in (1, 2, 3):
        t_stale = run.entered(r, "STALE", after=marks["kill"] - 0.1)
        t_stop = run.stopped_at(r, after=marks["kill"])
        t_run = run.entered(r, "RUN", after=marks["restart"])
        # the pose ages past 180 ms, then the next 20 ms tick; plus however long the machine kept the
        # robot's loops from running then (their reported lag): the tick that sees it comes that late
        lag = run.loop_lag_s("robot_agent", (str(r),), marks["kill"])
        assert t_stale is not None and t_stale - marks["kill"] < 0.2 + lag, (r, t_stale, lag)
        assert t_stop is not None and t_stop - marks["kill"] < 0.3 + lag, (r, t_stop, lag)
        assert t_run is not None, run.transitions()
        figures[str(r)] = {"stale_after_ms": (t_stale - marks["kill"]) * 1e3,
                           "standstill_after_ms": (t_stop - marks["kill"]) * 1e3,
                           "resumed_after_restart_s": t_run - marks["restart"]}
    s = run.summary
    assert s["converged"] and not s["collision"], s["robots"]
    report("kill_localizer", figures)


def test_the_services_reconnect_to_a_restarted_router(tmp_path: Path) -> None:
    marks: dict[str, float] = {}

    def kill(ctx: LiveContext) -> None:
        marks["kill"] = ctx.console.clock.now()
        ctx.fleet.kill("router", signal.SIGKILL)

    def restart(ctx: LiveContext) -> None:
        ctx.fleet.restart("router", wait_live=False)
        ctx.fleet._wait_port(ctx.fleet.children["router"].spec)
        marks["restart"] = ctx.console.clock.now()
        names = ("localizer", "recorder", "robots")
        t = time.monotonic()
        assert ctx.monitor.presence.wait_until(
            lambda a: all(any(f"/alive/{n}/" in k for k in a) for n in names), 15.0), ctx.monitor.presence.alive()
        marks["services_back_s"] = time.monotonic() - t

    run = chaos(tmp_path, None, duration=18.0,
                actions=[Action(5.0, "kill -9 router", kill), Action(7.0, "restart router", restart)])
    assert run.result.task is not None and run.result.task.ok, run.output[-3000:]
    assert run.result.crashed == {}, run.result.crashed
    # the robots stopped without poses and ran again once the router was back, no restart of theirs.
    # Both transitions are in the database: the RUN -> STALE published while the router was down, and
    # the STALE -> RUN published as it came back (the robots, under SCHED_RR, can be out of STALE
    # before the recorder has subscribed again) — each recovered from the robot's cache of events.
    back: dict[int, float] = {}
    for r in (1, 2, 3):
        stopped = [t for t, rr, old, new in run.transitions() if rr == r and old == "RUN" and new == "STALE"
                   and t > marks["kill"]]
        resumed = [t for t, rr, old, new in run.transitions() if rr == r and old == "STALE" and new == "RUN"
                   and t > marks["kill"]]
        assert stopped and resumed and stopped[0] < resumed[0], run.transitions()
        back[r] = resumed[0] - marks["restart"]
        assert back[r] < 10.0, back
    assert run.result.estop is not None and run.result.estop.ok  # the console's session reconnected too
    s = run.summary
    assert s["converged"] and not s["collision"], s["robots"]
    report("kill_router", {"services_live_again_s": marks["services_back_s"],
                           "robots_running_again_s": max(back.values())})
