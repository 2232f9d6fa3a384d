"""Seed 000's experiments as shipped (``lab gallery``): each scenario's metrics, not only "no collision".

Every experiment runs once per session (offline, deterministic for its seed); the tests assert the
figures the README's gallery states, with the margins given beside each bound.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mechalab.protocol.scenario import ROBOT_RADIUS, load_scenario
from mechalab.services.console.gallery import EXPERIMENTS
from mechalab.services.robot_agent.do import nominal_theta
from mechalab.services.robot_agent.sim import FleetSim, SimResult

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


# the crowd scenarios run 120 s so that slow seeds converge too (README: over seeds 0-19); their
# shipped seeds converge in 17 and 30 s, so the tests run them for 60 s (the suite's time)
SHORTER = {"kinematic_8": 60.0, "kinematic_16": 60.0}


@cache
def run(name: str) -> tuple[SimResult, FleetSim]:
    sc = load_scenario(SCENARIOS / f"{name}.yaml")
    if name in SHORTER:
        sc = sc.model_copy(update={"duration": SHORTER[name]})
    sim = FleetSim(sc)
    return sim.run(), sim


def ev(name: str) -> dict[str, Any]:
    return run(name)[0].metrics["evaluation"]


@pytest.mark.parametrize("name", [e.scenario for e in EXPERIMENTS])
def test_every_experiment_is_safe_and_its_lyapunov_function_stays_finite(name: str) -> None:
    """No contact, no robot inside a collision radius (V_l finite: the seed's barrier argument)."""
    m = ev(name)
    assert m["collisions"] == 0
    assert m["min_robot_distance_m"] is None or m["min_robot_distance_m"] > 2 * ROBOT_RADIUS
    assert m["min_obstacle_clearance_m"] is None or m["min_obstacle_clearance_m"] > 0.0
    for rid, r in m["robots"].items():
        assert r["lyapunov"]["finite"], rid
        assert r["lyapunov"]["V_end"] <= r["lyapunov"]["V_t0"] + 1e-9 or r["lyapunov"]["V_end"] < 1e-4, rid


@pytest.mark.parametrize(("name", "deadline"), [("kinematic_2", 20.0), ("kinematic_8", 30.0),
                                                 ("kinematic_16", 45.0), ("dynamic_3_simple", 10.0),
                                                 ("dynamic_3_bypass", 30.0), ("do_3", 40.0), ("vfo_3", 10.0),
                                                 ("do_3_payload", 30.0), ("crossing", 20.0),
                                                 ("special_ea_half_pi", 10.0)])
def test_the_robots_converge(name: str, deadline: float) -> None:
    """Converged: the position error stays below 2 cm to the end; by ``deadline``."""
    m = run(name)[0].metrics
    for rid, r in m["robots"].items():
        assert r["converge_time_s"] is not None and r["converge_time_s"] <= deadline, (rid, r["converge_time_s"])
        assert r["final_position_error_m"] < 0.02, rid


@pytest.mark.parametrize("name", ["kinematic_8", "kinematic_16", "dynamic_3_bypass", "crossing"])
def test_avoidance_is_exercised_by_every_robot(name: str) -> None:
    """The crossing scenarios make every robot meet another one or the obstacle (the seed's videos):
    each spends time in an APF area and comes within 0.45 m (the interaction radius R) of a robot."""
    for rid, r in ev(name)["robots"].items():
        assert r["apf_active_s"] > 0.5, rid
        assert r["min_robot_distance_m"] < 0.45, rid


@pytest.mark.parametrize(("name", "radius"), [("kinematic_2", 0.01), ("dynamic_3_simple", 0.02), ("vfo_3", 0.02),
                                              ("do_3", 0.01), ("do_3_payload", 0.03), ("special_ea_half_pi", 0.01)])
def test_the_seeds_bound_holds_with_a_small_ball(name: str, radius: float) -> None:
    """Where V_l has no plateau (no lasting encounter), the seed's bound with λ = k_p/2 from
    t₀ = 3/k_a certifies a steady-state ball of at most ``radius`` (the scenario's tolerance: 1 cm
    kinematic, 2 cm with the dynamic plant's Coulomb residual, 3 cm under a payload)."""
    for rid, r in ev(name)["robots"].items():
        assert r["lyapunov"]["ultimate_radius_m"] <= radius, (rid, r["lyapunov"])


def test_encounters_make_the_bound_loose_but_v_l_returns_to_the_ball() -> None:
    """An encounter is a plateau of V_l: the one-exponential envelope must contain it, so its ball
    is as large as the encounter's error (> 10 cm here) — while V_l itself ends below 1e-4."""
    for name in ("crossing", "kinematic_16"):
        for rid, r in ev(name)["robots"].items():
            assert r["lyapunov"]["V_end"] < 1e-4, (name, rid)
        assert max(r["lyapunov"]["ultimate_radius_m"] for r in ev(name)["robots"].values()) > 0.1


def _pass_side(sim: FleetSim) -> float:
    tr = np.array(sim.trace.truth)
    k = int(np.argmin(np.abs(tr[:, 0, 0] - tr[:, 1, 0])))
    return float(tr[k, 0, 1])


def test_the_saddle_perturbation_picks_the_side_the_noise_would_pick_otherwise() -> None:
    """crossing (σ = 1.2): robot 1 (heading +x) passes on its right (y < 0) for every seed 0-2;
    without the perturbation (σ = 0) the saddle is still left (it is unstable) on a side the
    sensor noise picks — not always the right (README: on its right for 2 of seeds 0-9)."""
    sides, plain = [], []
    for seed in range(3):
        for name, out in (("crossing", sides), ("saddle_no_perturbation", plain)):
            sim = FleetSim(load_scenario(SCENARIOS / f"{name}.yaml"), seed=seed)
            m = sim.run().metrics
            assert all(r["converge_time_s"] is not None for r in m["robots"].values()), (name, seed)
            out.append(_pass_side(sim))
    assert all(y < 0 for y in sides), sides
    assert any(y > 0 for y in plain), plain


def test_at_e_a_half_pi_the_perturbation_makes_the_robot_move_off_at_once() -> None:
    """special_ea_half_pi: e_a starts at −π/2 inside the obstacle's field; in the ±8° band the
    perturbation acts and u_v = |h| cos e_a is taken with the perturbed e_a: the robot moves
    forward (u_v > 0.1 m/s) while it turns, instead of u_v ≈ 0."""
    _, sim = run("special_ea_half_pi")
    a = sim.trace.arrays()
    kicked = a["kick"][:, 0]
    assert kicked.any() and np.flatnonzero(kicked)[0] * 0.04 < 0.2
    assert np.all(a["u"][kicked, 0, 0] > 0.1)


def test_the_local_minimum_of_overlapping_fields_holds_the_robot() -> None:
    """special_local_minimum: the robot drives into the U and stays there, 1.5 m short of its
    target, safe.  The saddle-point perturbation acts all along and rotates e sideways, into an
    arm's field, which turns it back: the robot turns to and fro on the spot (mean |ω| above
    1 rad/s) and does not get out (it moves less than 5 cm in the last 10 s)."""
    res, sim = run("special_local_minimum")
    r = res.metrics["robots"]["1"]
    a = sim.trace.arrays()
    last = a["t"] > a["t"][-1] - 10.0
    assert r["converge_time_s"] is None and r["final_position_error_m"] > 1.0
    assert a["saddle"][last, 0].mean() > 0.9
    assert np.abs(a["vel"][last, 0, 0]).mean() < 0.05 and np.abs(a["vel"][last, 0, 1]).mean() > 1.0
    xy = a["truth"][last, 0, :2]
    assert np.ptp(xy, axis=0).max() < 0.05 and -0.4 < xy[-1, 0] < 0.35  # between the U's arms, before its bottom


def test_do_adaptation_moves_the_estimates_towards_the_true_bodies_and_buys_tracking() -> None:
    """do_3_payload vs do_3_payload_fixed: with adaptation the RMS is at least 3× smaller.  The
    mass estimate leaves the model's value at once (it passes the true one within 5 s) and ends
    within 20 % of the true heavier body, more than twice as close as the model it started from
    — not on it: the lemniscate excites the mass only part of the time, and the estimates also
    absorb the Coulomb friction Do's model has no term for."""
    (ad, sim), (fixed, _) = run("do_3_payload"), run("do_3_payload_fixed")
    for rid in ad.metrics["robots"]:
        rms_fixed = fixed.metrics["robots"][rid]["rms_position_error_m"]
        assert rms_fixed > 3 * ad.metrics["robots"][rid]["rms_position_error_m"]
    a = sim.trace.arrays()
    th = a["theta_hat"][:, :, 0]
    true = nominal_theta(sim.plant.params[0])[0]
    model = nominal_theta(sim.hl.model)[0]
    assert np.all(th[: int(5 / 0.04)].max(axis=0) > true)
    assert np.all(np.abs(th[-1] - true) < 0.2 * true)
    assert np.all(np.abs(th[-1] - true) < 0.5 * abs(model - true))


def test_do_and_vfo_on_the_same_task() -> None:
    """The slides' comparison: both converge; VFO with dynamics settles sooner (no adaptation
    transient), Do tracks closer at the end (its adaptation absorbs the unmodelled friction)."""
    do, vfo = run("do_3")[0].metrics["robots"], run("vfo_3")[0].metrics["robots"]
    assert max(r["converge_time_s"] for r in vfo.values()) < min(r["converge_time_s"] for r in do.values())
    assert max(r["final_position_error_m"] for r in do.values()) < min(
        r["final_position_error_m"] for r in vfo.values())
