"""The helicopter rig: open-loop physics against hand calculation, the derived control law
against finite differences and its imposed error dynamics, tracking with the true parameters,
and the adaptive controllers from a 30 % wrong initial guess (the seed's finding, measured)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from mechalab.protocol.integrate import rk4
from mechalab.services.heli.control import ModelFollowing, ModelFollowingGains, hurwitz_gains
from mechalab.services.heli.derive import derive
from mechalab.services.heli.ident import AXES, Identifier
from mechalab.services.heli.model import (
    ELEV_MIN,
    PITCH_STOP,
    HeliPhysics,
    HeliPlant,
    accelerations,
    hover_u1,
    wrong_params,
)
from mechalab.services.heli.reference import Reference, ReferenceModel
from mechalab.services.heli.rig import HeliRig

P = HeliPhysics().params()
SINE = Reference(kind="sine", elevation=0.1, travel=0.0, amplitude=(0.1, 0.6), period=12.0)


def test_parameters_and_hover_voltage_by_hand() -> None:
    ph = HeliPhysics()
    # p1 = (-(Mf+Mb) g La + Mc g Lc)/Je = (-1.38*9.81*0.62 + 1.69*9.81*0.44)/0.86
    assert P[0] == pytest.approx((-1.38 * 9.81 * 0.62 + 1.69 * 9.81 * 0.44) / 0.86)
    assert P[3] == pytest.approx(0.5 * 0.62 / 0.86) and P[9] == pytest.approx(-0.5 * 0.62 / 0.82)
    assert P[4] == 0.0  # equal rotor masses: no pitch offset torque
    assert hover_u1(P) == pytest.approx(3.54, abs=0.01)  # the reference's "u1 ≈ 3.5 V"
    assert ph.J_e > 0
    plant = HeliPlant(state=np.zeros(6))
    u = hover_u1(plant.p)
    for _ in range(2000):
        plant.step(u / 2, u / 2)
    assert np.abs(plant.state).max() < 1e-9  # hovers: nothing moves in 2 s


def _period(signal: np.ndarray, dt: float) -> float:
    z = np.flatnonzero((signal[:-1] < 0) & (signal[1:] >= 0))
    return float(np.diff(z).mean() * dt)


@pytest.mark.parametrize("axis, init, omega2", [(1, 0.05, -P[5]), (0, 0.03, -P[1])])
def test_free_swing_periods_match_the_linearization(axis: int, init: float, omega2: float) -> None:
    """Pitch about level: θ̈ ≈ p6 θ; elevation about 0 at hover thrust: ε̈ ≈ p2 ε (p1 cos ε and
    the thrust cancel to first order).  Period 2π/√(−p)."""
    s0 = np.zeros(6)
    s0[axis] = init
    plant = HeliPlant(state=s0)
    u = hover_u1(plant.p)
    xs = []
    for _ in range(12000):
        plant.step(u / 2, u / 2)
        xs.append(plant.state[axis])
    expected = 2 * np.pi / np.sqrt(omega2)
    assert _period(np.array(xs), 1e-3) == pytest.approx(expected, rel=0.01), expected


def test_stops_saturation_and_encoders() -> None:
    plant = HeliPlant(state=np.zeros(6))
    for _ in range(3000):
        plant.step(24.0, -24.0)  # full pitch torque
    assert abs(plant.state[1]) == pytest.approx(PITCH_STOP) and abs(plant.state[4]) < 1e-9
    rest = HeliPlant()
    for _ in range(500):
        rest.step(0.0, 0.0)
    assert rest.state[0] == pytest.approx(ELEV_MIN)  # on the table
    high = HeliPlant(state=np.zeros(6))
    high.step(100.0, 100.0)
    low = HeliPlant(state=np.zeros(6))
    low.step(24.0, 24.0)
    assert np.allclose(high.state, low.state)  # the amplifier clips at 24 V
    plant.state[:3] = [0.1234, -0.05, 2.0]
    enc = plant.encoders()
    assert np.abs(enc - plant.state[:3]).max() <= np.pi / 4096 + 1e-12
    assert enc[2] / (2 * np.pi / 8192) == pytest.approx(round(enc[2] / (2 * np.pi / 8192)))


def test_the_generated_law_is_the_sympy_derivation_and_the_service_does_not_import_sympy() -> None:
    import subprocess
    import sys

    from mechalab.services.heli import control_derived
    from mechalab.services.heli.derive import ARGS, NAMES

    d = derive()
    rng = np.random.default_rng(5)
    sizes = (6, 8, 13, 6, 8, 2, 2)
    assert len(sizes) == len(ARGS)
    for _ in range(50):
        args = [tuple(rng.uniform(-1.0, 1.0, n)) for n in sizes]
        for name in NAMES:
            ref = d.fns[name](*args)
            assert control_derived.FNS[name](*args) == pytest.approx(ref, rel=1e-12, abs=1e-12), name
    code = "import sys, mechalab.services.heli.node; print('sympy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_derived_d2_is_the_closed_form_and_gains_are_hurwitz() -> None:
    import sympy as sp

    d = derive()
    e, th, de = sp.symbols("e th de")
    xm = sp.symbols("xm1:9")
    p = sp.symbols("p1:11")
    s11, s12 = sp.symbols("s11 s12")
    d1 = sp.Symbol("d1")
    r1 = -p[0] * sp.cos(e) - p[1] * sp.sin(e) - p[2] * de - d1 + xm[2]
    v1 = -s12 * (xm[1] - de) - s11 * (xm[0] - e)
    closed = -p[7] * p[9] * (r1 - v1) / (p[3] * sp.cos(th) ** 2)
    assert sp.simplify(d.D2 - closed) == 0
    for poles in ([2.0, 2.0], [1.5] * 4, [0.5, 1.0, 2.0, 3.0]):
        g = hurwitz_gains(poles)
        roots = np.roots(np.r_[1.0, g[::-1]])
        assert np.all(roots.real < 0)


def _ideal_closed_loop(s0: np.ndarray, xm0: np.ndarray, um: np.ndarray, T: float, dt: float = 1e-4
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """The law on the true state (no encoders, no stops), the model exact: (t, states, model
    states, control periods the law spent in its singular fallback)."""
    model = ReferenceModel(dt=dt)
    law = ModelFollowing(ModelFollowingGains.for_model(model.A, model.B))
    mf = law.init(P)
    model.x = xm0.copy()
    s = s0.copy()
    ts, ss, xs = [], [], []

    def f(t: float, x: np.ndarray, u: tuple[float, float], p: np.ndarray) -> np.ndarray:  # the model as the plant
        return np.concatenate([x[3:], accelerations(p, x, *u)])

    for k in range(round(T / dt)):
        ts.append(k * dt)
        ss.append(s.copy())
        xs.append(model.x.copy())
        mf, u = law.step(mf, s, (model.x, um), dt)
        s = rk4(f, k * dt, s, u, P, dt)
        model.step(um)
    return np.array(ts), np.array(ss), np.array(xs), mf.singular


@settings(max_examples=12, deadline=None)
@given(e0=st.floats(-0.2, 0.2), th0=st.floats(-0.3, 0.3), dth0=st.floats(-0.5, 0.5), ph0=st.floats(-1, 1),
       dph0=st.floats(-0.3, 0.3), xe=st.floats(-0.2, 0.3), xp=st.floats(-1, 1))
@example(e0=0.0, th0=0.0, dth0=0.5, ph0=0.0, dph0=0.0, xe=-0.1953125, xp=0.0)  # residual 4.1e-3 at dt = 1e-4
def test_h2_h3_are_the_derivatives_of_e2_and_the_errors_obey_the_imposed_dynamics(
        e0: float, th0: float, dth0: float, ph0: float, dph0: float, xe: float, xp: float) -> None:
    s0 = np.array([e0, th0, ph0, 0.0, dth0, dph0])
    xm0 = np.zeros(8)
    xm0[0], xm0[4] = xe, xp
    um = np.array([xe + 0.1, xp - 0.2])
    dt = 1e-4
    t, s, xm, singular = _ideal_closed_loop(s0, xm0, um, 0.02, dt)
    # the imposed dynamics are the regular law's; where the elevation loop asks for |u1| < U1_MIN
    # (e.g. the model 0.375 rad below the arm) the safe fallback acts instead — its own test below
    assume(singular == 0)
    model = ReferenceModel()
    law = ModelFollowing(ModelFollowingGains.for_model(model.A, model.B))
    mf = law.init(P)
    errs = np.array([law.errors(mf, a, b) for a, b in zip(s, xm, strict=True)])
    e1, de1, e2, _de2, h2, h3 = errs.T
    k = len(t) // 2
    # finite differences of the simulated e2 against the derived expressions
    fd2 = (e2[k + 1] - 2 * e2[k] + e2[k - 1]) / dt**2
    fd3 = (h2[k + 1] - h2[k - 1]) / (2 * dt)
    assert fd2 == pytest.approx(h2[k], abs=1e-4 + 1e-3 * abs(h2[k]))
    assert fd3 == pytest.approx(h3[k], abs=1e-3 + 1e-3 * abs(h3[k]))
    s1, s2 = law.gains.sigma1, law.gains.sigma2
    dd_e1 = (de1[k + 1] - de1[k - 1]) / (2 * dt)
    assert dd_e1 + s1[1] * de1[k] + s1[0] * e1[k] == pytest.approx(0.0, abs=1e-4 + 1e-3 * abs(dd_e1))

    # the fourth-order imposed dynamics hold in the limit dt → 0: the control is held over each
    # step, so the residual is O(dt) (measured: 8.2e-3, 4.1e-3, 2.0e-3 at dt = 2e-4, 1e-4, 5e-5
    # at one state) — Richardson extrapolation from dt and 2 dt takes that term out
    def residual(errs: np.ndarray, k: int, dt: float) -> tuple[float, float]:
        _e1, _de1, e2, de2, h2, h3 = errs.T
        d4 = (h3[k + 1] - h3[k - 1]) / (2 * dt)
        imposed = -s2[3] * h3[k] - s2[2] * h2[k] - s2[1] * de2[k] - s2[0] * e2[k]
        return d4 - imposed, imposed

    t_c, s_c, xm_c, singular_c = _ideal_closed_loop(s0, xm0, um, 0.02, 2 * dt)
    assume(singular_c == 0)
    errs_c = np.array([law.errors(mf, a, b) for a, b in zip(s_c, xm_c, strict=True)])
    r_fine, imposed = residual(errs, k, dt)
    r_coarse, _ = residual(errs_c, len(t_c) // 2, 2 * dt)
    assert t_c[len(t_c) // 2] == pytest.approx(t[k])
    assert 2 * r_fine - r_coarse == pytest.approx(0.0, abs=1e-4 + 2e-4 * abs(imposed)), (r_fine, r_coarse)


def _run(adapt: str, guess: np.ndarray | None, ref: Reference, T: float, **plant_kw: float
         ) -> tuple[np.ndarray, HeliRig]:
    rig = HeliRig(HeliPlant(**plant_kw), p_guess=guess, adapt=adapt)
    rig.set_reference(ref)
    out = []
    for k in range(int(T / 1e-3)):
        rig.step()
        if k % 10 == 0:
            out.append((rig.plant.t, *rig.errors))
    return np.array(out), rig


def _rms(e: np.ndarray, after: float) -> np.ndarray:
    late = e[e[:, 0] > after]
    return np.sqrt((late[:, 1:] ** 2).mean(axis=0))


def test_true_parameters_track_steps_to_zero_error() -> None:
    e, rig = _run("off", None, Reference(kind="step", elevation=0.15, travel=1.0), 30.0)
    assert np.abs(e[-200:, 1:]).max() < 3 * np.pi / 4096  # within a few encoder counts at the end
    assert abs(rig.plant.state[0] - 0.15) < 0.005 and abs(rig.plant.state[2] - 1.0) < 0.01


@pytest.fixture(scope="module")
def adaptive_runs() -> dict[str, tuple[np.ndarray, HeliRig]]:
    guess = wrong_params(P, 0.3, seed=1)
    runs = {"true": _run("off", None, SINE, 60.0), "wrong": _run("off", guess, SINE, 60.0)}
    for m in ("integral", "de"):
        runs[m] = _run(m, guess, SINE, 60.0)
    return runs


def test_true_parameters_track_sinusoids(adaptive_runs: dict[str, tuple[np.ndarray, HeliRig]]) -> None:
    rms = _rms(adaptive_runs["true"][0], 30.0)
    assert rms[0] < 0.002 and rms[1] < 0.005, rms  # rad: ~0.1° elevation, ~0.3° travel


def test_integral_operator_adaptation_recovers_the_true_parameter_performance_and_beats_de(
        adaptive_runs: dict[str, tuple[np.ndarray, HeliRig]]) -> None:
    rms = {k: float(np.linalg.norm(_rms(e, 30.0))) for k, (e, _) in adaptive_runs.items()}
    print("sine, RMS e1 / e2 over the last 30 s of 60 [mrad]: " + ", ".join(
        f"{k} {_rms(e, 30.0)[0] * 1e3:.1f} / {_rms(e, 30.0)[1] * 1e3:.1f}" for k, (e, _) in adaptive_runs.items()))
    assert rms["wrong"] > 5 * rms["true"], rms  # the 30 % wrong guess really hurts
    assert rms["integral"] <= 2.0 * rms["true"], rms
    assert rms["integral"] < rms["de"], rms
    p_hat = adaptive_runs["integral"][1].ident.p  # type: ignore[union-attr]
    rel = np.abs(p_hat / np.where(P == 0, 1, P) - 1)
    assert rel[[0, 1, 3, 9]].max() < 0.1 and rel[[5, 7]].max() < 0.15, rel
    assert abs(p_hat[4]) < 0.2  # p5 = 0 (equal rotor masses)


def test_disturbance_variant_adapts_under_a_gust_and_dry_friction() -> None:
    """The seed's third claim: with the extra disturbance term the travel error falls and the
    elevation keeps its true-parameter figure (it rose to 0.12 rad before samples on the stops
    were left out of the identification)."""
    guess = wrong_params(P, 0.3, seed=1)
    e_plain, _ = _run("integral", guess, SINE, 60.0, gust=0.3, coulomb_travel=0.05)
    e_dist, rig = _run("integral_dist", guess, SINE, 60.0, gust=0.3, coulomb_travel=0.05)
    rms_plain, rms_dist = _rms(e_plain, 30.0), _rms(e_dist, 30.0)
    print(f"gust + dry friction, RMS e1 / e2 [mrad]: integral {rms_plain[0] * 1e3:.1f} / {rms_plain[1] * 1e3:.1f}, "
          f"integral + disturbance term {rms_dist[0] * 1e3:.1f} / {rms_dist[1] * 1e3:.1f}")
    assert rig.ident is not None and np.isfinite(e_dist).all()
    # the gust is a constant travel acceleration 0.3/J_phi: the disturbance term estimates it
    assert rig.ident.disturbance[2] == pytest.approx(0.3 / HeliPhysics().J_p, rel=0.3), rig.ident.disturbance
    assert rms_dist[1] < 0.2 * rms_plain[1], (rms_dist, rms_plain)  # measured 19.8 vs 185 mrad
    assert rms_dist[0] < 0.002, rms_dist  # 0.5 mrad, as with the true parameters
    assert rig.ident.skipped[1] > 0  # the pitch did reach its stop in the transient, and was not used
    assert rig.ident.p[7] == pytest.approx(P[7], rel=0.15)


def _pinned_pitch_data(ident: Identifier, seconds: float, flag: bool) -> None:
    """Feed ``ident`` what the encoders see while the pitch rests on its stop with u2 pushing into
    it: θ constant, θ̇ = θ̈ = 0 — an equation the model cannot satisfy with the true p8."""
    rng = np.random.default_rng(0)
    for k in range(round(seconds / 1e-3)):
        q = np.array([0.1 + 0.05 * np.sin(k * 1e-3), PITCH_STOP, 0.0])
        ident.feed(q, np.zeros(3), 3.5, 4.0 + rng.normal(0, 0.5), contact=np.array([False, flag, False]))


@pytest.mark.parametrize("method", ["integral", "de"])
def test_samples_on_a_stop_are_not_used(method: str) -> None:
    """The cause of the disturbance variant's elevation error, pinned: fed samples with the pitch
    on its stop, the identifier drives p8 (the pitch input gain) towards zero, and u2 = v/D2 with
    D2 ∝ p8 then saturates the motors; flagged as contact, the samples leave p8 alone."""
    used, flagged = Identifier(P, method), Identifier(P, method)
    _pinned_pitch_data(used, 3.0, flag=False)
    _pinned_pitch_data(flagged, 3.0, flag=True)
    assert flagged.p[7] == pytest.approx(P[7], rel=1e-9) and flagged.skipped[1] > 0
    assert used.p[7] < 0.5 * P[7], used.p[7]


def test_state_variable_filters_make_the_de_regression_exact() -> None:
    """Both sides under the same filter: on exact angles (no quantization) the true parameters
    satisfy the differential-equation regression H[q̈] = H[φ]ᵀp to the discretization's error,
    where the filtered q̈ against unfiltered regressors (the former method) leaves the phase
    lag of the filter in the residual."""
    rig = HeliRig(HeliPlant(), adapt="off")
    rig.set_reference(SINE)
    ident = Identifier(P, "de")
    res_new, res_old, ys = [], [], []
    for k in range(20000):
        rig.step()
        s = rig.plant.state
        ident.feed(s[:3].copy(), s[3:].copy(), *rig.u)
        if k > 2000 and k % 10 == 0:  # flying, filters settled
            cols = ident._cols(s[:3], s[3:], *rig.u)
            for (phi, y), c, idx in zip(ident.de_regression(), cols, AXES.values(), strict=True):
                res_new.append(y - phi @ P[idx])
                res_old.append(y - c @ P[idx])
                ys.append(y)
    scale = np.sqrt(np.mean(np.square(ys)))
    new, old = np.sqrt(np.mean(np.square(res_new))) / scale, np.sqrt(np.mean(np.square(res_old))) / scale
    print(f"residual / RMS H[q̈]: filtered alike {new:.2e}, filtered q̈ only {old:.2e}")
    assert new < 1e-3, new
    assert old > 30 * new, (old, new)


def test_the_law_is_a_controller_of_the_protocol_and_keeps_nothing_itself() -> None:
    """``mechalab.protocol.control.Controller``: the same state and inputs give the same command, however
    often asked, and the law object cannot be changed (its gains are frozen)."""
    import dataclasses

    from mechalab.protocol.control import Controller

    model = ReferenceModel()
    law = ModelFollowing(ModelFollowingGains.for_model(model.A, model.B))
    assert isinstance(law, Controller)
    mf = law.init(P)
    s, xm = np.array([0.05, 0.1, 0.2, 0.0, 0.3, -0.1]), np.r_[0.1, np.zeros(3), 0.5, np.zeros(3)]
    first = law.step(mf, s, (xm, np.array([0.1, 0.5])), 1e-3)
    again = law.step(mf, s, (xm, np.array([0.1, 0.5])), 1e-3)
    assert first == again and first[0] is mf  # regular: the state comes back unchanged
    with pytest.raises(dataclasses.FrozenInstanceError):
        law.gains = ModelFollowingGains()  # type: ignore[misc]


def test_singular_cases_fall_back_safely() -> None:
    model = ReferenceModel()
    law = ModelFollowing(ModelFollowingGains.for_model(model.A, model.B))
    mf0 = law.init(P)
    xm = np.zeros(8)
    xm[0] = P[0] / law.gains.sigma1[0] + 0.01  # r1 - v1 ≈ 0: the elevation loop asks for u1 ≈ 0 (D2 ≈ 0)
    mf, (u1, u2) = law.step(mf0, np.array([0.0, 0.2, 0.0, 0.0, 0.1, 0.0]), (xm, np.zeros(2)), 1e-3)
    assert np.isfinite([u1, u2]).all() and u1 > 0 and u2 < 0  # hover thrust, levelling the pitch
    mf, (u1, u2) = law.step(mf, np.array([0.0, np.deg2rad(89.0), 0.0, 0.0, 0.0, 0.0]), (np.zeros(8), np.zeros(2)),
                            1e-3)
    assert np.isfinite([u1, u2]).all() and u2 < 0
    assert mf.singular == 2 and mf0.singular == 0  # the count is the state's: the start state is unchanged


def test_a_stopped_rig_at_rest_skips_its_steps_exactly_and_starts_bumplessly() -> None:
    """Motors off on the stops, the plant's step is a fixed point: the rig then only advances
    time (the idle service costs nothing) and ends bit for bit where stepping would leave it;
    ``start`` restarts the reference model from the encoders and it tracks a step as usual."""
    fast, slow = HeliRig(), HeliRig()
    fast.running = slow.running = False
    fast.step(20)
    assert fast._resting()
    fast.step(5000)
    slow.plant.step(0.0, 0.0)  # the stepping it skipped: the same state
    for _ in range(5019):
        slow.plant.step(0.0, 0.0)
    assert np.array_equal(fast.plant.state, slow.plant.state)
    assert fast.plant.t == pytest.approx(5.02, abs=1e-9)
    fast.plant.gust = 0.05  # a torque it did not come to rest under: it steps again (and turns)
    assert not fast._resting()
    fast.step(100)
    assert fast.plant.state[5] != 0.0
    fast.plant.gust = 0.0
    fast.start()
    assert fast.running and fast.model.output[0] == pytest.approx(fast.plant.encoders()[0])
    fast.set_reference(Reference(kind="setpoint", elevation=0.1, travel=0.0))
    fast.step(8000)
    assert abs(fast.plant.encoders()[0] - 0.1) < 0.01
