"""APF (seed 000): the seed's closed-form derivatives against finite differences and sympy, and
the pair-gradient time derivatives against differences along a trajectory."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from mechalab.services.robot_agent.apf import pair_gradient, potential, potential_derivatives

R_SMALL, R_BIG = 0.22, 0.55


def test_potential_shape() -> None:
    l = np.array([0.1, 0.22, 0.2201, 0.4, 0.5499, 0.55, 2.0])
    v = potential(l, R_SMALL, R_BIG)
    assert np.isinf(v[0]) and np.isinf(v[1])  # at and below r: infinite
    assert v[2] > 1e3  # l -> r+: V -> +inf
    assert 0 < v[3] < v[2]
    assert v[4] < 1e-12 and v[5] == 0 and v[6] == 0  # vanishes (smoothly) at R
    assert np.all(np.diff(v[2:5]) < 0)  # decreasing: repulsive


@pytest.mark.parametrize("k", [1, 2, 3])
def test_seed_derivatives_match_finite_differences(k: int) -> None:
    l = np.linspace(R_SMALL + 0.01, R_BIG - 0.01, 57)
    h = 1e-6

    def f(order: int, x: np.ndarray) -> np.ndarray:
        return potential(x, R_SMALL, R_BIG) if order == 0 else potential_derivatives(x, R_SMALL, R_BIG)[order - 1]

    exact = f(k, l)
    fd = (f(k - 1, l + h) - f(k - 1, l - h)) / (2 * h)
    assert np.allclose(fd, exact, rtol=2e-5, atol=1e-6)


def test_seed_derivatives_match_sympy() -> None:
    l, r, R = sp.symbols("l r R", real=True)
    e = sp.exp((l - r) / (l - R))
    V = e / (1 - e)
    derivs = [sp.lambdify((l, r, R), sp.diff(V, l, k), "numpy") for k in (1, 2, 3)]
    rng = np.random.default_rng(0)
    for _ in range(20):
        rr = rng.uniform(0.15, 0.4)
        RR = rr + rng.uniform(0.1, 0.6)
        ll = rng.uniform(rr + 0.005, RR - 0.005)
        ours = potential_derivatives(np.array([ll]), rr, RR)
        for k in range(3):
            assert ours[k][0] == pytest.approx(derivs[k](ll, rr, RR), rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 2 * np.pi), st.floats(0.25, 0.52), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5),
       st.floats(-0.3, 0.3), st.floats(-0.3, 0.3))
def test_gradient_time_derivatives_along_a_trajectory(phi: float, l0: float, vx: float, vy: float, ax: float,
                                                      ay: float) -> None:
    """ġ and g̈ from the closed forms equal differences of g along d(t) = d0 + v t + a t²/2."""
    d0 = l0 * np.array([np.cos(phi), np.sin(phi)])
    v, a = np.array([vx, vy]), np.array([ax, ay])

    def d_at(t: float) -> np.ndarray:
        return d0 + v * t + 0.5 * a * t * t

    h = 1e-5
    r, R = np.array(R_SMALL), np.array(R_BIG)
    g, gd, gdd, inside = pair_gradient(d0, v, a, r, R, order=2)
    if not inside or np.linalg.norm(d_at(h)) >= R_BIG or np.linalg.norm(d_at(-h)) <= R_SMALL:
        return
    gp = pair_gradient(d_at(h), v + a * h, a, r, R, order=1)
    gm = pair_gradient(d_at(-h), v - a * h, a, r, R, order=1)
    scale = 1 + np.abs(gd).max()
    assert np.allclose((gp[0] - gm[0]) / (2 * h), gd, atol=1e-4 * scale)
    scale2 = 1 + np.abs(gdd).max()
    assert np.allclose((gp[1] - gm[1]) / (2 * h), gdd, atol=1e-3 * scale2)
    # the gradient points from j to i for a repulsive field: -g pushes i away from j
    assert np.dot(-g, d0) > 0
