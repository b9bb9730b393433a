"""The refined event search (VibroBot-v1 and the dynamics API) against the first build's (kept
bit for bit for VibroBot-v0), and its step rule against brute force on known functions.

Plausible bugs these catch: a refined safe step that passes a zero (a wrong sign of the
remainder, a margin subtracted the wrong way, a derivative bound of the wrong order), a zero
taken from a Taylor model that has not pinned it, a switch of one body accepted while the
other switches at the same instant, the flag not reaching the core (the two searches would
then agree bit for bit), and v0 losing its first-build search.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from vibrobot_env import VibroParams, rest_state
from vibrobot_env.dynamics import (
    MODE1,
    MODE2,
    OUT_N_SWITCHES,
    OUT_SIZE,
    OUT_STATUS,
    PHI1,
    PHI2,
    STATUS_OK,
    advance_in_place,
    switch_budget,
)
from vibrobot_env.dynamics.events import ROOT_TOL, refined_step
from vibrobot_env.envs import layout


# ----------------------------------------------------------------- the step rule, by brute force
def _harmonic(amp: float, w: float, theta: float, drift: float):
    """g(t) = amp cos(w t + theta) + drift t + c with g(0) = ... and its derivatives at t."""

    def derivs(t: float, c: float):
        ph = w * t + theta
        return (
            amp * math.cos(ph) + drift * t + c,
            -amp * w * math.sin(ph) + drift,
            -amp * w * w * math.cos(ph),
            amp * w**3 * math.sin(ph),
        )

    return derivs


@settings(max_examples=300, deadline=None)
@given(
    amp=st.floats(0.5, 5.0),
    w=st.floats(0.8, 1.6),
    theta=st.floats(0.0, 2 * math.pi),
    drift=st.floats(-0.3, 0.3),
    c=st.floats(-4.0, 4.0),
)
def test_refined_step_never_passes_a_zero_and_pins_it_when_it_says_so(amp, w, theta, drift, c):
    derivs = _harmonic(amp, w, theta, drift)
    g, g1, g2, g3 = derivs(0.0, c)
    if not (g > 1e-9 and g1 < 0.0):
        return
    bound4 = amp * w**4  # |g''''| for the harmonic; the drift's is 0
    safe, root = refined_step(g, g1, g2, g3, bound4)
    # the true first zero, by a fine scan and bisection (independent of the code under test)
    ts = np.linspace(0.0, 10.0, 20001)
    vals = np.array([derivs(t, c)[0] for t in ts])
    below = np.flatnonzero(vals <= 0.0)
    first = math.inf
    if below.size:
        k = int(below[0])
        first = brentq(lambda t: derivs(t, c)[0], ts[k - 1], ts[k], xtol=1e-15, rtol=1e-15)
    assert safe >= 0.0
    assert safe <= first + 1e-15, (safe, first)
    if root < math.inf:
        assert abs(root - first) <= ROOT_TOL + 4e-16 * max(1.0, first), (root, first)


def test_refined_step_declines_without_a_decreasing_watch():
    assert refined_step(1.0, 0.5, -1.0, 0.0, 1.0) == (0.0, math.inf)  # increasing
    assert refined_step(-1e-3, -1.0, 0.0, 0.0, 1.0) == (0.0, math.inf)  # already below zero


def test_refined_step_pins_a_close_zero():
    # g = 1e-6 - t for t near 0, a line: its zero is exactly 1e-6 and the model pins it
    safe, root = refined_step(1e-6, -1.0, 0.0, 0.0, 1e-3)
    assert root == pytest.approx(1e-6, abs=ROOT_TOL) and safe == 0.0


# ----------------------------------------------------------------- the two searches on the plant
def _advance(p: VibroParams, state, speeds, durations, refined: bool):
    st_ = state.copy()
    out = np.zeros(OUT_SIZE)
    budget = switch_budget(float(np.sum(durations)))
    advance_in_place(st_, speeds, durations, p.eps, p.alpha, p.beta, budget, -np.inf, np.inf, out, refined)
    return st_, out


@settings(max_examples=40, deadline=None)
@given(
    eps=st.floats(0.03, 0.08),
    beta=st.floats(3.5, 5.5),
    phi0=st.floats(0.0, math.pi),
    sign=st.sampled_from([1, -1]),
    slew=st.floats(-0.08, 0.08),
)
def test_refined_and_first_build_searches_find_the_same_motion(eps, beta, phi0, sign, slew):
    """Over 8 periods with a slewing piece (unequal rotor speeds), from rest: the same switch
    count and the same state to round-off; and the two are different code (not bit-identical
    everywhere), so the flag reaches the core."""
    p = VibroParams.prototype().replace(eps=eps, beta=beta)
    nu = p.rotor_speed(sign)
    speeds = np.array([[nu, nu + slew], [nu, nu]])
    period = 2 * math.pi / nu
    durations = np.array([2 * period, 6 * period])
    s0 = rest_state(p, phi0, sign)
    a, out_a = _advance(p, s0, speeds, durations, True)
    b, out_b = _advance(p, s0, speeds, durations, False)
    assert out_a[OUT_STATUS] == out_b[OUT_STATUS]
    # (a slew from rest at phi0 = 0 can make a degenerate grazing contact for both searches)
    assume(out_a[OUT_STATUS] == STATUS_OK)
    assert out_a[OUT_N_SWITCHES] == out_b[OUT_N_SWITCHES]
    np.testing.assert_allclose(a[:4], b[:4], rtol=0, atol=1e-10)
    turn = np.angle(np.exp(1j * (a[PHI1 : PHI2 + 1] - b[PHI1 : PHI2 + 1])))  # angles mod 2 pi
    np.testing.assert_allclose(turn, 0.0, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(a[MODE1 : MODE2 + 1], b[MODE1 : MODE2 + 1])


def test_the_searches_differ_in_their_last_bits():
    p = VibroParams.prototype()
    nu = p.rotor_speed(1)
    s0 = rest_state(p, 2.0, 1)
    a, _ = _advance(p, s0, np.array([[nu, nu]]), np.array([40.0]), True)
    b, _ = _advance(p, s0, np.array([[nu, nu]]), np.array([40.0]), False)
    assert not np.array_equal(a, b)
    np.testing.assert_allclose(a[:4], b[:4], rtol=0, atol=1e-10)


def test_v0_keeps_the_first_build_search_and_v1_the_refined():
    for env_id, flag in (("vibrobot_env/VibroBot-v0", 0.0), ("vibrobot_env/VibroBot-v1", 1.0)):
        env = gym.make(env_id)
        env.reset(seed=0)
        assert env.unwrapped.engine.copy_params[0, layout.P_REFINED_EVENT_SEARCH] == flag


@settings(max_examples=300, deadline=None)
@given(
    amp=st.floats(0.5, 5.0),
    w=st.floats(0.8, 1.6),
    log_d=st.floats(-12.0, -2.0),
    drift=st.floats(-0.3, 0.3),
)
def test_refined_step_near_a_zero(amp, w, log_d, drift):
    """A zero at a known small distance d: either pinned to ROOT_TOL, or a safe step short of
    it; within 1e-4 of a simple zero it must be pinned (the point of the refined search)."""
    d = 10.0**log_d
    theta = math.pi / 2 - w * d  # amp cos(w t + theta) crosses zero at t = d, decreasing
    c = -drift * d  # the drift term vanishes at the zero too
    derivs = _harmonic(amp, w, theta, drift)
    g, g1, g2, g3 = derivs(0.0, c)
    if not (g > 0.0 and g1 < 0.0):
        return
    first = brentq(lambda t: derivs(t, c)[0], 0.0, 2 * d + 1e-9, xtol=1e-17, rtol=9e-16)
    safe, root = refined_step(g, g1, g2, g3, amp * w**4)
    assert safe <= first + 1e-15
    if root < math.inf:
        assert abs(root - first) <= ROOT_TOL + 4e-16, (root, first)
    if d < 1e-4 and amp * w > 2 * abs(drift) + 0.1:
        assert root < math.inf
