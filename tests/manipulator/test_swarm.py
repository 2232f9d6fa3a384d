"""The manipulator swarm's controller against its Lyapunov function: every f and g term of (15)
against the complex-step derivative of L (14) at random states, the total gradient, the identity
L̇ = −Σ δ (v² + ω²), the printed terms of the seed where they are right and where they are not,
the scenario files, and the lock-step distributed integration against the centralised one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from mechalab.protocol.errors import ScenarioError
from mechalab.services.manipulator.node import SwarmMember
from mechalab.services.manipulator.scenario import load_manipulator_scenario, parse_manipulator_scenario
from mechalab.services.manipulator.swarm import (
    T1,
    centres,
    controls,
    domain_margins,
    gradient,
    lyapunov,
    partials,
    rhs,
    terms,
)

ROOT = Path(__file__).resolve().parents[2]
S1 = load_manipulator_scenario(ROOT / "scenarios/manip_arrowhead_4.yaml")
S2 = load_manipulator_scenario(ROOT / "scenarios/manip_x_5.yaml")
H = 1e-30  # complex step


def _state(sc, seed: int, spread: float) -> np.ndarray:  # noqa: ANN001
    """A random state around the scenario's start (positions, angles and velocities perturbed)."""
    rng = np.random.default_rng(seed)
    X = sc.initial_state()
    X[:, :2] += rng.normal(0, spread, (len(X), 2))
    X[:, 2:5] += rng.normal(0, 0.05 * spread, (len(X), 3))
    X[:, 5] = rng.uniform(-3, 3, len(X))
    X[:, 6:] = rng.uniform(-0.6, 0.6, (len(X), 3))
    X[1:, T1] = X[0, T1] + rng.uniform(-0.15, 0.15, len(X) - 1)  # heading within ε of the leader's
    return X


def _cs(fun, base: np.ndarray, idx: tuple) -> float:  # noqa: ANN001
    z = base.astype(complex)
    z[idx] += 1j * H
    return float(np.imag(fun(z)) / H)


scen = st.sampled_from([S1, S2])


