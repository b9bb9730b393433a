"""The spring envelope as an event of the exact core, against the independent reference.

The deflection ``d = x2 - x1`` may be limited below (collision at ``-rest_length``) and above
(over-stretch at ``+max_stretch``).  The core locates the crossing in the segment's closed
form; ``tests/reference_solver.py`` adds the same two terminal events to its DOP853
integration independently.  Event times must agree to the tolerance used for stick/slip
switches (1e-9), states at contact to the reference budget.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PROTOTYPE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reference_solver import reference_advance, reference_simulate

from vibrobot_env import VibroParams, advance, advance_batch, rest_state, simulate
from vibrobot_env.dynamics import (
    ENVELOPE_COLLISION,
    ENVELOPE_NONE,
    ENVELOPE_OVER_STRETCH,
    OUT_ENVELOPE_EVENT,
    OUT_EVENT_TIME,
    OUT_SIZE,
    SpringEnvelope,
    advance_in_place,
    make_state,
    switch_budget,
)

STICKY = VibroParams(eps=0.5, alpha=0.2, beta=1.0, delta=0.5)  # body 2 stuck ~60 % of the time
T_TOL = 1e-9  # event times, as for stick/slip switches in test_dynamics_reference.py
X_TOL = 1e-8  # states at contact (the reference budget is ~2e-9 over t in [0, 1000])


def _reference(params, phi0, sign, t, env, state0=None):
    nu = params.rotor_speed(sign)
    if state0 is None:
        return reference_simulate(
            params.eps,
            params.alpha,
            params.beta,
            nu,
            nu,
            0.0,
            phi0,
            t,
            deflection_limits=(env.d_min, env.d_max),
        )
    return reference_simulate(
        params.eps,
        params.alpha,
        params.beta,
        nu,
        nu,
        state0[4],
        state0[5],
        t,
        x0=state0[:2],
        v0=state0[2:4],
        modes0=state0[6:],
        deflection_limits=(env.d_min, env.d_max),
    )


def _compare(params, phi0, sign, t_end, env, expected, state0=None):
    t = np.linspace(0.0, t_end, int(10 * t_end) + 1)
    traj = simulate(params, phi0, sign, t, state0=state0, envelope=env)
    ref = _reference(params, phi0, sign, t, env, state0)
    assert traj.event == ref["envelope_event"] == expected
    assert abs(traj.event_time - ref["envelope_time"]) <= T_TOL
    scale = 1.0 + abs(ref["X"][ref["n_valid"] - 1])
    np.testing.assert_allclose(traj.final_state[:4], ref["final"], rtol=0, atol=X_TOL * scale)
    assert traj.final_state[6:].tolist() == list(ref["final_modes"])
    # the samples before the event agree, none after it
    assert len(traj.t) == ref["n_valid"]
    np.testing.assert_allclose(traj.X, ref["X"][: ref["n_valid"]], rtol=0, atol=X_TOL * scale)
    assert np.all(np.isnan(ref["X"][ref["n_valid"] :]))
    # the state at contact is on the limit
    d = traj.final_state[1] - traj.final_state[0]
    assert d == pytest.approx(env.d_min if expected == "collision" else env.d_max, abs=1e-9)
    return traj


# ---------------------------------------------------------------------------------- the type
@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, "a", None])
def test_envelope_is_validated(bad):
    with pytest.raises(ValueError):
        SpringEnvelope(bad, 5.0)
    with pytest.raises(ValueError):
        SpringEnvelope(5.0, bad)


def test_envelope_from_physical_lengths():
    env = SpringEnvelope.from_physical(0.3, 0.6, l=0.03)  # metres, rotor arm 3 cm
    assert env.rest_length == pytest.approx(10.0) and env.max_stretch == pytest.approx(20.0)
    assert (env.d_min, env.d_max) == (-env.rest_length, env.max_stretch)
    with pytest.raises(ValueError, match="l must be"):
        SpringEnvelope.from_physical(0.3, 0.6, l=0.0)


def test_envelope_argument_must_be_an_envelope():
    with pytest.raises(TypeError, match="SpringEnvelope"):
        simulate(PROTOTYPE, math.pi, 1, [0.0, 1.0], envelope=(5.0, 5.0))


# ----------------------------------------------------------------------- against the reference
def test_collision_from_rest_at_the_prototype():
    """From rest at phi0 = pi into the steady motion; the transient's compression passes 5 l."""
    traj = _compare(PROTOTYPE, math.pi, 1, 40.0, SpringEnvelope(5.0, 100.0), "collision")
    assert 10.0 < traj.event_time < 30.0


def test_over_stretch_from_rest_at_the_prototype():
    _compare(PROTOTYPE, math.pi, 1, 40.0, SpringEnvelope(100.0, 5.0), "over_stretch")


def test_limit_hit_late_in_the_transient():
    """|d| overshoots to ~11.45 only once: a limit of 11 is first reached late (t ~ 51)."""
    traj = _compare(PROTOTYPE, math.pi, 1, 80.0, SpringEnvelope(11.0, 11.0), "over_stretch")
    assert traj.event_time > 40.0


