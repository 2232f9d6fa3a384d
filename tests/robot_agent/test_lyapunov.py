"""The seed's Lyapunov function of VFO + APF and its bound (``lyapunov.py``)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.services.robot_agent.apf import potential
from mechalab.services.robot_agent.lyapunov import bound, epsilon_needed, lyapunov, ultimate_radius


@settings(max_examples=50, deadline=None)
@given(st.floats(1e-4, 10), st.floats(0.05, 5), st.floats(0, 2), st.floats(0, 30))
def test_the_bound_is_the_seeds_expression(v0: float, lam: float, eps: float, t: float) -> None:
    """(V0 − 2(ε/λ)√V0 + ε²/λ²) e^{−λt} + 2((ε/λ)√V0 − ε²/λ²) e^{−λt/2} + ε²/λ², as printed."""
    a, b = eps / lam, np.sqrt(v0)
    printed = (v0 - 2 * a * b + a * a) * np.exp(-lam * t) + 2 * (a * b - a * a) * np.exp(-lam * t / 2) + a * a
    assert bound(np.array([t]), v0, lam, eps)[0] == pytest.approx(printed, rel=1e-9, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000))
def test_epsilon_needed_is_the_least_that_holds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 20, 400)
    v = 0.5 * np.exp(-0.8 * t) + 1e-4 * (1 + np.sin(rng.uniform(0.5, 3) * t)) + 0.02 * np.exp(-((t - 8) ** 2))
    lam = 0.5
    eps = epsilon_needed(t, v, lam)
    assert np.all(bound(t, v[0], lam, eps) >= v * (1 - 1e-9))
    assert np.any(bound(t, v[0], lam, eps * 0.99) < v)


def test_v_l_adds_the_avoidance_terms_and_is_infinite_inside_a_collision_radius() -> None:
    q = np.array([[[0.0, 0.0], [0.3, 0.0]]])  # two robots 0.3 m apart
    ref = q + np.array([[[0.1, 0.0], [0.0, 0.2]]])
    r, R = np.array([0.22, 0.22]), np.array([0.45, 0.45])
    ro, Ro = np.array([0.03, 0.03]), np.array([0.35, 0.35])
    obs = np.array([[0.0, 0.4, 0.1]])
    vt, va = lyapunov(q, ref, r, R, obs, ro, Ro, 0.085, np.array([True, False]))
    assert vt[0] == pytest.approx([0.005, 0.02])
    pair = potential(np.array(0.3), 0.22, 0.45)
    ob = potential(np.array(0.4), 0.1 + 0.085 + 0.03, 0.1 + 0.085 + 0.35)
    assert va[0, 0] == pytest.approx(pair + ob) and va[0, 1] == 0.0  # robot 2 runs no APF law
    vt, va = lyapunov(np.array([[[0.0, 0.0], [0.2, 0.0]]]), ref, r, R, np.zeros((0, 3)), ro, Ro, 0.085,
                      np.array([True, True]))
    assert np.isinf(va).all()
    assert epsilon_needed(np.arange(3.0), np.array([1.0, np.inf, 0.5]), 1.0) == np.inf
    assert ultimate_radius(0.01, 0.5) == pytest.approx(np.sqrt(2) * 0.02)


def test_the_compiled_pair_figures_match_numpy_on_a_crowded_run() -> None:
    """V_al's pair sum, the least distances and the contacts begun (compiled, pair by pair) against
    the plain NumPy expressions over all (T, N, N) pairs — on positions that touch and come apart."""
    from mechalab.services.robot_agent.lyapunov import robot_distances
    from mechalab.services.robot_agent.record import COLLISION, _contacts_begun, _nearest

    rng = np.random.default_rng(3)
    T, N = 60, 9
    q = np.cumsum(rng.normal(0, 0.03, (T, N, 2)), axis=0) + rng.uniform(-0.4, 0.4, (1, N, 2))
    r, R = np.full(N, 0.12), np.full(N, 0.35)
    d = np.linalg.norm(q[:, :, None] - q[:, None], axis=3)
    assert np.allclose(robot_distances(q), d, rtol=0, atol=1e-15)
    pair = potential(d, r[None, :, None], R[None, :, None])
    pair[:, np.arange(N), np.arange(N)] = 0.0
    _, v_a = lyapunov(q, q, r, R, np.zeros((0, 3)), r, R, 0.086, np.ones(N, bool))
    assert np.array_equal(np.isinf(v_a), np.isinf(pair.sum(axis=2))) and np.isinf(v_a).any()
    fin = np.isfinite(v_a)
    assert np.allclose(v_a[fin], pair.sum(axis=2)[fin], rtol=1e-12, atol=0) and (v_a[fin] > 0).any()
    off = d + np.where(np.eye(N, dtype=bool), np.inf, 0.0)
    assert np.array_equal(_nearest(d), off.min(axis=2))
    iu = np.triu_indices(N, 1)
    touch = d[:, iu[0], iu[1]] < COLLISION
    begun = int(np.sum(touch[0]) + np.sum(touch[1:] & ~touch[:-1]))
    assert _contacts_begun(d, COLLISION) == begun and begun > 1
