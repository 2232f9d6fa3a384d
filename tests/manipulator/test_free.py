"""``sync: free`` offline (``free.run_free``: the agents' core on one virtual clock) and the
compiled closed loop it runs on: a free swarm over a lossy, late network is ``lab sim``'s to the
last bit; a silent member stops the others within ``stale_after``, braking, inside D(L); a message
that disagrees with the prediction corrects the belief once."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mechalab.protocol.errors import ScenarioError
from mechalab.services.manipulator import kernel
from mechalab.services.manipulator.free import FreeMember, run_free
from mechalab.services.manipulator.scenario import load_manipulator_scenario, parse_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm
from mechalab.services.manipulator.swarm import controls, domain_margins, lyapunov, margins_min, rk4_numpy, terms

ROOT = Path(__file__).resolve().parents[2]
S1 = ROOT / "scenarios/manip_arrowhead_4.yaml"
S2 = ROOT / "scenarios/manip_x_5.yaml"


@pytest.mark.parametrize("path", [S1, S2], ids=["arrowhead_4", "x_5"])
def test_the_compiled_closed_loop_is_the_numpy_one(path: Path) -> None:
    sc = load_manipulator_scenario(path)
    p = sc.params_()
    pk = kernel.kernel_for(p)
    assert pk is not None
    for X in run_swarm(sc, 3.0, every=20).X:  # the violent start, then the approach
        ref = rk4_numpy(X, p, sc.dt)
        assert np.abs(kernel.rk4(X, pk, sc.dt) - ref).max() <= 1e-12 * np.abs(ref).max()
        u, L, m = kernel.evaluate(X, pk)
        u_ref = controls(X, p)
        assert np.abs(u - u_ref).max() <= 1e-10 * np.abs(u_ref).max()
        assert abs(L - lyapunov(X, p)) <= 1e-12 * abs(L)
        assert np.allclose(m, margins_min(terms(X, p)), rtol=1e-12, atol=1e-12)


def test_printed_law_keeps_the_numpy_path() -> None:
    data = dict(load_manipulator_scenario(S1).model_dump(), law="printed")
    assert kernel.kernel_for(parse_manipulator_scenario(data).params_()) is None


def test_a_free_swarm_over_a_lossy_late_network_is_lab_sims_bit_for_bit() -> None:
    sc = load_manipulator_scenario(S1)
    span = 3.0
    ref = run_swarm(sc, span, every=1)
    t, X, members = run_free(sc, span, latency=0.03, loss=0.2, seed=3)
    assert len(t) == len(ref.X)
    assert np.abs(X - ref.X).max() == 0.0
    assert all(m.stops == 0 and m.halted is None for m in members)


def test_a_silent_member_stops_the_others_within_stale_after_braking_inside_the_domain() -> None:
    sc = load_manipulator_scenario(S1)
    p = sc.params_()
    quiet, since = sc.robots[2].id, 2.0
    _t, X, members = run_free(sc, 4.0, latency=0.02, silent={quiet: since})
    others = [m for m in members if m.robot != quiet]
    assert all(m.stops == 1 and "silent" in m.stopped for m in others), [m.stopped for m in others]
    # stopped at stale_after of silence (+ the message latency and one step), then braking to rest
    k_stop = round((since + sc.stale_after + 0.02 + sc.dt) / sc.dt) + 1
    speed = np.abs(X[:, :, 5:]).max(axis=2)
    for j, m in enumerate(members):
        if m.robot != quiet:
            tail = speed[k_stop:, j]
            assert np.all(np.diff(tail) <= 1e-12), m.robot  # the law's damping, nothing else
            assert tail[-1] < 0.1 * tail[0] + 1e-9, (tail[0], tail[-1])
    worst = min(min(domain_margins(terms(x, p)).values()) for x in X[::5])
    assert worst > 0.0, worst


def test_a_message_that_disagrees_with_the_prediction_corrects_the_belief_once() -> None:
    sc = load_manipulator_scenario(S1)
    m = FreeMember(sc, sc.robots[0].id)
    for _ in range(10):
        m.step()
    peer = sc.robots[1].id
    j = m.ids.index(peer)
    kept = dict(m.history)
    x5 = kept[5][j] + np.array([0.01, 0, 0, 0, 0, 0, 0, 0, 0])  # the peer was 1 cm further on at step 5
    before = m.X[j].copy()
    m.receive(peer, 5 * sc.dt, x5.tolist())
    assert m.X[j][0] == pytest.approx(before[0] + 0.01) and m.corrections == 1
    m.receive(peer, 5 * sc.dt, x5.tolist())  # the same copy again (duplicated on the way): nothing
    assert m.X[j][0] == pytest.approx(before[0] + 0.01) and m.corrections == 1
    m.receive(peer, 12 * sc.dt, m.X[j].tolist())  # ahead of the member: waits for its step
    assert m.pending[peer] and m.heard[peer] == 12


def test_stale_after_shorter_than_two_steps_is_refused() -> None:
    data = dict(load_manipulator_scenario(S1).model_dump(), stale_after=0.015)
    with pytest.raises(ScenarioError, match="stale_after"):
        parse_manipulator_scenario(data)
