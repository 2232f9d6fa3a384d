"""``law: printed`` — (15) with every f/g term as the paper prints it — on the seed's scenarios:
the printed terms are not −∇L·(…), so L̇ ≤ 0 does not hold, the X does not lift but turns right,
and (the long runs, ``make soak``) neither scenario gives the paper's Figures 2–3: Scenario 1
stops 14 m short, Scenario 2 leaves D(L) on a velocity bound at t = 17.7 s. Which printed slip
does what is pinned by the runs of single slips (README "The printed law")."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mechalab.services.manipulator.scenario import load_manipulator_scenario
from mechalab.services.manipulator.sim import run_swarm

ROOT = Path(__file__).resolve().parents[2]


def _sc(name: str, law: str = "printed", slips: list[int] | None = None):  # noqa: ANN202
    sc = load_manipulator_scenario(ROOT / f"scenarios/{name}.yaml")
    return sc.model_copy(update={"law": law, "printed_slips": slips})


def test_the_printed_law_is_not_a_descent_of_L_and_turns_the_x_right() -> None:
    """3 s of each scenario under the printed terms: L̇ > 0 at samples (under the gradient law
    L̇ = −Σδ(v² + ω²) ≤ 0), yet still inside D(L); the X's leader turns right and drops (θ1 < 0 at
    1 s, y 27.6 m at 3 s) where the derived law lifts it (θ1 = +0.09, y 30.6 m)."""
    x = run_swarm(_sc("manip_x_5"), 3.0)
    m = x.metrics()
    assert m["law"] == "printed" and m["Ldot_max"] > 100.0 and m["L_increases"] > 0
    assert all(v > 0 for v in m["min_margins"].values()) and m["left_domain"] is None
    assert x.X[int(np.searchsorted(x.t, 1.0)), 0, 2] < -0.1
    assert x.X[-1, 0, 1] == pytest.approx(27.55, abs=0.1)
    a = run_swarm(_sc("manip_arrowhead_4"), 3.0).metrics()
    assert a["Ldot_max"] > 100.0


def test_a_run_that_leaves_the_domain_is_reported_not_raised() -> None:
    """When no step keeps every avoidance function positive, ``run_swarm`` stops there and
    reports when and which function (the printed X's soak run: U at 17.7 s) instead of raising.
    Here the cheapest such run: the leader starts beyond its speed bound (U_01 < 0)."""
    sc = load_manipulator_scenario(ROOT / "scenarios/manip_arrowhead_4.yaml")
    lead = sc.robots[0]
    state = list(lead.state)
    state[5] = 1.01 * sc.limits.v_max
    sc = sc.model_copy(update={"robots": [lead.model_copy(update={"state": state}), *sc.robots[1:]]})
    run = run_swarm(sc, 1.0)
    m = run.metrics()
    assert m["left_domain"] is not None and m["left_domain"]["function"] == "U", m["left_domain"]
    assert m["left_domain"]["t_s"] == 0.0 and len(run.t) == 1


@pytest.mark.soak
@pytest.mark.parametrize(("name", "slips", "outcome"), [
    ("manip_arrowhead_4", None, "short"),  # all four slips: A0 14.2 m short at 100 s, L 397
    ("manip_arrowhead_4", [1], "stall"),  # f_02's x for y alone: stalls at 70 s, A0 4.4 m short
    ("manip_arrowhead_4", [2], "reaches"),  # no σ_i/Q_i alone: reaches (A0 0.12 m), as the gradient law
    ("manip_arrowhead_4", [3], "stall"),  # F_j for F_0 alone: stalls at 57 s, A0 20 m short
    ("manip_arrowhead_4", [4], "reaches"),  # ψ for ζ on the walls alone: reaches (A0 0.14 m)
    ("manip_x_5", None, "leaves 17.67"),  # all four: leaves D(L) at 17.7 s (velocity bound U)
    ("manip_x_5", [1], "leaves 8.04"),  # x for y alone: no lift, but out of D(L) at 8.0 s (U)
    ("manip_x_5", [2], "stall"),  # no σ_i/Q_i alone: the same stall as the gradient law (102 s, L 1130)
])
def test_soak_printed_slips_on_the_seeds_scenarios(name: str, slips: list[int] | None, outcome: str) -> None:
    m = run_swarm(_sc(name, slips=slips)).metrics()
    inside = all(m["inside_target"])
    if outcome == "reaches":
        assert inside and m["left_domain"] is None and m["stall"] is None, m["final_error_m"]
    elif outcome == "stall":
        assert m["stall"] is not None and not inside
    elif outcome.startswith("leaves"):
        t = float(outcome.split()[1])
        assert m["left_domain"] is not None and m["left_domain"]["t_s"] == pytest.approx(t, abs=0.1), m["left_domain"]
    else:
        assert not inside and m["left_domain"] is None and m["final_error_m"][0] > 10.0


def test_the_law_keys_are_checked() -> None:
    import yaml

    from mechalab.protocol.errors import ScenarioError
    from mechalab.services.manipulator.scenario import parse_manipulator_scenario

    raw = yaml.safe_load((ROOT / "scenarios/manip_stall_2.yaml").read_text())
    assert parse_manipulator_scenario({**raw, "law": "printed", "printed_slips": [2, 3]}).params_().slips == (2, 3)
    for bad, why in (({"law": "sketched"}, "law"), ({"printed_slips": [2]}, "only with law: printed"),
                     ({"law": "printed", "printed_slips": [5]}, "printed_slips")):
        with pytest.raises(ScenarioError, match=why):
            parse_manipulator_scenario({**raw, **bad})
