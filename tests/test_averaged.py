"""Tests of vibrobot_env.averaged against the paper and against independent computations.

Expected numbers come from the paper (prototype, section 4) with tolerances allowing for plot
reading, or from computations done here independently of the module (quadrature of eq. (13),
direct differentiation of eq. (6), a generic root solve of (25)-(27)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PROTOTYPE as P
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import fsolve

from vibrobot_env.averaged import (
    Controls,
    SteadyState,
    amplitude_from_u,
    approximate_steady_state,
    averaged_rhs,
    averaged_rhs_cartesian,
    controls_for_velocity,
    gamma_squared_from_u,
    integrate_averaged,
    max_velocity,
    min_forcing_gamma,
    steady_state,
    steady_state_residuals,
    steady_states,
    steady_velocity,
)

SQ2 = math.sqrt(2.0)


# ------------------------------------------------------------------ independent references
def paper_residuals(u: float, psi: float, a: float, gamma: float, detuning: float) -> np.ndarray:
    """Eqs. (25)-(27) exactly as printed."""
    al, be = P.alpha, P.beta
    w = math.sqrt(1 - u * u)
    asu = math.asin(u)
    return np.array(
        [
            asu - 2 * al * gamma * math.sin(psi) * w,
            2 * w - math.pi * be * gamma * math.cos(psi) - 2 * al * gamma * math.sin(psi) * (asu - u * w),
            -math.pi * be * gamma * math.sin(psi)
            + 2 * al * gamma * math.cos(psi) * (asu + u * w)
            + SQ2 * math.pi * detuning * a,
        ]
    )


def solve_paper_system(gamma: float, detuning: float, guess: tuple[float, float, float]):
    """Generic root solve of (25)-(27) in (u, psi, a), no closed forms used."""
    sol, _info, ier, msg = fsolve(
        lambda x: paper_residuals(x[0], x[1], x[2], gamma, detuning),
        guess,
        full_output=True,
        xtol=1e-13,
    )
    assert ier == 1, msg
    return sol


def eq13_rhs(phi, V, a, xi1, xi2, eps, al, be, d1, d2):
    """Eq. (13) as printed (with the misprinted prefactor 'xi' of a' read as eps)."""
    s1 = np.sign(V + a * SQ2 * np.sin(phi))
    s2 = np.sign(V - a * SQ2 * np.sin(phi))
    n1 = 1 - 2 * al * np.sin(phi + xi1)
    n2 = 1 - 2 * al * np.sin(phi + xi2)
    dV = eps / 2 * (2 * be * (np.cos(phi + xi2) + np.cos(phi + xi1)) - (n1 * s1 + n2 * s2))
    brace = 2 * be * (np.cos(phi + xi2) - np.cos(phi + xi1)) + n1 * s1 - n2 * s2
    da = -eps / (2 * SQ2) * np.sin(phi) * brace
    dxi1 = eps / (2 * SQ2 * a) * np.cos(phi) * brace + eps * d1
    dxi2 = eps / (2 * SQ2 * a) * np.cos(phi) * brace + eps * d2
    return dV, da, dxi1, dxi2


def averaged_eq13(V, a, psi, chi, d1, d2, n=200_000):
    """Midpoint-rule average of (13) over phi, mapped to (V, a, psi, chi) by (18)."""
    phi = (np.arange(n) + 0.5) * (2 * np.pi / n)
    dV, da, dxi1, dxi2 = (
        np.mean(x) for x in eq13_rhs(phi, V, a, psi - chi, psi + chi, P.eps, P.alpha, P.beta, d1, d2)
    )
    return np.array([dV, da, 0.5 * (dxi1 + dxi2), 0.5 * (dxi2 - dxi1)])


# ------------------------------------------------------------------ the paper's numbers
def test_phi0_pi_matches_paper_figures():
    s = steady_state(P, math.pi, +1)
    # Figs. 3-4: u ~ 0.65, a ~ 3.1, V ~ 2.84 (read off plots; note that (25) with gamma = 1
    # forces u <= 0.632, see the module's errata, so the plot reading is generous).
    assert s.u == pytest.approx(0.65, abs=0.025)
    assert s.a == pytest.approx(3.1, abs=0.06)
    assert s.velocity == pytest.approx(2.84, abs=0.11)
    assert s.velocity == pytest.approx(SQ2 * s.a * s.u, rel=1e-12)
    assert s.stable
    # "close" to the approximate system's 2.76 (section 4)
    assert s.velocity == pytest.approx(2.76, abs=0.03)


def test_approximate_system_matches_paper():
    ap = approximate_steady_state(P, +1)
    assert ap.u == pytest.approx(0.63, abs=0.005)
    assert ap.psi_offset == pytest.approx(-0.10, abs=0.005)
    assert ap.a == pytest.approx(3.10, abs=0.005)
    assert ap.velocity == pytest.approx(2.76, abs=0.01)
    # (31) holds at its root, and (33), (35) are consistent with (25)-(27) to O(delta^2)
    assert math.asin(ap.u) == pytest.approx(2 * P.alpha * math.sqrt(1 - ap.u**2), abs=1e-12)
    res = paper_residuals(ap.u, ap.psi, ap.a, 1.0, P.delta)
    assert np.all(np.abs(res) < 3 * ap.psi_offset**2 * P.beta)


def test_approximate_system_mirror():
    p, m = approximate_steady_state(P, +1), approximate_steady_state(P, -1)
    assert (m.u, m.psi_offset, m.a, m.velocity) == pytest.approx((-p.u, -p.psi_offset, p.a, -p.velocity))


def test_phi0_half_pi_matches_paper():
    s = steady_state(P, math.pi / 2, +1)
    assert s.u == pytest.approx(0.5, abs=0.01)
    assert s.a == pytest.approx(2.2, abs=0.06)
    assert s.velocity == pytest.approx(1.55, abs=0.03)
    assert s.stable


def test_phi0_pi_is_the_maximum_speed():
    phis = np.linspace(0.3, math.pi, 40)
    v = np.array([steady_state(P, f, +1).velocity for f in phis])
    assert np.all(np.diff(v) > 0)
    assert max_velocity(P) == pytest.approx(v[-1], rel=1e-10)


# ------------------------------------------------------------------ closed forms vs roots
@pytest.mark.parametrize("phi0", [0.4, 1.0, math.pi / 2, 2.5, math.pi])
@pytest.mark.parametrize("sign", [+1, -1])
def test_closed_forms_agree_with_root_of_25_27(phi0, sign):
    gamma = math.sin(phi0 / 2)
    detuning = sign * P.delta
    s = steady_state(P, phi0, sign)
    # residuals of the printed (25)-(27) vanish at the module's root
    assert np.max(np.abs(paper_residuals(s.u, s.psi, s.a, gamma, detuning))) < 1e-9
    np.testing.assert_allclose(
        steady_state_residuals(0.3, 1.0, 2.0, P, gamma, detuning),
        paper_residuals(0.3, 1.0, 2.0, gamma, detuning),
        rtol=1e-13,
    )
    # an independent generic solve of (25)-(27) from a rough start finds the same root
    guess = (sign * 0.3, sign * 1.2, 1.5)
    u, psi, a = solve_paper_system(gamma, detuning, guess)
    assert (u, a) == pytest.approx((s.u, s.a), abs=1e-8)
    assert math.remainder(psi - s.psi, 2 * math.pi) == pytest.approx(0.0, abs=1e-8)
    # the closed forms (28) and (29) reproduce gamma and a at that root
    assert float(gamma_squared_from_u(u, P)) == pytest.approx(gamma**2, rel=1e-9)
    assert float(amplitude_from_u(u, P, detuning)) == pytest.approx(a, rel=1e-9)


def test_printed_eq29_is_garbled():
    """Evidence for erratum 6: the printed (29) does not satisfy (27); the derived one does."""
    s = steady_state(P, math.pi, +1)
    u, al, be = s.u, P.alpha, P.beta
    p, w = math.asin(u), math.sqrt(1 - u * u)
    bracket = (2 + u * u) * (1 - u * u) * p + 2 * u * (1 - u * u) * w * p**3
    printed = (math.pi * be / (2 * al) * p - 2 * al / (math.pi * be) * bracket) / (
        P.delta * math.pi * SQ2 * (1 - u * u)
    )
    assert printed == pytest.approx(3.97, abs=0.01)  # far from the paper's a ~ 3.1
    assert abs(paper_residuals(u, s.psi, printed, 1.0, P.delta)[2]) > 1.0


# ------------------------------------------------------------------ symmetry, roots, stability
@pytest.mark.parametrize("phi0", [0.35, 1.2, math.pi / 2, 3.0, math.pi])
def test_detuning_sign_mirror_symmetry(phi0):
    plus, minus = steady_states(P, phi0, +1), steady_states(P, phi0, -1)
    assert len(plus) == len(minus) == 1
    (p,), (m,) = plus, minus
    assert (m.u, m.a, m.velocity, m.psi) == pytest.approx((-p.u, p.a, -p.velocity, -p.psi))
    assert p.stable and m.stable
    assert p.velocity > 0


def test_below_threshold_there_is_no_steady_motion():
    # (28) at u = 0 gives gamma^2 = 4 / (pi beta)^2: the smallest forcing with a steady state
    threshold = 2 / (math.pi * P.beta)
    assert min_forcing_gamma(P) == pytest.approx(threshold, rel=1e-12)
    phi_thr = 2 * math.asin(threshold)
    for phi0 in (0.0, 0.5 * phi_thr, 0.99 * phi_thr):
        assert steady_states(P, phi0, +1) == []
        with pytest.raises(ValueError, match="threshold"):
            steady_state(P, phi0, +1)
        assert steady_velocity(P, phi0, +1) == 0.0
    s = steady_state(P, 1.01 * phi_thr, +1)
    assert 0 < s.a < 0.1 and 0 < s.velocity < 0.01


def test_phase_shift_periodicity():
    a, b = steady_state(P, 1.0, +1), steady_state(P, 1.0 + 2 * math.pi, +1)
    assert (b.u, b.a, b.velocity) == pytest.approx((a.u, a.a, a.velocity))
    assert math.remainder(b.psi - a.psi - math.pi, 2 * math.pi) == pytest.approx(0, abs=1e-9)


def test_steady_state_is_an_equilibrium_of_the_ode():
    s = steady_state(P, 2.0, -1)
    f = averaged_rhs(0.0, [s.velocity, s.a, s.psi, 1.0], P, -P.delta, -P.delta)
    assert np.max(np.abs(f)) < 1e-12


# ------------------------------------------------------------------ the ODE
@pytest.mark.parametrize(
    "phi0, sign, start",
    [
        (math.pi, +1, {}),
        (math.pi / 2, -1, {}),
        (2.2, +1, {"V0": -5.0, "a0": 0.5, "psi0": 2.0}),  # starts with |u| > 1
        (math.pi, -1, {"V0": 0.0, "a0": 6.0, "psi0": 3.0}),
    ],
)
def test_long_integration_converges_to_stable_steady_state(phi0, sign, start):
    traj = integrate_averaged(P, phi0, sign, np.linspace(0, 3000, 31), **start)
    assert not traj.amplitude_collapsed
    s = steady_state(P, phi0, sign)
    assert traj.velocity[-1] == pytest.approx(s.velocity, abs=1e-6)
    assert traj.amplitude[-1] == pytest.approx(s.a, abs=1e-6)
    assert math.remainder(traj.psi[-1] - s.psi, 2 * math.pi) == pytest.approx(0, abs=1e-6)
    assert traj.chi[-1] == pytest.approx(phi0 / 2)


def test_integration_below_threshold_collapses():
    traj = integrate_averaged(P, 0.2, +1, np.linspace(0, 100, 11))
    assert traj.amplitude_collapsed and traj.collapse_time is not None


def test_unequal_rotor_speeds_drift_chi():
    traj = integrate_averaged(P, 1.0, +1, [0.0, 10.0], detunings=(1.0, 1.5), a0=2.0)
    assert traj.chi[-1] - traj.chi[0] == pytest.approx(P.eps * 0.5 / 2 * 10.0, rel=1e-8)


@settings(max_examples=25, deadline=None)
@given(
    u=st.floats(-1.6, 1.6),
    a=st.floats(0.2, 5.0),
    psi=st.floats(-math.pi, math.pi),
    chi=st.floats(-math.pi, math.pi),
    d1=st.floats(-2, 2),
    d2=st.floats(-2, 2),
)
def test_rhs_is_the_phi_average_of_eq13(u, a, psi, chi, d1, d2):
    V = SQ2 * a * u
    numeric = averaged_eq13(V, a, psi, chi, d1, d2)
    mine = averaged_rhs(0.0, [V, a, psi, chi], P, d1, d2)
    scale = P.eps * np.array([1.0, 1.0, 1.0 / a, 1.0]) * (1 + P.beta)
    assert np.all(np.abs(mine - numeric) <= 1e-4 * scale)


def test_cartesian_rhs_is_the_polar_rhs():
    """(V', p', q') of the Cartesian form = (V', a' cos psi - a psi' sin psi, ...) of averaged_rhs."""
    rng = np.random.default_rng(4)
    n = 200
    V, a = rng.uniform(-3, 3, n), rng.uniform(0.05, 5, n)
    psi, chi = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    d1, d2 = 0.7, -0.3
    dV, da, dpsi, _ = averaged_rhs(0.0, [V, a, psi, chi], P, d1, d2)
    mean_detuning = 0.5 * P.eps * (d1 + d2)
    cV, cp, cq = averaged_rhs_cartesian(
        V, a * np.cos(psi), a * np.sin(psi), chi, mean_detuning, P.eps, P.alpha, P.beta
    )
    np.testing.assert_allclose(cV, dV, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(cp, da * np.cos(psi) - a * dpsi * np.sin(psi), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(cq, da * np.sin(psi) + a * dpsi * np.cos(psi), rtol=1e-10, atol=1e-13)
    # bounded at a = 0: psi taken as 0
    zero = averaged_rhs_cartesian(0.5, 0.0, 0.0, 1.0, mean_detuning, P.eps, P.alpha, P.beta)
    assert all(np.isfinite(x) for x in zero)


def test_eq13_follows_from_eq6():
    """Independent check of the paper's (13): differentiate (12) along (6) at nu_i = sqrt 2."""
    rng = np.random.default_rng(0)
    eps, al, be = P.eps, P.alpha, P.beta
    for _ in range(20):
        V, a = rng.uniform(-3, 3), rng.uniform(0.3, 4)
        phi, xi1, xi2 = rng.uniform(-np.pi, np.pi, 3)
        x1, x2 = -a * math.cos(phi), a * math.cos(phi)
        v1, v2 = V + a * SQ2 * math.sin(phi), V - a * SQ2 * math.sin(phi)
        p1, p2 = phi + xi1, phi + xi2
        n1, n2 = 1 - 2 * al * math.sin(p1), 1 - 2 * al * math.sin(p2)
        acc1 = -(x1 - x2) + 2 * eps * be * math.cos(p1) - eps * n1 * np.sign(v1)
        acc2 = -(x2 - x1) + 2 * eps * be * math.cos(p2) - eps * n2 * np.sign(v2)
        y, ydot, yddot = x2 - x1, v2 - v1, acc2 - acc1
        dV = 0.5 * (acc1 + acc2)
        da = (y * ydot / 2 + ydot * yddot / 4) / (2 * a)  # a^2 = y^2/4 + ydot^2/8
        S, C = -ydot / (2 * SQ2), y / 2  # a sin(phi), a cos(phi)
        dphi = (C * (-yddot / (2 * SQ2)) - S * (ydot / 2)) / a**2
        dxi = SQ2 - dphi
        ref = eq13_rhs(phi, V, a, xi1, xi2, eps, al, be, 0.0, 0.0)
        assert (dV, da, dxi, dxi) == pytest.approx(tuple(float(r) for r in ref), abs=1e-12)


# ------------------------------------------------------------------ controls (inverse)
@settings(max_examples=60, deadline=None)
@given(frac=st.floats(1e-3, 0.999), sign=st.sampled_from([-1.0, 1.0]))
def test_controls_then_steady_state_is_identity(frac, sign):
    v = sign * frac * max_velocity(P)
    c = controls_for_velocity(P, v)
    assert not c.saturated
    assert 0 < c.phi0 < math.pi
    assert c.detuning_sign == (1 if v > 0 else -1)
    assert steady_state(P, c.phi0, c.detuning_sign).velocity == pytest.approx(v, rel=1e-8)


def test_controls_vectorized_and_saturation():
    vmax = max_velocity(P)
    assert vmax == pytest.approx(steady_state(P, math.pi, +1).velocity, rel=1e-10)
    v = np.array([-10.0, -vmax, -1.0, 0.0, 0.5, 2.0, vmax * 1.5])
    c = controls_for_velocity(P, v)
    assert isinstance(c, Controls)
    assert c.phi0.shape == v.shape
    np.testing.assert_array_equal(c.saturated, [True, True, False, False, False, False, True])
    np.testing.assert_array_equal(c.detuning_sign, [-1, -1, -1, 1, 1, 1, 1])
    assert c.phi0[0] == c.phi0[-1] == math.pi
    assert c.phi0[3] == 0.0  # v = 0: no forcing of the spring mode, robot at rest
    got = steady_velocity(P, c.phi0, 1) * c.detuning_sign
    np.testing.assert_allclose(got, np.clip(v, -vmax, vmax), rtol=1e-9, atol=1e-12)
    # phi0 increases with the target speed
    cs = controls_for_velocity(P, np.linspace(0.01, 0.99, 50) * vmax)
    assert np.all(np.diff(cs.phi0) > 0)


def test_steady_velocity_matches_steady_state():
    phis = np.array([0.4, 1.0, 2.0, 3.0, math.pi])
    v = steady_velocity(P, phis, -1)
    ref = [steady_state(P, f, -1).velocity for f in phis]
    np.testing.assert_allclose(v, ref, rtol=1e-9)


def test_speed_scales_inversely_with_detuning():
    # (29): a is proportional to 1/Delta while u does not depend on Delta
    s1 = steady_state(P, 2.0, +1)
    s2 = steady_state(P.replace(delta=0.5), 2.0, +1)
    assert s2.u == pytest.approx(s1.u) and s2.a == pytest.approx(2 * s1.a)


# ------------------------------------------------------------------ validation
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_bad_targets_raise(bad):
    with pytest.raises(ValueError, match="v_target"):
        controls_for_velocity(P, bad)
    with pytest.raises(ValueError, match="v_target"):
        controls_for_velocity(P, np.array([1.0, bad]))


@pytest.mark.parametrize("bad", [math.nan, math.inf, "pi", None])
def test_bad_phase_raises(bad):
    with pytest.raises(ValueError, match="phi0"):
        steady_states(P, bad, +1)
    with pytest.raises(ValueError, match="phi0"):
        steady_state(P, bad, +1)
    with pytest.raises(ValueError, match="phi0"):
        integrate_averaged(P, bad, +1, [0.0, 1.0])


@pytest.mark.parametrize("bad", [0, 2, -0.5, math.nan, "+"])
def test_bad_detuning_sign_raises(bad):
    with pytest.raises(ValueError, match="detuning_sign"):
        steady_states(P, 1.0, bad)
    with pytest.raises(ValueError, match="detuning_sign"):
        approximate_steady_state(P, bad)
    with pytest.raises(ValueError, match="detuning_sign"):
        integrate_averaged(P, 1.0, bad, [0.0, 1.0])


def test_bad_integration_inputs_raise():
    with pytest.raises(ValueError, match="t_eval"):
        integrate_averaged(P, 1.0, 1, [1.0, 0.5])
    with pytest.raises(ValueError, match="a0"):
        integrate_averaged(P, 1.0, 1, [0.0, 1.0], a0=0.0)


def test_steady_state_dataclass_is_frozen():
    s = steady_state(P, 1.0, 1)
    assert isinstance(s, SteadyState)
    with pytest.raises(AttributeError):
        s.u = 0.0  # type: ignore[misc]