@settings(max_examples=12, deadline=None)
@given(scen, st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_every_f_and_g_term_is_its_partial_derivative_of_L(sc, seed: int, spread: float) -> None:  # noqa: ANN001
    p = sc.params_()
    X = _state(sc, seed, spread)
    assume(min(domain_margins(terms(X, p)).values()) > 0)
    pr = partials(X, p)
    C = centres(X, p)
    N = len(X)
    for i in range(N):
        # f_i1, f_i2: ∂L/∂(x_i, y_i) with the body centres held
        for c in range(2):
            want = _cs(lambda z: lyapunov(z, p, C.astype(complex)), X, (i, c))
            assert pr.f[i, c] == pytest.approx(want, rel=1e-9, abs=1e-9)
        # f_i3 … f_i8: ∂L/∂(centre of body m)
        for m in range(3):
            for c in range(2):
                want = _cs(lambda zc: lyapunov(X.astype(complex), p, zc), C, (i, m, c))
                assert pr.f[i, 2 + 2 * m + c] == pytest.approx(want, rel=1e-9, abs=1e-9)
        # g_i1 … g_i3: ∂L/∂θ_ik with end effector and centres held
        for k in range(3):
            want = _cs(lambda z: lyapunov(z, p, C.astype(complex)), X, (i, 2 + k))
            assert pr.g[i, k] == pytest.approx(want, rel=1e-9, abs=1e-9)
        # g_i4 … g_i7: ∂L/∂(v, ω1, ω2, ω3) divided by the velocity
        for k in range(4):
            want = _cs(lambda z: lyapunov(z, p), X, (i, 5 + k))
            assert pr.g[i, 3 + k] * X[i, 5 + k] == pytest.approx(want, rel=1e-9, abs=1e-9)


@settings(max_examples=12, deadline=None)
@given(scen, st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_total_gradient_and_the_lyapunov_derivative(sc, seed: int, spread: float) -> None:  # noqa: ANN001
    """∇L through the chain rule of (2) equals the complex-step gradient of (14), and along (1)
    with the controllers (15) L̇ = −Σ δ (v² + ω²) ≤ 0 exactly."""
    p = sc.params_()
    X = _state(sc, seed, spread)
    assume(min(domain_margins(terms(X, p)).values()) > 0)
    G = gradient(X, p)
    Gc = np.array([[_cs(lambda z: lyapunov(z, p), X, (i, j)) for j in range(9)] for i in range(len(X))])
    assert np.allclose(G, Gc, rtol=1e-9, atol=1e-9 * np.abs(Gc).max())
    ldot = float((G * rhs(X, controls(X, p), p)).sum())
    assert ldot == pytest.approx(-(p.delta[None, :] * X[:, 5:] ** 2).sum(), rel=1e-9)
    assert ldot <= 0.0


def test_printed_terms_where_the_seed_is_right_and_where_it_is_not() -> None:
    """Transcriptions of lines of the seed's f/g list against the derived terms at one state."""
    sc = S1
    p = sc.params_()
    X = _state(sc, 7, 0.3)
    pr = partials(X, p)
    t = pr.terms
    N = len(X)
    x, y = X[:, 0], X[:, 1]
    F, A, R = t.F, t.A, t.R
    psi = p.psi
    # f_01 as printed: [1 + A_0](x_0 − p_01) + F_0 Σ ψ/R_0j² (x_0 − x_j) − Σ F_i ψ/R_i0² (x_i − x_0)
    f01 = (1 + A[0]) * (x[0] - t.P[0, 0]) + F[0] * sum(psi / R[0, j] ** 2 * (x[0] - x[j]) for j in range(1, N)) \
        - sum(F[i] * psi / R[i, 0] ** 2 * (x[i] - x[0]) for i in range(1, N))
    assert pr.f[0, 0] == pytest.approx(f01, rel=1e-12)  # right
    # f_02 as printed carries (x_0 − x_j), (x_i − x_0) where the y differences are meant
    f02 = (1 + A[0]) * (y[0] - t.P[0, 1]) + F[0] * sum(psi / R[0, j] ** 2 * (x[0] - x[j]) for j in range(1, N)) \
        - sum(F[i] * psi / R[i, 0] ** 2 * (x[i] - x[0]) for i in range(1, N))
    f02_fixed = (1 + A[0]) * (y[0] - t.P[0, 1]) + F[0] * sum(psi / R[0, j] ** 2 * (y[0] - y[j]) for j in range(1, N)) \
        - sum(F[i] * psi / R[i, 0] ** 2 * (y[i] - y[0]) for i in range(1, N))
    assert pr.f[0, 1] == pytest.approx(f02_fixed, rel=1e-12) and pr.f[0, 1] != pytest.approx(f02, rel=1e-6)
    # the follower's f_i1 as printed (with σ_i/Q_i in the bracket): right
    i = 2
    fi1 = (1 + A[i] + p.sigma / t.Q[i]) * (x[i] - t.P[i, 0]) + sum(
        (F[i] * psi / R[i, j] ** 2 + F[j] * psi / R[j, i] ** 2) * (x[i] - x[j]) for j in range(N) if j != i)
    assert pr.f[i, 0] == pytest.approx(fi1, rel=1e-12)
    # g_i3 as printed: [A_i + σ/Q] ρ (θ3 − p5) − F_i (ξ1/S1² − ξ2/S2²) sgn θ3: right
    gi3 = (A[i] + p.sigma / t.Q[i]) * p.rho[i, 2] * (X[i, 4] - p.final[i, 2]) \
        - F[i] * (p.xi[0] / t.S[i, 0] ** 2 - p.xi[1] / t.S[i, 1] ** 2) * np.sign(X[i, 4])
    assert pr.g[i, 2] == pytest.approx(gi3, rel=1e-12)
    # the leader's f_03 as printed: the bracket on a follower's ghost error lacks σ_i/Q_i
    fc = pr.f[0, 2]
    missing = sum(p.sigma / t.Q[j] * (x[j] - t.P[j, 0]) for j in range(1, N))
    print(f"f_02 as printed is off by {pr.f[0, 1] - f02:+.3e}; f_03 lacks {missing:+.3e} (of {fc:+.3e})")
    assert abs(missing) > 1e-6 * abs(fc)


def test_law_printed_is_the_papers_f_and_g_list_term_for_term() -> None:
    """``law: printed`` against literal transcriptions of the leader's f_02 and f_03 (every printed
    slip in them: x for y, "F_i" read as F_j, ψ for ζ on the walls with the foot moved along the
    wall, no σ_i/Q_i on the ghost bracket); the followers' f_i1, f_i2 and every g as the gradient's;
    ``gradient()`` stays the exact ∂L whatever the law."""
    from dataclasses import replace

    sc = S2
    p = replace(sc.params_(), law="printed")
    X = _state(sc, 7, 0.3)
    pp, pg = partials(X, p), partials(X, p, law="gradient")
    t = pp.terms
    N = len(X)
    x, y = X[:, 0], X[:, 1]
    F, A, R, C = t.F, t.A, t.R, t.C
    f02 = (1 + A[0]) * (y[0] - t.P[0, 1]) + F[0] * sum(p.psi / R[0, j] ** 2 * (x[0] - x[j]) for j in range(1, N)) \
        - sum(F[i] * p.psi / R[i, 0] ** 2 * (x[i] - x[0]) for i in range(1, N))
    assert pp.f[0, 1] == pytest.approx(f02, rel=1e-12)
    a = p.alpha
    x01, y01 = C[0, 0]
    f03 = -F[0] * (a[0] / t.W[0, 0] ** 2 - a[2] / t.W[0, 2] ** 2
                   + sum(p.gamma / t.FO[0, 0, l] ** 2 * (x01 - p.obstacles[l, 0]) for l in range(len(p.obstacles))))
    f03 -= sum((p.phi * F[j] / t.MO[0, j, 0, u] ** 2 + p.phi * F[j] / t.MO[j, 0, u, 0] ** 2) * (x01 - C[j, u, 0])
               for j in range(1, N) for u in range(3))
    for k in range(3):
        a1, b1, a2, b2 = p.walls[0, k]
        q1 = (a2 - a1) / ((a2 - a1) ** 2 + (b2 - b1) ** 2)
        c, d = t.closest[0, 0, k]
        f03 -= p.psi * F[0] / t.LS[0, 0, k] ** 2 * ((1 - (a2 - a1) * q1) * (x01 - c) - (b2 - b1) * q1 * (y01 - d))
    f03 -= sum((1 + A[i]) * (x[i] - (x01 - p.k[i, 0])) for i in range(1, N))
    assert pp.f[0, 2] == pytest.approx(f03, rel=1e-12)
    assert pp.f[0, 2] != pytest.approx(pg.f[0, 2], rel=1e-6)
    assert np.array_equal(pp.f[1:, :2], pg.f[1:, :2]) and np.array_equal(pp.g, pg.g)
    assert np.array_equal(gradient(X, p, pp), gradient(X, p, pg))
    with pytest.raises(ValueError, match="law"):
        partials(X, p, law="sketched")


def test_scenario_files_and_their_errors() -> None:
    assert len(S1.robots) == 4 and len(S2.robots) == 5
    p = S1.params_()
    assert p.radii == pytest.approx([np.hypot(1.6, 0.9) / 2, 0.4, 0.7])
    assert p.M[0, 3] == 5.5  # not Table 2's 4.5 m: the start is 5 m apart
    # the followers' final ghost targets are the Tables' targets, rounded
    ft = S1.final_targets()
    assert np.allclose(ft[1:], [[22.77, 17.0], [22.77, 14.0], [22.77, 11.0]], atol=0.01)
    assert np.allclose(S2.final_targets()[1:], [[58.80, 35], [58.80, 25], [49.80, 25], [49.80, 35]], atol=0.01)
    X0 = S1.initial_state()
    assert min(domain_margins(terms(X0, p)).values()) > 0  # the start is inside D(L)
    raw = {"kind": "manipulator", "name": "x", "duration": 1, "robot": {"l1": 1, "b1": 1, "l2": 1, "l3": 1,
           "eps": [0, 0, 0]}, "workspace": [10, 10], "limits": {"v_max": 1, "phi_max": 1, "w2_max": 1, "w3_max": 1},
           "robots": [{"id": 0, "state": [1] * 9, "target": [1, 1]}, {"id": 1, "state": [1] * 9, "target": [1, 1]}],
           "final_orientation": [0, 0, 0], "max_distance": {"0-1": 1}, "heading_error": 0.2}
    with pytest.raises(ScenarioError, match="ghost offset"):
        parse_manipulator_scenario(raw)
    raw["robots"][1]["ghost"] = [1, 1]
    with pytest.raises(ScenarioError, match="no M for the pair 1-0"):
        parse_manipulator_scenario(raw)
    with pytest.raises(ScenarioError, match="unknown key"):
        parse_manipulator_scenario({**raw, "max_distance": {"0-1": 1, "1-0": 1}, "colour": "red"})


def test_lock_step_agents_reproduce_the_centralised_integration_exactly() -> None:
    """Four SwarmMembers, each keeping only its own row and taking the others' from their
    messages (delivered in a shuffled order, with duplicates and stale copies), reproduce the
    whole-swarm RK4 of ``lab sim`` bit for bit over 3 s — step control at the barriers included
    (every one of the 6 rejected steps of Scenario 1's first 10 s falls in its first second)."""
    from mechalab.services.manipulator.sim import run_swarm

    sc = S1
    rng = np.random.default_rng(3)
    members = [SwarmMember(sc, r.id) for r in sc.robots]
    for _ in range(round(3.0 / sc.dt)):
        mail = [(m, o.robot, *o.message()[:2]) for m in members for o in members if o is not m]
        mail += [(m, o.robot, *o.previous[:2]) for m in members for o in members
                 if o is not m and o.previous is not None]  # the republished previous step: stale, ignored
        for j in rng.permutation(len(mail)):
            m, robot, t, x = mail[j]
            m.receive(robot, t, x)
        assert all(m.ready for m in members)
        for m in members:
            m.advance()
    D = np.array([m.X[m.i] for m in members])
    assert all(m.integ.rejected == 6 for m in members)  # the barriers' step control was exercised
    run = run_swarm(sc, 3.0)
    assert np.array_equal(D, run.X[-1]), np.abs(D - run.X[-1]).max()
    # every member's view of the whole swarm is the same, and so is its L
    assert all(np.array_equal(m.X, members[0].X) for m in members)
    assert len({m.lyapunov() for m in members}) == 1
    assert members[0].lyapunov() == run.L[-1]  # L published with a step is that step's


def test_lock_step_recovers_a_lost_message_from_the_republished_previous_step() -> None:
    """A member whose copy of a peer's step k was dropped waits at k while the others reach k + 1;
    what the others republish (their current and previous step) unblocks it."""
    sc = S1
    a, b, c, d = (SwarmMember(sc, r.id) for r in sc.robots)
    members = [a, b, c, d]
    for m in members:
        for o in members:
            if o is not m and not (m is b and o is a):  # b never gets a's step 0
                m.receive(o.robot, *o.message()[:2])
    assert not b.ready
    for m in (a, c, d):
        assert m.ready
        m.advance()
    for o in (a, c, d):  # their republish: the current step alone does not help b ...
        b.receive(o.robot, *o.message()[:2])
    assert not b.ready
    for o in (a, c, d):  # ... the previous one does
        assert o.previous is not None
        b.receive(o.robot, *o.previous[:2])
    assert b.ready
    b.advance()
    assert b.k == a.k == 1


@settings(max_examples=10, deadline=None)
@given(scen, st.integers(0, 10_000), st.floats(0.0, 1.0))
def test_the_swarm_law_is_a_controller_of_the_protocol_and_is_15(sc, seed: int, spread: float) -> None:  # noqa: ANN001
    """(15) in the lab's one controller shape: stateless but for the L it reports, its command the
    accelerations of (15) as the NumPy model writes them, its L the model's (14)."""
    from mechalab.protocol.control import Controller
    from mechalab.services.manipulator.law import SwarmLaw

    X = _state(sc, seed, spread)
    p = sc.params_()
    law = SwarmLaw(p)
    assert isinstance(law, Controller)
    state0 = law.init()
    state, u = law.step(state0, X, None, sc.dt)
    pr = partials(X, p)
    assert np.allclose(u, controls(X, p, pr), rtol=1e-9, atol=1e-12)
    assert state.lyapunov == pytest.approx(float(pr.terms.lyapunov()), rel=1e-9)
    again, u2 = law.step(state0, X, None, sc.dt)  # the same state in, the same out: nothing hidden
    assert again == state and np.array_equal(u, u2)