@pytest.mark.parametrize(
    ("env", "expected", "stuck_body"),
    [
        (SpringEnvelope(100.0, 0.5), "over_stretch", 1),  # hit while body 2 is stuck
        (SpringEnvelope(0.6, 100.0), "collision", 1),
    ],
)
def test_envelope_near_a_stick_phase(env, expected, stuck_body):
    traj = _compare(STICKY, 2.0, -1, 60.0, env, expected)
    modes = traj.final_state[6:]
    assert modes[stuck_body] == 0.0  # the limit is reached while that body sticks


def test_advance_with_pieces_matches_reference():
    """A phase slew (rotor 2 slower) then equal speeds, stopped by the envelope."""
    env = SpringEnvelope(5.0, 5.0)
    st0 = rest_state(PROTOTYPE, math.pi, 1)
    nu = PROTOTYPE.rotor_speed(1)
    speeds, durations = [[nu, nu - 0.02], [nu, nu]], [3.0, 77.0]
    res = advance(PROTOTYPE, st0, speeds, durations, envelope=env)
    ref = reference_advance(
        PROTOTYPE.eps,
        PROTOTYPE.alpha,
        PROTOTYPE.beta,
        st0,
        speeds,
        durations,
        deflection_limits=(env.d_min, env.d_max),
    )
    assert res.envelope_event == ref["envelope_event"] == "collision"
    assert abs(res.event_time - ref["envelope_time"]) <= T_TOL
    np.testing.assert_allclose(res.state[:4], ref["state"][:4], rtol=0, atol=X_TOL)
    np.testing.assert_allclose(np.angle(np.exp(1j * (res.state[4:6] - ref["state"][4:6]))), 0.0, atol=1e-9)
    # outputs refer to the interval up to the event
    assert res.mean_velocity == pytest.approx(ref["mean_velocity"], abs=1e-9)
    np.testing.assert_allclose(res.stuck_fraction, ref["stuck_fraction"], atol=1e-9)
    x0 = 0.5 * (st0[0] + st0[1])
    assert res.mean_velocity == pytest.approx(
        (0.5 * (res.state[0] + res.state[1]) - x0) / res.event_time, rel=1e-12
    )


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    rest=st.floats(0.5, 12.0),
    stretch=st.floats(0.5, 12.0),
    phi0=st.floats(0.5, math.pi),
    sign=st.sampled_from([1, -1]),
)
def test_random_limits_match_reference(rest, stretch, phi0, sign):
    env = SpringEnvelope(rest, stretch)
    t = np.linspace(0.0, 60.0, 61)
    traj = simulate(PROTOTYPE, phi0, sign, t, envelope=env)
    ref = _reference(PROTOTYPE, phi0, sign, t, env)
    assert traj.event == ref["envelope_event"]
    if traj.event is None:
        np.testing.assert_allclose(traj.X, ref["X"], rtol=0, atol=X_TOL * (1 + abs(ref["X"][-1])))
        return
    assert abs(traj.event_time - ref["envelope_time"]) <= T_TOL
    np.testing.assert_allclose(traj.final_state[:4], ref["final"], rtol=0, atol=X_TOL)


# ------------------------------------------------------------------------ first crossing
@pytest.mark.parametrize(
    ("params", "phi0", "sign", "env"),
    [
        (PROTOTYPE, math.pi, 1, SpringEnvelope(11.0, 11.0)),
        (PROTOTYPE, math.pi / 2, -1, SpringEnvelope(6.0, 7.0)),
        (STICKY, 2.0, -1, SpringEnvelope(100.0, 0.5)),
    ],
)
def test_event_is_the_first_crossing(params, phi0, sign, env):
    """Brute force: the closed-form trajectory without envelope, sampled every 1e-3, stays
    strictly inside the envelope before the event time and is on the limit at it."""
    hit = simulate(params, phi0, sign, [0.0, 200.0], envelope=env)
    assert hit.event is not None
    t = np.arange(0.0, hit.event_time, 1e-3)
    free = simulate(params, phi0, sign, np.append(t, hit.event_time))
    d = free.x2 - free.x1
    assert np.all(d[:-1] > env.d_min) and np.all(d[:-1] < env.d_max)
    limit = env.d_min if hit.event == "collision" else env.d_max
    assert d[-1] == pytest.approx(limit, abs=1e-9)
    np.testing.assert_allclose(hit.final_state[:4], free.final_state[:4], rtol=0, atol=1e-9)


# ----------------------------------------------------------------- off, or never reached
def test_no_envelope_is_the_pre_envelope_core():
    """Values of the core before the envelope existed (np.array_equal was checked when it was
    added; round-off level here so that the test is portable across libm versions)."""
    t = np.linspace(0.0, 300.0, 3001)
    traj = simulate(PROTOTYPE, math.pi, 1, t)
    pinned = [
        float.fromhex(h)
        for h in (
            "0x1.1ab44f7c2d76ep+9",
            "0x1.1e5db7c40eaaap+9",
            "0x1.144f6b06bb6fcp+2",
            "0x1.6e493c13116f7p+0",
            "0x1.18c66bf47ce00p-3",
            "0x1.a3ac1c038a9e0p+1",
        )
    ]
    np.testing.assert_allclose(traj.final_state[:6], pinned, rtol=1e-12, atol=1e-12)
    assert traj.n_switches == 279 and traj.event is None and traj.event_time is None
    again = simulate(PROTOTYPE, math.pi, 1, t, envelope=None)
    for name in ("x1", "x2", "v1", "v2", "final_state", "switch_times"):
        assert np.array_equal(getattr(traj, name), getattr(again, name))


