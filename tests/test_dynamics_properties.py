"""Property tests (hypothesis) of the exact core ``vibrobot_env.dynamics`` over valid parameters.

Only the public API (``simulate``, ``advance``, ``make_state``, ``rest_state``) is used.
Parameters: eps in [0.01, 0.5], delta in [0.1, 3] (with eps*delta <= 0.9 so that the slower
rotor speed sqrt(2) - eps*delta stays well above 0), alpha up to the no-lift-off limit (9) at
the faster speed, beta in [0.5, 10], any phi0, both detuning signs.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from vibrobot_env.params import SQRT2, VibroParams

dyn = pytest.importorskip("vibrobot_env.dynamics")

# Examples per property; raise for a thorough run, e.g. VIBROBOT_PROPERTY_EXAMPLES=500.
N_EXAMPLES = int(os.environ.get("VIBROBOT_PROPERTY_EXAMPLES", "40"))
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def vibro_params(draw) -> VibroParams:
    eps = draw(st.floats(0.01, 0.5))
    delta = draw(st.floats(0.1, min(3.0, 0.9 / eps)))
    alpha_max = 1.0 / (SQRT2 + eps * delta) ** 2  # eq. (9) at the faster rotor speed
    alpha = draw(st.floats(0.01, 1.0)) * alpha_max
    beta = draw(st.floats(0.5, 10.0))
    try:
        return VibroParams(eps=eps, alpha=alpha, beta=beta, delta=delta)
    except ValueError:  # rounding at the lift-off limit, or a speed at resonance
        assume(False)


phases = st.floats(0.0, 2.0 * math.pi)
signs = st.sampled_from([+1, -1])


def _forces(p: VibroParams, sign: int, traj):
    """f_i and eps n_i of eq. (8) on the samples of a trajectory at the nominal speed."""
    nu = p.rotor_speed(sign)
    f1 = p.eps * p.beta * nu**2 * np.cos(traj.phi1) - traj.x1 + traj.x2
    f2 = p.eps * p.beta * nu**2 * np.cos(traj.phi2) + traj.x1 - traj.x2
    en1 = p.eps * (1.0 - p.alpha * nu**2 * np.sin(traj.phi1))
    en2 = p.eps * (1.0 - p.alpha * nu**2 * np.sin(traj.phi2))
    return (f1, f2), (en1, en2), nu


def _trapezoid(y, t):
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


@SETTINGS
@given(p=vibro_params(), phi0=phases, sign=signs)
def test_contact_modes_friction_work_and_energy_balance(p, phi0, sign):
    """Sliding bodies move in their mode's direction (so friction -eps n_i sgn(v_i) never does
    positive work), the normal forces stay >= 0, and the mechanical energy balance
    ``E(T) - E(0) = W_drive + W_friction`` holds with ``W_friction = -int eps n_i |v_i| <= 0``."""
    t = np.linspace(0.0, 30.0, 6001)
    traj = dyn.simulate(p, phi0, sign, t)
    for key in ("x1", "x2", "v1", "v2", "X", "phi1", "phi2"):
        assert np.all(np.isfinite(getattr(traj, key))), key
    assert np.all(np.isfinite(traj.final_state))
    (f1, f2), (en1, en2), nu = _forces(p, sign, traj)
    for v, mode, en in ((traj.v1, traj.mode1, en1), (traj.v2, traj.mode2, en2)):
        assert set(np.unique(mode).tolist()) <= {-1, 0, 1}
        # (the sample at t = 0 must be the initial state itself: see
        # test_samples_at_t0_and_zero_durations_return_the_initial_state)
        moving = (v != 0.0) & (t > 0.0)
        np.testing.assert_array_equal(mode[moving], np.sign(v[moving]))
        assert np.all(en >= -1e-12)  # eq. (9): n_i >= 0
        power = -en * mode * v  # friction power while sliding (0 while stuck)
        assert np.all(power[t > 0.0] <= 0.0)
    # energy balance (trapezoid on a fine grid; kinks at the switches limit the accuracy)
    energy = 0.5 * (traj.v1**2 + traj.v2**2) + 0.5 * (traj.x2 - traj.x1) ** 2
    drive = p.eps * p.beta * nu**2 * (np.cos(traj.phi1) * traj.v1 + np.cos(traj.phi2) * traj.v2)
    friction = -(en1 * np.abs(traj.v1) + en2 * np.abs(traj.v2))
    w_drive, w_fric = _trapezoid(drive, t), _trapezoid(friction, t)
    assert w_fric <= 0.0
    residual = energy[-1] - energy[0] - w_drive - w_fric
    scale = 1.0 + _trapezoid(np.abs(drive), t) + abs(w_fric)
    assert abs(residual) <= 2e-4 * scale, (residual, w_drive, w_fric)


@SETTINGS
@given(p=vibro_params(), phi0=phases, sign=signs)
def test_stuck_bodies_rest_within_the_friction_limit(p, phi0, sign):
    """Wherever a body is stuck its velocity is exactly 0 and |f_i| <= eps n_i (+1e-9)."""
    t = np.linspace(0.0, 40.0, 4001)
    traj = dyn.simulate(p, phi0, sign, t)
    (f1, f2), (en1, en2), _ = _forces(p, sign, traj)
    for v, mode, f, en in ((traj.v1, traj.mode1, f1, en1), (traj.v2, traj.mode2, f2, en2)):
        stuck = mode == 0
        assert np.all(v[stuck] == 0.0)
        assert np.all(np.abs(f[stuck]) <= en[stuck] + 1e-9)


def _steady_velocity(p: VibroParams, phi0: float, sign: int, t_end: float, n_periods: int):
    """Average velocity over the last two blocks of ``n_periods`` whole excitation periods."""
    period = p.excitation_period(sign)
    t2 = math.ceil(t_end / period) * period
    t = np.array([0.0, t2 - 2 * n_periods * period, t2 - n_periods * period, t2])
    X = dyn.simulate(p, phi0, sign, t).X
    span = n_periods * period
    return (X[2] - X[1]) / span, (X[3] - X[2]) / span


@settings(max_examples=max(1, N_EXAMPLES * 5 // 8), deadline=None)
@given(p=vibro_params(), phi0=phases, sign=signs)
def test_mirrored_phase_shift_gives_same_steady_velocity(p, phi0, sign):
    """phi0 and 2 pi - phi0 describe the same robot with the bodies swapped and the time
    origin shifted, so the steady average velocity is the same (the transients differ).

    Transients last ~1/(eps delta); a run is used only when the two last blocks of 20
    periods agree (steady state reached), which held for 399 of 400 random draws."""
    t_end = min(40_000.0, 400.0 / (p.eps * min(1.0, p.delta)))
    a_prev, a = _steady_velocity(p, phi0, sign, t_end, 20)
    b_prev, b = _steady_velocity(p, 2.0 * math.pi - phi0, sign, t_end, 20)
    scale = 1.0 + abs(a)
    conv = max(abs(a - a_prev), abs(b - b_prev))
    assume(conv <= 1e-4 * scale)
    assert abs(a - b) <= 1e-4 * scale + 2 * conv, (a, b, conv)


@SETTINGS
@given(p=vibro_params(), phi0=phases, sign=signs)
def test_swapping_the_bodies_mirrors_the_trajectory(p, phi0, sign):
    """Exact symmetry of identical bodies: starting with the rotor angles exchanged
    (phi1 = phi0, phi2 = 0) gives x1 <-> x2 exchanged, and the same X."""
    nu = p.rotor_speed(sign)
    t = np.linspace(0.0, 100.0, 401)
    a = dyn.simulate(p, phi0, sign, t)
    s0 = dyn.make_state(p, phi1=phi0, phi2=0.0, rotor_speeds=(nu, nu))
    b = dyn.simulate(p, phi0, sign, t, state0=s0)
    scale = 1.0 + np.abs(a.X)
    assert np.all(np.abs(a.x1 - b.x2) <= 1e-9 * scale)
    assert np.all(np.abs(a.x2 - b.x1) <= 1e-9 * scale)
    assert np.all(np.abs(a.v1 - b.v2) <= 1e-9)


@SETTINGS
@given(p=vibro_params(), phi0=phases, sign=signs, shift=st.floats(-1e3, 1e3))
def test_translation_invariance(p, phi0, sign, shift):
    """Forces depend on x1 - x2 only: shifting both bodies shifts the whole motion."""
    nu = p.rotor_speed(sign)
    t = np.linspace(0.0, 50.0, 201)
    a = dyn.simulate(p, phi0, sign, t)
    s0 = dyn.make_state(p, x1=shift, x2=shift, phi1=0.0, phi2=phi0, rotor_speeds=(nu, nu))
    b = dyn.simulate(p, phi0, sign, t, state0=s0)
    tol = 1e-9 * (1.0 + abs(shift) + np.abs(a.X))
    assert np.all(np.abs(b.X - shift - a.X) <= tol)
    assert np.all(np.abs(b.v1 - a.v1) <= 1e-9) and np.all(np.abs(b.v2 - a.v2) <= 1e-9)


@st.composite
def speed_schedules(draw, p: VibroParams):
    k = draw(st.integers(1, 5))
    lo = max(0.3, SQRT2 - p.eps * p.delta)
    hi = min(SQRT2 + p.eps * p.delta, p.max_rotor_speed)
    # keep away from the natural frequencies 1 and sqrt(2), which VibroParams rejects
    speed = st.floats(lo, hi).filter(lambda w: abs(w - 1.0) > 1e-5 and abs(w - SQRT2) > 1e-5)
    speeds = draw(st.lists(st.tuples(speed, speed), min_size=k, max_size=k))
    durations = draw(st.lists(st.floats(0.0, 8.0), min_size=k, max_size=k))
    assume(sum(durations) > 0.1)
    return np.array(speeds), np.array(durations)


@SETTINGS
@given(data=st.data(), p=vibro_params(), phi0=phases, sign=signs)
def test_advance_pieces_compose(data, p, phi0, sign):
    """Piecewise-constant speeds: one call over K pieces equals K chained one-piece calls
    (state, and the interval statistics recombined); outputs are finite and consistent."""
    speeds, durations = data.draw(speed_schedules(p))
    state = dyn.rest_state(p, phi0, sign)
    whole = dyn.advance(p, state, speeds, durations)
    assert np.all(np.isfinite(whole.state))
    assert np.isfinite(whole.mean_velocity) and np.isfinite(whole.amplitude)
    assert np.all((whole.stuck_fraction >= 0) & (whole.stuck_fraction <= 1 + 1e-12))
    total = durations.sum()
    X0 = 0.5 * (state[0] + state[1])
    X1 = 0.5 * (whole.state[0] + whole.state[1])
    assert whole.mean_velocity == pytest.approx((X1 - X0) / total, rel=1e-9, abs=1e-12)
    s, dx, stuck, n_sw = state, 0.0, np.zeros(2), 0
    for sp, du in zip(speeds, durations, strict=True):
        r = dyn.advance(p, s, sp[None, :], np.array([du]))
        dx += r.mean_velocity * du
        stuck += r.stuck_fraction * du
        n_sw += r.n_switches
        s = r.state
    np.testing.assert_allclose(s[:6], whole.state[:6], rtol=1e-9, atol=1e-9)
    assert tuple(s[6:]) == tuple(whole.state[6:])
    assert dx == pytest.approx(X1 - X0, rel=1e-9, abs=1e-9)
    np.testing.assert_allclose(stuck / total, whole.stuck_fraction, atol=1e-9)
    assert n_sw == whole.n_switches


@SETTINGS
@given(p=vibro_params(), phi0=phases, sign=signs, t_end=st.floats(1.0, 200.0))
def test_advance_agrees_with_simulate(p, phi0, sign, t_end):
    nu = p.rotor_speed(sign)
    traj = dyn.simulate(p, phi0, sign, np.array([0.0, t_end]))
    r = dyn.advance(p, dyn.rest_state(p, phi0, sign), np.array([[nu, nu]]), np.array([t_end]))
    np.testing.assert_allclose(r.state[:4], traj.final_state[:4], rtol=1e-12, atol=1e-12)
    assert tuple(r.state[6:]) == tuple(traj.final_state[6:])
    assert r.n_switches == traj.n_switches


@pytest.mark.parametrize("phi0", [0.0, 1.0, math.pi])
@pytest.mark.parametrize("sign", [+1, -1])
def test_samples_at_t0_and_zero_durations_return_the_initial_state(phi0, sign):
    """simulate's sample at t = 0 and advance over a zero duration give back the initial state
    exactly, so a departing body at rest (mode +-1, v = 0) keeps v = 0 and the returned state
    is accepted by the next call (a round-off v = -3e-17 with mode +1 would be rejected)."""
    p = VibroParams(eps=0.375, alpha=0.3123745453280031, beta=1.0, delta=1.0)
    nu = p.rotor_speed(sign)
    state = dyn.rest_state(p, phi0, sign)
    traj = dyn.simulate(p, phi0, sign, np.array([0.0, 1.0]))
    got = [traj.x1[0], traj.x2[0], traj.v1[0], traj.v2[0], traj.mode1[0], traj.mode2[0]]
    assert got == [*state[:4], *state[6:]]
    r = dyn.advance(p, state, np.array([[nu, nu]]), np.array([0.0]))
    np.testing.assert_array_equal(r.state, state)
    dyn.advance(p, r.state, np.array([[nu, nu]]), np.array([1.0]))  # must not raise


def test_long_stick_phase_does_not_raise():
    """Forcing below the friction limit at every rotor angle (min of eps n - |f| over a period
    is 5.5e-5 > 0 with x = 0): the robot never moves, however long the call.  (Regression:
    the core's per-segment iteration cap made a 28 000-unit stick phase raise
    SwitchAccumulationError "degenerate contact".)"""
    p = VibroParams(eps=0.015625, alpha=0.061815146222168764, beta=0.5, delta=0.5)
    nu = p.rotor_speed(-1)
    phi = np.linspace(0.0, 2.0 * math.pi, 200_001)
    margin = p.eps * (1 - p.alpha * nu**2 * np.sin(phi)) - p.eps * p.beta * nu**2 * np.abs(np.cos(phi))
    assert margin.min() > 5e-5
    traj = dyn.simulate(p, 1.0, -1, np.array([0.0, 1000.0, 40_000.0]))
    assert traj.n_switches == 0
    for key in ("x1", "x2", "v1", "v2", "mode1", "mode2"):
        assert np.all(getattr(traj, key) == 0), key
    r = dyn.advance(p, dyn.rest_state(p, 1.0, -1), np.array([[nu, nu]]), np.array([40_000.0]))
    assert r.n_switches == 0 and r.stuck_fraction.tolist() == [1.0, 1.0]


@settings(max_examples=max(1, N_EXAMPLES // 4), deadline=None)
@given(
    ps=st.lists(vibro_params(), min_size=1, max_size=4),
    phi0=phases,
    sign=signs,
    duration=st.floats(0.5, 20.0),
)
def test_advance_batch_matches_single_advance(ps, phi0, sign, duration):
    """advance_batch over N systems (one parameter set each) equals N advance calls."""
    states = np.array([dyn.rest_state(p, phi0, sign) for p in ps])
    lo = max(0.3, max(SQRT2 - p.eps * p.delta for p in ps))
    hi = min(min(SQRT2 + p.eps * p.delta, p.max_rotor_speed) for p in ps)
    assume(hi > lo + 1e-3)
    speeds = np.array([[lo, hi], [hi, hi], [lo, lo]])
    assume(np.all(np.abs(speeds - 1.0) > 1e-5) and np.all(np.abs(speeds - SQRT2) > 1e-5))
    durations = np.array([duration, 0.5 * duration, 1.0])
    batch = dyn.advance_batch(ps, states, speeds, durations)
    for k, p in enumerate(ps):
        one = dyn.advance(p, states[k], speeds, durations)
        np.testing.assert_allclose(batch.states[k], one.state, rtol=1e-12, atol=1e-12)
        assert batch.mean_velocity[k] == pytest.approx(one.mean_velocity, rel=1e-12, abs=1e-12)
        assert batch.amplitude[k] == pytest.approx(one.amplitude, rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(batch.stuck_fraction[k], one.stuck_fraction, atol=1e-12)
        assert batch.n_switches[k] == one.n_switches
