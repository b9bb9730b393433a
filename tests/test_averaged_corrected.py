"""Tests of the corrected averaged model (issue 23) against independent references.

References: quadrature of the exact equations' forces (for the closed-form friction averages),
the paper's averaged equations (the model's limit), the packaged exact steady map of the
prototype, the exact integrator run here, and ``tests/data/corrected_reference.json`` (the exact
plant at the 16 corners of the randomisation box, written by
``scripts/make_corrected_reference.py``; a slow test re-measures it).  No expected value comes
from the model under test.

Targets of the issue: steady velocity within 0.03 v_top of the exact map for phi0 in [0.3, pi],
both signs, nominal and every corner; steady amplitude within 5 %; transient amplitude within
15 %.  Where a target is missed (amplitude at small phi0 in the heavy-friction corners; nodes
where the exact plant sticks for a large part of the period), the measured miss is pinned.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import PROTOTYPE

from vibrobot_env import VibroParams, simulate
from vibrobot_env.averaged import integrate_averaged, steady_velocity
from vibrobot_env.averaged_corrected import (
    corrected_branch,
    corrected_controls_for_velocity,
    corrected_rhs,
    corrected_rhs_cartesian,
    corrected_start_state,
    corrected_steady_state,
    corrected_steady_velocity,
    drift_velocity,
    integrate_corrected,
    sign_harmonics,
)
from vibrobot_env.averaged_ode import averaged_rhs
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.harmonic_balance import harmonic_balance_steady_state

P = PROTOTYPE
ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "tests" / "data" / "corrected_reference.json"
#: Fraction of v_top, the issue's velocity tolerance.
V_TOL = 0.03
#: A reference node where a body of the exact plant sticks for more than this fraction of the
#: time is in the strong stick-slip regime, which the stick-free model may not resolve.
STICKY = 0.15


def load_reference() -> dict:
    return json.loads(REFERENCE.read_text())["plants"]


def v_top(entry: dict) -> float:
    return max(abs(v) for s in ("+1", "-1") for v in entry[s]["velocity"])


def model_at_nodes(params: VibroParams, phis: list[float], sign: int) -> np.ndarray:
    """(V, a, psi) of the corrected steady state per node; NaN where there is none."""
    out = []
    for f in phis:
        try:
            st = corrected_steady_state(params, f, sign)
            out.append((st.velocity, st.amplitude, st.psi))
        except ValueError:
            out.append((math.nan,) * 3)
    return np.array(out).T


# ------------------------------------------------------------------ the closed forms
def test_sign_harmonics_match_quadrature():
    theta = np.linspace(0.0, 2 * math.pi, 100_000, endpoint=False)
    rng = np.random.default_rng(1)
    for V, P_, Q in [*rng.normal(size=(6, 3)), (0.3, 0.0, 0.0), (2.0, 0.5, -0.3), (-0.1, 0.2, 0.05)]:
        s = np.sign(V + P_ * np.sin(theta) + Q * np.cos(theta))
        s0, s1, s2 = sign_harmonics(V, P_, Q)
        assert float(s0) == pytest.approx(s.mean(), abs=5e-5)
        assert complex(s1) == pytest.approx((s * np.exp(-1j * theta)).mean(), abs=5e-5)
        assert complex(s2) == pytest.approx((s * np.exp(-2j * theta)).mean(), abs=5e-5)


def direct_average(params, V, a, psi, phi0, sign, n=200_000):
    """The slow rates by quadrature of eqs. (6) over one rotor period, by variation of constants
    in the basis of the true rotor speed (no closed forms): ``y = a cos(phi)``,
    ``y' = -a nu sin(phi)``, ``phi = theta - psi``, ``a' = -<G sin phi>/nu``,
    ``psi' = <G cos phi>/(a nu)``, ``G = y'' + nu^2 y``; ``X' = V + eps beta nu cos(chi) sin(theta)``."""
    eps, al, be = params.eps, params.alpha, params.beta
    nu = params.rotor_speed(sign)
    chi = phi0 / 2
    th = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    phi1, phi2 = th - chi, th + chi
    ph = th - psi
    y, yd = a * np.cos(ph), -a * nu * np.sin(ph)
    Xd = V + eps * be * nu * math.cos(chi) * np.sin(th)
    r1 = -eps * (1 - al * nu**2 * np.sin(phi1)) * np.sign(Xd - yd)
    r2 = -eps * (1 - al * nu**2 * np.sin(phi2)) * np.sign(Xd + yd)
    # y'' + 2y = (eps beta nu^2 / 2)(cos phi2 - cos phi1) + (r2 - r1)/2
    G = (nu**2 - 2) * y + 0.5 * eps * be * nu**2 * (np.cos(phi2) - np.cos(phi1)) + 0.5 * (r2 - r1)
    return np.array(
        [np.mean(0.5 * (r1 + r2)), -np.mean(G * np.sin(ph)) / nu, np.mean(G * np.cos(ph)) / (a * nu)]
    )


@pytest.mark.parametrize(
    "state, phi0, sign",
    [
        ((1.0, 1.5, 1.3), 1.0, 1),
        ((-0.8, 2.0, -1.2), 2.5, -1),
        ((0.2, 0.3, 0.4), 0.5, 1),
        ((0.05, 0.1, 2.0), 3.0, -1),
    ],
)
def test_rhs_is_the_period_average_of_the_exact_forces(state, phi0, sign):
    expected = direct_average(P, *state, phi0, sign)
    got = corrected_rhs(P, state, phi0, sign)
    np.testing.assert_allclose(got, expected, atol=1e-5 * P.eps / min(1.0, state[1]))


def test_paper_equations_are_the_limit_without_ripple_and_with_nu_sqrt2():
    rng = np.random.default_rng(2)
    for _ in range(20):
        V, a, psi, chi = rng.normal(0, 1), rng.uniform(0.2, 4), rng.uniform(-3, 3), rng.uniform(0, 1.6)
        sign = int(rng.choice([-1, 1]))
        d = sign * P.delta
        expected = averaged_rhs(0.0, (V, a, psi, chi), P, d, d)[:3]
        got = corrected_rhs(P, (V, a, psi), 2 * chi, sign, rotor_ripple=False, true_rotor_speed=False)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-15)


def test_scalar_and_batched_right_hand_sides_agree():
    rng = np.random.default_rng(3)
    states = np.stack([rng.normal(0, 1, 50), rng.normal(0, 1, 50), rng.normal(0, 1, 50)])
    states[:, 0] = (0.0, 0.0, 0.0)  # the rest start, R = 0 for both bodies at phi0 = pi
    for phi0, sign in ((math.pi, 1), (0.7, -1)):
        batch = corrected_rhs_cartesian(P, states, phi0, sign)
        one = np.stack([corrected_rhs_cartesian(P, states[:, k], phi0, sign) for k in range(50)], axis=1)
        np.testing.assert_allclose(batch, one, rtol=1e-13, atol=1e-16)


# -------------------------------------------------------------- steady states, nominal
def test_nominal_steady_velocity_within_target_of_the_exact_map():
    m = exact_velocity_map()
    g = m.phi0_grid[m.phi0_grid >= 0.3]
    top = max(abs(m.v_max), abs(m.v_min))
    for sign in (1, -1):
        exact = m.velocity(g, sign)
        err = np.abs(corrected_steady_velocity(P, g, sign) - exact) / top
        assert err.max() < V_TOL, (sign, err.max(), g[err.argmax()])
        assert err.max() < 0.01  # measured: 0.0072 (+1), 0.0050 (-1), both at phi0 ~ 0.3
        # the paper's model misses the same target (so this comparison can fail)
        some = g[:: max(1, g.size // 6)]
        paper = np.array([steady_velocity(P, f, sign) for f in some])
        assert (np.abs(paper - m.velocity(some, sign)) / top).max() > 0.1


def test_interpolated_velocity_matches_the_solver():
    phis = np.linspace(0.3, math.pi, 9)
    for sign in (1, -1):
        direct = [corrected_steady_state(P, f, sign).velocity for f in phis]
        np.testing.assert_allclose(corrected_steady_velocity(P, phis, sign), direct, atol=1e-4)


def test_nominal_amplitude_and_phase_of_the_steady_motion():
    ref = load_reference()["nominal"]
    phis = np.array(ref["phi0"])
    for s in ("+1", "-1"):
        V, a, psi = model_at_nodes(P, ref["phi0"], int(s))
        rel = np.abs(a / np.array(ref[s]["amplitude"]) - 1.0)
        assert rel[phis >= 0.4].max() < 0.05, rel  # measured <= 0.04
        assert rel.max() < 0.10  # phi0 = 0.3: 9.7 % (+1), 7.8 % (-1): target missed there
        dpsi = np.abs(np.angle(np.exp(1j * (psi - np.array(ref[s]["psi"])))))
        assert dpsi.max() < 0.03, dpsi


def test_drift_at_phi0_zero_matches_the_exact_map():
    m = exact_velocity_map()
    br = corrected_branch(P)
    for sign in (1, -1):
        drift = drift_velocity(P, sign)
        assert drift == pytest.approx(br.velocity[br.row(sign), 0], abs=1e-9)
        assert abs(drift - m.velocity(0.0, sign)) < V_TOL * m.v_max  # 0.222 vs 0.208, 0.190 vs 0.176
    assert steady_velocity(P, 0.0, 1) == 0.0  # the paper's model has no drift


def test_psi_and_symmetries_of_the_phase_shift():
    a = corrected_steady_state(P, 1.0, 1)
    b = corrected_steady_state(P, -1.0, 1)
    c = corrected_steady_state(P, 1.0 + 2 * math.pi, 1)
    for other in (b, c):
        assert other.velocity == pytest.approx(a.velocity, abs=1e-10)
        assert other.amplitude == pytest.approx(a.amplitude, abs=1e-10)
        assert abs(np.angle(np.exp(1j * (other.psi - a.psi - math.pi)))) < 1e-8
    assert a.stable and a.residual < 1e-12


# ---------------------------------------------------------------------------- corners
FAST_CORNERS = (
    "corner eps=0.042 alpha=0.38 beta=3.5 delta=0.8",
    "corner eps=0.063 alpha=0.45 beta=3.5 delta=1.2",
    "corner eps=0.063 alpha=0.38 beta=5.3 delta=1.2",
    "corner eps=0.042 alpha=0.45 beta=5.3 delta=0.8",
)


def check_corner(name: str, entry: dict) -> None:
    params = VibroParams(**entry["params"])
    phis = np.array(entry["phi0"])
    top = v_top(entry)
    for s in ("+1", "-1"):
        ref = entry[s]
        assert ref["converged"]
        V, a, _ = model_at_nodes(params, entry["phi0"], int(s))
        regular = np.isfinite(V)
        sticky = np.array(ref["stuck_fraction"]) > STICKY
        # no regular steady state only where the exact plant sticks a lot (phi0 <= 0.35 here)
        assert np.all(regular | sticky), (name, s, phis[~regular])
        assert np.all(regular[phis >= 0.4]), (name, s)
        err = np.abs(V - np.array(ref["velocity"]))[regular] / top
        assert err.max() < V_TOL, (name, s, err.max())  # measured <= 0.0147 over all corners
        rel = np.abs(a / np.array(ref["amplitude"]) - 1.0)
        assert np.nanmax(rel[phis >= 0.8]) < 0.05, (name, s, rel)  # measured <= 0.037
        assert np.nanmax(rel[phis >= 0.5]) < 0.065  # measured <= 0.061: target missed by 1.1 %
        assert np.nanmax(rel) < 0.26  # phi0 = 0.3, heavy friction: 25 % (target missed)


@pytest.mark.parametrize("name", FAST_CORNERS)
def test_corner_steady_states_against_the_exact_plant(name):
    check_corner(name, load_reference()[name])


@pytest.mark.slow
def test_all_sixteen_corners_against_the_exact_plant():
    ref = load_reference()
    corners = [k for k in ref if k.startswith("corner")]
    assert len(corners) == 16
    for name in corners:
        check_corner(name, ref[name])


@pytest.mark.slow
def test_reference_table_is_reproduced_by_its_script():
    spec = importlib.util.spec_from_file_location(
        "make_ref", ROOT / "scripts" / "make_corrected_reference.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    stored = load_reference()
    names = dict(mod.plants())
    for name in ("nominal", FAST_CORNERS[1]):
        fresh = mod.measure(names[name])
        for s in ("+1", "-1"):
            for key in ("velocity", "amplitude", "psi"):
                np.testing.assert_allclose(fresh[s][key], stored[name][s][key], rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------------- transients
def exact_amplitude_envelope(params, phi0, sign, n_periods=250, per=32):
    """Per-period first-harmonic amplitude of y = (x2-x1)/2 from rest (exact integrator)."""
    nu = params.rotor_speed(sign)
    T = 2 * math.pi / nu
    t = np.arange(n_periods * per + 1) * T / per
    tr = simulate(params, phi0, sign, t)
    y = 0.5 * (tr.x2 - tr.x1)[:-1]
    th = nu * t[:-1] + 0.5 * phi0
    c = 2 * (y * np.cos(th)).reshape(n_periods, per).mean(axis=1)
    s = 2 * (y * np.sin(th)).reshape(n_periods, per).mean(axis=1)
    return (np.arange(n_periods) + 0.5) * T, np.hypot(c, s)


@pytest.mark.parametrize("phi0, sign", [(math.pi, 1), (math.pi, -1), (1.0, 1), (0.5, -1)])
def test_amplitude_growth_from_rest(phi0, sign):
    t, exact = exact_amplitude_envelope(P, phi0, sign)
    model = integrate_corrected(P, phi0, sign, t).amplitude
    grown = exact > 0.2 * exact.max()
    rel = np.abs(model - exact)[grown] / exact[grown]
    assert rel.max() < 0.15, rel.max()  # measured <= 0.092
    if phi0 < 1.5:  # the paper's model misses it here (so the comparison can fail)
        paper = integrate_averaged(P, phi0, sign, t).amplitude
        assert (np.abs(paper - exact)[grown] / exact[grown]).max() > 0.15


def test_slow_dynamics_from_rest_reach_the_steady_state():
    x0 = corrected_start_state(P, math.pi / 2, -1)
    assert x0[1] == x0[2] == 0.0
    assert x0[0] == pytest.approx(-0.5 * P.eps * P.beta * P.rotor_speed(-1))
    tr = integrate_corrected(P, math.pi / 2, -1, [0.0, 1500.0, 3000.0])
    st = corrected_steady_state(P, math.pi / 2, -1)
    assert tr.velocity[-1] == pytest.approx(st.velocity, abs=1e-4)
    assert tr.amplitude[-1] == pytest.approx(st.amplitude, abs=1e-4)
    assert tr.psi[-1] == pytest.approx(st.psi, abs=1e-4)


def test_transient_stops_where_a_body_stands_still():
    corner = VibroParams(eps=0.042, alpha=0.38, beta=3.5, delta=0.8)  # exact: stuck 72 % at 0.3
    tr = integrate_corrected(corner, 0.3, -1, np.linspace(0.0, 3000.0, 31))
    assert tr.body_stuck and tr.stuck_time is not None and tr.stuck_time < 3000.0
    assert tr.t[-1] <= tr.stuck_time
    for phi0, sign in ((0.3, 1), (0.3, -1), (1.0, -1)):
        assert not integrate_corrected(P, phi0, sign, [0.0, 3000.0]).body_stuck


# ---------------------------------------------------------------------------- inverse
def test_inverse_controls_hit_the_target_on_the_exact_map():
    m = exact_velocity_map()
    top = m.v_max
    targets = np.concatenate([np.linspace(-2.3, -0.1, 12), np.linspace(0.3, 3.05, 12)])
    ctl = corrected_controls_for_velocity(P, targets)
    assert not np.any(ctl.saturated)
    np.testing.assert_allclose(corrected_steady_velocity(P, ctl.phi0, ctl.detuning_sign), targets, atol=1e-9)
    exact = m.velocity(ctl.phi0, ctl.detuning_sign)
    assert np.max(np.abs(exact - targets)) / top < V_TOL
    assert np.all(ctl.detuning_sign == np.where(targets > 0, 1, -1))


def test_inverse_saturates_beyond_the_model_range():
    br = corrected_branch(P)
    ctl = corrected_controls_for_velocity(P, [10.0, -10.0])
    assert list(ctl.saturated) == [True, True]
    assert ctl.phi0[0] == pytest.approx(math.pi) and ctl.detuning_sign[0] == 1
    assert ctl.phi0[1] == pytest.approx(math.pi) and ctl.detuning_sign[1] == -1
    one = corrected_controls_for_velocity(P, 1.0)
    assert isinstance(one.phi0, float) and isinstance(one.detuning_sign, int)
    assert float(np.nanmax(br.velocity)) == pytest.approx(3.1294, abs=1e-3)


# ------------------------------------------------------------------------ bad inputs
def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="detuning_sign"):
        corrected_steady_state(P, 1.0, 0)
    with pytest.raises(ValueError, match="phi0"):
        corrected_rhs(P, (0.0, 1.0, 0.0), math.nan, 1)
    with pytest.raises(ValueError, match="v_target"):
        corrected_controls_for_velocity(P, [1.0, math.inf])
    with pytest.raises(ValueError, match="detuning_sign"):
        corrected_steady_velocity(P, 1.0, 2)
    with pytest.raises(ValueError, match="state0"):
        integrate_corrected(P, 1.0, 1, [0.0, 1.0], state0=(0.0, 1.0))


# ------------------------------------------------------------ multi-harmonic refinement
def check_harmonic_balance(entry: dict, max_phi0: float = math.pi) -> None:
    params = VibroParams(**entry["params"])
    top = v_top(entry)
    for s in ("+1", "-1"):
        ref = entry[s]
        for k, phi0 in enumerate(entry["phi0"]):
            if phi0 > max_phi0:
                continue
            try:
                hb = harmonic_balance_steady_state(params, phi0, int(s))
            except ValueError:
                assert ref["stuck_fraction"][k] > STICKY, (s, phi0)  # only where a body sticks
                continue
            assert abs(hb.velocity - ref["velocity"][k]) / top < 0.005, (s, phi0)  # measured <= 0.0031
            assert abs(hb.amplitude / ref["amplitude"][k] - 1.0) < 0.05, (s, phi0)  # measured <= 3.2 %
            assert abs(np.angle(np.exp(1j * (hb.psi - ref["psi"][k])))) < 0.01, (s, phi0)


@pytest.mark.parametrize("name", ["nominal", "corner eps=0.063 alpha=0.45 beta=3.5 delta=1.2"])
def test_harmonic_balance_meets_the_amplitude_target(name):
    # the small phase shifts, where the first-harmonic model misses (all of them: -m slow)
    check_harmonic_balance(load_reference()[name], max_phi0=0.6)


@pytest.mark.slow
def test_harmonic_balance_at_all_corners():
    for entry in load_reference().values():
        check_harmonic_balance(entry)


def test_harmonic_balance_with_one_harmonic_is_the_first_harmonic_model():
    for phi0, sign in ((0.5, 1), (2.0, -1)):
        first = corrected_steady_state(P, phi0, sign)
        hb = harmonic_balance_steady_state(P, phi0, sign, harmonics=1, samples=4096)
        # differences: quadrature, and the friction's own first harmonic in the X ripple
        assert hb.velocity == pytest.approx(first.velocity, abs=2e-3)
        assert hb.amplitude == pytest.approx(first.amplitude, rel=3e-3)


def test_harmonic_balance_bad_inputs():
    with pytest.raises(ValueError, match="harmonics"):
        harmonic_balance_steady_state(P, 1.0, 1, harmonics=0)
    with pytest.raises(ValueError, match="samples"):
        harmonic_balance_steady_state(P, 1.0, 1, harmonics=5, samples=10)
    with pytest.raises(ValueError, match="detuning_sign"):
        harmonic_balance_steady_state(P, 1.0, 3)