def test_unreached_limits_give_identical_results():
    """Limits just outside the motion's range (searched, never crossed): bit-identical."""
    t = np.linspace(0.0, 150.0, 15001)
    free = simulate(PROTOTYPE, math.pi, 1, t)
    d = free.x2 - free.x1
    env = SpringEnvelope(-d.min() + 1e-3, d.max() + 1e-3)
    near = simulate(PROTOTYPE, math.pi, 1, t, envelope=env)
    assert near.event is None
    for name in (
        "t",
        "x1",
        "x2",
        "v1",
        "v2",
        "mode1",
        "mode2",
        "final_state",
        "switch_times",
        "switch_bodies",
        "switch_modes",
    ):
        assert np.array_equal(getattr(free, name), getattr(near, name)), name
    st0 = rest_state(PROTOTYPE, math.pi, 1)
    nu = PROTOTYPE.rotor_speed(1)
    a = advance(PROTOTYPE, st0, [[nu, nu], [nu, nu]], [3.0, 147.0])
    b = advance(PROTOTYPE, st0, [[nu, nu], [nu, nu]], [3.0, 147.0], envelope=env)
    assert np.array_equal(a.state, b.state) and b.envelope_event is None
    assert (a.mean_velocity, a.amplitude, a.n_switches) == (b.mean_velocity, b.amplitude, b.n_switches)


def test_compiled_entry_reports_the_event():
    st0 = rest_state(PROTOTYPE, math.pi, 1)
    nu = PROTOTYPE.rotor_speed(1)
    speeds, durations = np.array([[nu, nu]]), np.array([40.0])
    out = np.zeros(OUT_SIZE)
    work = st0.copy()
    advance_in_place(
        work,
        speeds,
        durations,
        PROTOTYPE.eps,
        PROTOTYPE.alpha,
        PROTOTYPE.beta,
        switch_budget(40.0),
        -5.0,
        100.0,
        out,
    )
    res = advance(PROTOTYPE, st0, speeds, durations, envelope=SpringEnvelope(5.0, 100.0))
    assert out[OUT_ENVELOPE_EVENT] == ENVELOPE_COLLISION
    assert out[OUT_EVENT_TIME] == res.event_time
    assert np.array_equal(work, res.state)
    out[:] = 0.0
    advance_in_place(
        st0.copy(),
        speeds,
        durations,
        PROTOTYPE.eps,
        PROTOTYPE.alpha,
        PROTOTYPE.beta,
        switch_budget(40.0),
        -np.inf,
        np.inf,
        out,
    )
    assert out[OUT_ENVELOPE_EVENT] == ENVELOPE_NONE and out[OUT_EVENT_TIME] == 0.0


def test_start_outside_the_envelope_stops_at_once():
    st0 = make_state(PROTOTYPE, x1=0.0, x2=6.0)
    env = SpringEnvelope(5.0, 5.0)
    traj = simulate(PROTOTYPE, 0.0, 1, [0.0, 1.0, 2.0], state0=st0, envelope=env)
    assert traj.event == "over_stretch" and traj.event_time == 0.0
    assert traj.t.tolist() == [0.0] and traj.x2[0] == 6.0
    res = advance(PROTOTYPE, st0, [1.4, 1.4], 3.0, envelope=env)
    assert res.envelope_event == "over_stretch" and res.event_time == 0.0
    assert np.array_equal(res.state, st0) and res.mean_velocity == 0.0


def test_batch_matches_single_calls():
    nu = PROTOTYPE.rotor_speed(1)
    states = np.stack(
        [
            rest_state(PROTOTYPE, math.pi, 1),
            rest_state(PROTOTYPE, math.pi / 2, 1),
            rest_state(PROTOTYPE, math.pi, 1),
        ]
    )
    envs = [SpringEnvelope(5.0, 100.0), None, SpringEnvelope(100.0, 5.0)]
    batch = advance_batch(PROTOTYPE, states, [[nu, nu]], [40.0], envelope=envs)
    assert batch.envelope_event.tolist() == [ENVELOPE_COLLISION, ENVELOPE_NONE, ENVELOPE_OVER_STRETCH]
    for i, env in enumerate(envs):
        one = advance(PROTOTYPE, states[i], [nu, nu], 40.0, envelope=env)
        assert np.array_equal(batch.states[i], one.state)
        if env is None:
            assert math.isnan(batch.event_time[i])
        else:
            assert batch.event_time[i] == one.event_time
    with pytest.raises(ValueError, match="envelopes"):
        advance_batch(PROTOTYPE, states, [[nu, nu]], [1.0], envelope=envs[:2])
