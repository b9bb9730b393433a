"""The fast closed-form core ``vibrobot_env.dynamics`` against the independent reference
integrator of ``tests/reference_solver.py`` (DOP853 + terminal events, own stick/slip logic).

Part 1 validates the reference on its own (closed-form solutions, stick condition, event
location, convergence in the tolerance).  Part 2 compares the core's ``simulate`` and
``advance`` with it.

Accuracy budget: at rtol = 1e-11 the reference agrees with itself at rtol = 1e-13 to about
2e-9 in X and velocities over t in [0, 1000] (measured), and the core agrees with the
reference to the same level.  The comparison tolerance ``TOL = 1e-7`` (relative to 1 + |X|)
therefore leaves a safety factor of ~50 while still being 10x tighter than the 1e-6 target.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from reference_solver import (
    ReferenceSolverError,
    body_forces,
    reference_advance,
    reference_simulate,
)

from vibrobot_env.params import SQRT2, VibroParams

TOL = 1e-7  # core vs reference, relative to (1 + |value|)

# ------------------------------------------------------------------------- parameter sets
PARAMS = {
    # the paper's prototype, eq. (36)
    "proto": VibroParams.prototype(),
    # strong friction, weak forcing: long stick phases (body 2 stuck ~60 % of the time for
    # detuning -1, phi0 = 2)
    "sticky": VibroParams(eps=0.5, alpha=0.2, beta=1.0, delta=0.5),
    # even weaker forcing: stick phases every period for +1; never leaves rest for -1
    "sticky2": VibroParams(eps=0.5, alpha=0.2, beta=0.6, delta=0.5),
    # small friction, alpha nu^2 ~ 0.95 (close to lift-off), large detuning
    "light": VibroParams(eps=0.02, alpha=0.45, beta=8.0, delta=2.0),
    # strong forcing, small alpha, large detuning
    "heavy": VibroParams(eps=0.2, alpha=0.1, beta=10.0, delta=3.0),
    "mid": VibroParams(eps=0.3, alpha=0.3, beta=2.0, delta=1.0),
    # alpha nu^2 = 1 exactly at the faster speed: the normal force touches 0 once a period
    "liftoff": VibroParams(eps=0.1, alpha=1.0 / (SQRT2 + 0.1) ** 2, beta=3.0, delta=1.0),
    # nu = sqrt(2) - 0.4 ~ 1.014: close to the natural frequency 1 of a one-body-stuck mode
    "near1": VibroParams(eps=0.4, alpha=0.2, beta=1.5, delta=1.0),
    # nu - 1 = -2e-6 for detuning -1: almost resonant one-body-stuck segments
    "res1": VibroParams(eps=0.4, alpha=0.2, beta=1.5, delta=(SQRT2 - 1.0 - 2e-6) / 0.4),
    # eps delta = 2e-6: both rotors almost at the natural frequency sqrt(2)
    "res2": VibroParams(eps=0.05, alpha=0.4, beta=4.0, delta=2e-6 / 0.05),
    # forcing below the friction limit at all times: never moves
    "stuck": VibroParams(eps=0.5, alpha=0.1, beta=0.1, delta=1.0),
}

PHI0S = (0.0, math.pi / 2, math.pi, 2.0, 4.0)
T_END, DT = 1000.0, 0.5

DEFAULT_CASES = [
    ("proto", +1, math.pi / 2),
    ("proto", -1, math.pi),
    ("sticky", -1, 2.0),
    ("sticky2", +1, 2.0),
    ("light", +1, 2.0),
    ("heavy", -1, math.pi / 2),
    ("liftoff", -1, math.pi / 2),
    ("stuck", +1, math.pi),
]
SLOW_CASES = [
    (name, sign, phi0)
    for name in PARAMS
    for sign in (+1, -1)
    for phi0 in PHI0S
    if (name, sign, phi0) not in DEFAULT_CASES
]


def _case_id(case) -> str:
    name, sign, phi0 = case
    return f"{name}-{'p' if sign > 0 else 'm'}-phi{phi0:.3g}"


@pytest.fixture(scope="module")
def dyn():
    return pytest.importorskip("vibrobot_env.dynamics")


@cache
def _reference(name: str, sign: int, phi0: float, t_end: float = T_END, dt: float = DT):
    p = PARAMS[name]
    nu = p.rotor_speed(sign)
    t = np.arange(0.0, t_end + 0.5 * dt, dt)
    return reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, phi0, t)


def _n_switches(events) -> int:
    """Mode switches; a departure from rest at t = 0 that the state's modes already encode
    (kind "start") is not one."""
    return sum(1 for _, _, kind in events if kind != "start")


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


# =================================================================== 1. reference alone
def _closed_form_sliding(eps, alpha, beta, nu, phi_0, modes, t, x0, v0):
    """Exact solution while both bodies slide with fixed directions ``modes`` (no switch).

    Then ``x_i'' = (spring) + F_i(t)`` with the known forcing
    ``F_i = eps beta nu_i^2 cos(phi_i) - eps m_i (1 - alpha nu_i^2 sin(phi_i))``, so
    ``X = (x1 + x2)/2`` is integrated twice and ``d = x2 - x1`` solves ``d'' + 2 d = F2 - F1``.
    """
    t = np.asarray(t, dtype=float)
    X = 0.5 * (x0[0] + x0[1]) + 0.5 * (v0[0] + v0[1]) * t
    V = 0.5 * (v0[0] + v0[1]) + 0.0 * t
    terms = []  # F_i = c + C cos(w t) + S sin(w t)
    for i in range(2):
        w, p, m = nu[i], phi_0[i], modes[i]
        A, b = eps * beta * w * w, alpha * w * w
        c = -eps * m
        C = A * math.cos(p) + eps * m * b * math.sin(p)
        S = -A * math.sin(p) + eps * m * b * math.cos(p)
        terms.append((w, c, C, S))
        X = X + 0.5 * (c * t * t / 2 + C * (1 - np.cos(w * t)) / w**2 + S * (t / w - np.sin(w * t) / w**2))
        V = V + 0.5 * (c * t + C * np.sin(w * t) / w + S * (1 - np.cos(w * t)) / w)

    def particular(tt):
        val = 0.0 * tt + (terms[1][1] - terms[0][1]) / 2
        der = 0.0 * tt
        for sg, (w, _, C, S) in zip((-1.0, 1.0), terms, strict=True):
            val = val + sg * (C * np.cos(w * tt) + S * np.sin(w * tt)) / (2 - w * w)
            der = der + sg * w * (-C * np.sin(w * tt) + S * np.cos(w * tt)) / (2 - w * w)
        return val, der

    p0, q0 = particular(np.array(0.0))
    P = (x0[1] - x0[0]) - p0
    Q = ((v0[1] - v0[0]) - q0) / SQRT2
    dp, ddp = particular(t)
    d = P * np.cos(SQRT2 * t) + Q * np.sin(SQRT2 * t) + dp
    dd = SQRT2 * (-P * np.sin(SQRT2 * t) + Q * np.cos(SQRT2 * t)) + ddp
    return X - d / 2, X + d / 2, V - dd / 2, V + dd / 2


@pytest.mark.parametrize(
    ("nu", "phi_0", "v0"),
    [
        ((1.2, 1.3), (0.4, 2.5), (3.0, 3.0)),
        ((1.2, 1.3), (0.4, 2.5), (-3.0, -2.5)),
        ((0.9, 1.6), (1.0, 5.0), (4.0, 3.5)),
    ],
)
def test_reference_matches_closed_form_while_sliding(nu, phi_0, v0):
    """Fast initial velocities keep both bodies sliding one way: compare with the closed form
    (this exercises friction with the modulated normal force, spring and unequal speeds)."""
    eps, alpha, beta = 0.05, 0.3, 3.0
    x0 = (0.1, -0.2)
    t = np.linspace(0.0, 30.0, 301)
    ref = reference_simulate(eps, alpha, beta, *nu, *phi_0, t, x0=x0, v0=v0, rtol=1e-13, atol=1e-14)
    assert ref["events"] == []
    modes = (int(np.sign(v0[0])), int(np.sign(v0[1])))
    assert np.all(ref["mode1"] == modes[0]) and np.all(ref["mode2"] == modes[1])
    exact = _closed_form_sliding(eps, alpha, beta, nu, phi_0, modes, t, x0, v0)
    for key, val in zip(("x1", "x2", "v1", "v2"), exact, strict=True):
        np.testing.assert_allclose(ref[key], val, rtol=0, atol=5e-11, err_msg=key)
    # the default tolerance is still accurate to ~1e-10 here
    ref11 = reference_simulate(eps, alpha, beta, *nu, *phi_0, t, x0=x0, v0=v0)
    np.testing.assert_allclose(ref11["x1"], exact[0], rtol=0, atol=1e-9)


def test_reference_weak_forcing_stays_stuck():
    """|f_i| = eps beta nu^2 |cos| < eps n_i at all times: bodies never leave rest."""
    p = PARAMS["stuck"]
    nu = p.rotor_speed(+1)
    assert p.eps * p.beta * nu**2 < p.eps * (1 - p.alpha * nu**2)
    t = np.linspace(0.0, 100.0, 1001)
    ref = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, 1.0, t)
    assert ref["events"] == []
    for key in ("x1", "x2", "v1", "v2"):
        assert np.all(ref[key] == 0.0), key
    assert np.all(ref["mode1"] == 0) and np.all(ref["mode2"] == 0)
    np.testing.assert_allclose(ref["stuck_time"], [100.0, 100.0], rtol=1e-14)


def test_reference_first_departure_time_is_exact():
    """From rest both bodies stay at the origin until the first |f_i| = eps n_i, which is a
    root of a known function of t (x = 0): compare the first event time to ~1e-12."""
    eps, alpha, beta, nu = 0.5, 0.2, 0.6, 1.5
    phi_0 = (1.4, 1.75)
    assert all(
        abs(eps * beta * nu**2 * math.cos(p)) < eps * (1 - alpha * nu**2 * math.sin(p)) for p in phi_0
    )  # both start stuck

    def margin(t):  # min over bodies of eps n_i - |f_i| with x1 = x2 = 0
        f1, f2, en1, en2 = body_forces(eps, alpha, beta, (nu, nu), phi_0, t, 0.0, 0.0)
        return np.minimum(en1 - np.abs(f1), en2 - np.abs(f2))

    grid = np.linspace(0.0, 10.0, 100_001)
    j = int(np.flatnonzero(margin(grid) < 0)[0])
    from scipy.optimize import brentq

    t_star = brentq(margin, grid[j - 1], grid[j], xtol=1e-15, rtol=1e-15)
    ref = reference_simulate(eps, alpha, beta, nu, nu, *phi_0, [0.0, t_star + 1.0])
    t_ev, body, kind = ref["events"][0]
    assert kind == "depart"
    assert abs(t_ev - t_star) < 1e-12
    f1, f2, en1, en2 = body_forces(eps, alpha, beta, (nu, nu), phi_0, t_star, 0.0, 0.0)
    assert body == (1 if en1 - abs(f1) < en2 - abs(f2) else 2)


@pytest.mark.parametrize(("name", "sign", "phi0"), [("sticky", -1, 2.0), ("proto", 1, 2.0)])
def test_reference_event_functions_vanish_at_events(name, sign, phi0):
    """At each event the event function, evaluated on the state there, is ~0 (<= 1e-12)."""
    p = PARAMS[name]
    nu = p.rotor_speed(sign)
    ref = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, phi0, [0.0, 200.0])
    events, states = ref["events"], ref["event_states"]
    assert len(events) == states.shape[0] > 50
    assert ref["n_grid_events"] == 0
    kinds = {kind for _, _, kind in events}
    assert "reverse" in kinds
    if name == "sticky":
        assert {"stick", "depart"} <= kinds
    for (t_ev, body, kind), y in zip(events, states, strict=True):
        i = body - 1
        if kind in ("stick", "reverse", "pass"):
            assert abs(y[2 + i]) <= 1e-12, (t_ev, body, kind, y)
        elif kind == "depart":
            f1, f2, en1, en2 = body_forces(p.eps, p.alpha, p.beta, (nu, nu), (0.0, phi0), t_ev, y[0], y[1])
            f, en = (f1, en1) if i == 0 else (f2, en2)
            assert abs(abs(f) - en) <= 1e-12, (t_ev, body, kind, f, en)
    times = [t_ev for t_ev, _, _ in events]
    assert np.all(np.diff(times) >= 0.0)


@pytest.mark.parametrize(("name", "sign", "phi0"), [("sticky", -1, 2.0), ("proto", 1, math.pi)])
def test_reference_converges_with_tolerance(name, sign, phi0):
    """rtol 1e-11 vs 1e-13: same event sequence, event times within 1e-9, states within 1e-8."""
    p = PARAMS[name]
    nu = p.rotor_speed(sign)
    t = np.arange(0.0, 200.25, 0.25)
    a = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, phi0, t)
    b = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, phi0, t, rtol=1e-13, atol=1e-14)
    assert [(bd, k) for _, bd, k in a["events"]] == [(bd, k) for _, bd, k in b["events"]]
    dt_ev = np.abs(np.array([e[0] for e in a["events"]]) - np.array([e[0] for e in b["events"]]))
    assert dt_ev.max() < 1e-9
    for key in ("x1", "x2", "v1", "v2"):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-8, err_msg=key)


def test_reference_symmetric_start_keeps_bodies_together():
    """phi0 = 0 and equal bodies: x1 = x2 for all t; the switches of both bodies coincide
    and must be resolved together (simultaneous events)."""
    p = PARAMS["sticky"]
    nu = p.rotor_speed(+1)
    t = np.arange(0.0, 200.0, 0.1)
    ref = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, 0.0, t)
    assert len(ref["events"]) > 50
    np.testing.assert_allclose(ref["x1"], ref["x2"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref["v1"], ref["v2"], rtol=0, atol=1e-9)
    assert np.mean(ref["mode1"] == ref["mode2"]) > 0.999


def test_reference_departure_that_stops_at_once():
    """A body that departs with a tiny initial acceleration and whose velocity returns to zero
    within the first step (regression: the root at the segment start must not be taken)."""
    p = PARAMS["sticky2"]
    fast, slow = p.rotor_speed(+1), p.rotor_speed(-1)
    phi_0 = (slow * 6.5, 2.0 + slow * 6.5)
    f1, _, en1, _ = body_forces(p.eps, p.alpha, p.beta, (fast, fast), phi_0, 0.0, 0.0, 0.0)
    assert 0 < abs(f1) - en1 < 1e-3  # departs, barely
    ref = reference_simulate(p.eps, p.alpha, p.beta, fast, fast, *phi_0, [0.0, 30.0])
    ev1 = [e for e in ref["events"] if e[1] == 1]
    assert ev1[0][0] == 0.0 and ev1[0][2] == "start"
    assert 0.0 < ev1[1][0] < 0.01 and ev1[1][2] in ("stick", "reverse")


def test_reference_grid_guard_catches_events_skipped_by_long_steps():
    """Both bodies stuck most of the time, |f_i| exceeding eps n_i only briefly: with
    max_step = 20 the integrator steps over those windows (the ODE is trivial while stuck),
    the dense-output grid check must find the departures, and the result must not change."""
    eps, alpha, beta, nu = 0.5, 0.1, 0.28, SQRT2 + 0.5
    t = np.arange(0.0, 100.25, 0.5)
    a = reference_simulate(eps, alpha, beta, nu, nu, 0.0, 2.0, t)
    b = reference_simulate(eps, alpha, beta, nu, nu, 0.0, 2.0, t, max_step=20.0)
    assert b["n_grid_events"] > 10
    assert [e[1:] for e in a["events"]] == [e[1:] for e in b["events"]]
    for key in ("x1", "x2", "v1", "v2"):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-9, err_msg=key)


def test_reference_degenerate_start_at_zero_normal_force():
    """alpha nu^2 = 1 and phi2(0) = pi/2: n_2(0) = 0 and f_2(0) = 0 up to round-off, so the
    Coulomb law at t = 0 is decided by round-off.  The reference must not loop; body 2 moves
    backwards (f_2 ~ -eps beta nu^3 t for small t > 0)."""
    p = PARAMS["liftoff"]
    nu = p.rotor_speed(+1)
    assert p.alpha * nu * nu == pytest.approx(1.0, abs=1e-15)
    t = np.array([0.0, 1e-6, 1e-3, 1.0])
    ref = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, math.pi / 2, t)
    assert ref["n_degenerate"] >= 1
    assert ref["mode2"][1] == -1 and ref["v2"][1] < 0.0
    # v2 ~ -A nu t^2 / 2 with A = eps beta nu^2 (the friction limit ~t^2 is negligible)
    a = p.eps * p.beta * nu**2
    assert ref["v2"][1] == pytest.approx(-a * nu * 1e-12 / 2, rel=1e-3)


def test_reference_guards():
    p = PARAMS["proto"]
    nu = p.rotor_speed(+1)
    with pytest.raises(ReferenceSolverError):
        reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, 1.0, [0.0, 50.0], max_events=5)
    with pytest.raises(ValueError):
        reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, 1.0, [0.0, 5.0], rtol=1e-6)
    with pytest.raises(ValueError):
        reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, 1.0, [-1.0, 5.0])


# =================================================================== 2. core vs reference
def _check_core_vs_reference(dyn, name, sign, phi0, t_end=T_END, tol=TOL):
    p = PARAMS[name]
    ref = _reference(name, sign, phi0, t_end)
    t = ref["t"]
    traj = dyn.simulate(p, phi0, sign, t)
    scale = 1.0 + np.abs(ref["X"])
    for key in ("X", "x1", "x2", "v1", "v2"):
        err = np.abs(getattr(traj, key) - ref[key]) / scale
        k = int(np.argmax(err))
        assert err[k] <= tol, f"{key}: max rel error {err[k]:.3g} at t = {t[k]}"
    # contact modes agree except possibly at samples within 1e-7 of a switching instant
    ev_t = np.array([e[0] for e in ref["events"]] or [np.inf])
    for b in (1, 2):
        bad = np.flatnonzero(getattr(traj, f"mode{b}") != ref[f"mode{b}"])
        for j in bad:
            assert np.min(np.abs(ev_t - t[j])) < 1e-7, f"mode{b} differs at t = {t[j]}"
    nu = p.rotor_speed(sign)
    np.testing.assert_allclose(traj.phi1, nu * t, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(traj.phi2, phi0 + nu * t, rtol=1e-14, atol=1e-12)
    fs = traj.final_state
    x1, x2, v1, v2 = ref["final"]
    np.testing.assert_allclose(fs[:4], [x1, x2, v1, v2], rtol=0, atol=tol * scale[-1])
    np.testing.assert_allclose(_wrap(fs[4:6] - np.array([nu * t[-1], phi0 + nu * t[-1]])), 0, atol=1e-9)
    assert tuple(fs[6:8]) == ref["final_modes"]
    # Where the reference had to resolve a departure decided by round-off (force and friction
    # limit both ~1e-17, e.g. n_2(0) = 0 for alpha nu^2 = 1 and phi0 = pi/2), the number of
    # switches at that instant is ill-defined; otherwise the counts must agree exactly.
    slack = 2 * ref["n_degenerate"]
    assert abs(traj.n_switches - _n_switches(ref["events"])) <= slack
    if hasattr(traj, "switch_times"):
        # (with a round-off departure at t = 0, compare the switches after it)
        _check_switch_log(traj, ref, t_min=1e-6 if slack else None)
    return traj, ref


def _canonical_switches(times, bodies, modes, t_min):
    """Switches as (time, body 0/1, new mode), sorted by time and, within groups of
    simultaneous switches (|dt| <= 1e-9), by body."""
    rows = sorted(
        (float(t), int(b), int(m))
        for t, b, m in zip(times, bodies, modes, strict=True)
        if t_min is None or t > t_min
    )
    out, group = [], []
    for row in rows:
        if group and row[0] - group[0][0] > 1e-9:
            out.extend(sorted(group, key=lambda r: r[1]))
            group = []
        group.append(row)
    out.extend(sorted(group, key=lambda r: r[1]))
    return out


def _check_switch_log(traj, ref, t_min=None):
    """The core's switch log equals the reference's events (without the "start" entries):
    same bodies and new modes in the same order, switch times within 1e-9."""
    keep = [k for k, e in enumerate(ref["events"]) if e[2] != "start"]
    r = _canonical_switches(
        [ref["events"][k][0] for k in keep],
        [ref["events"][k][1] - 1 for k in keep],
        ref["event_modes"][keep],
        t_min,
    )
    c = _canonical_switches(traj.switch_times, traj.switch_bodies, traj.switch_modes, t_min)
    assert len(c) == len(r), (len(c), len(r))
    for (tc, bc, mc), (tr, br, mr) in zip(c, r, strict=True):
        assert (bc, mc) == (br, mr) and abs(tc - tr) <= 1e-9, ((tc, bc, mc), (tr, br, mr))


@pytest.mark.parametrize("case", DEFAULT_CASES, ids=_case_id)
def test_simulate_matches_reference(dyn, case):
    _check_core_vs_reference(dyn, *case)


@pytest.mark.slow
@pytest.mark.parametrize("case", SLOW_CASES, ids=_case_id)
def test_simulate_matches_reference_sweep(dyn, case):
    _check_core_vs_reference(dyn, *case)


@pytest.mark.parametrize(("name", "sign"), [("sticky", -1), ("proto", +1)])
def test_simulate_symmetric_phase_matches_reference(dyn, name, sign):
    """phi0 = 0: both bodies switch at the same instants (simultaneous events); for 'sticky'
    they stick and depart together every period.  The bodies must stay together."""
    traj, ref = _check_core_vs_reference(dyn, name, sign, 0.0, t_end=300.0)
    np.testing.assert_allclose(traj.x1, traj.x2, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(traj.mode1, traj.mode2)
    if name == "sticky":
        assert sum(kind == "stick" for _, _, kind in ref["events"]) > 100


@pytest.mark.parametrize(("name", "sign", "phi0"), [("sticky", -1, 2.0), ("proto", +1, 2.0)])
def test_core_switching_instants_match_reference(dyn, name, sign, phi0):
    """Sample the core at the reference's switching instants: there the switching function
    must vanish, e.g. |v_i| <= |a_i| * 1e-9 at a velocity zero (event times agree to ~1e-9)."""
    p = PARAMS[name]
    nu = p.rotor_speed(sign)
    ref = reference_simulate(p.eps, p.alpha, p.beta, nu, nu, 0.0, phi0, [0.0, 200.0])
    events = [e for e in ref["events"] if e[0] > 0.0]
    t_ev = np.unique([e[0] for e in events])
    traj = dyn.simulate(p, phi0, sign, t_ev)
    idx = {t: k for k, t in enumerate(t_ev)}
    for t, body, kind in events:
        k = idx[t]
        v = getattr(traj, f"v{body}")[k]
        assert abs(v) <= 1e-8, (t, body, kind, v)
        if kind == "depart":
            f1, f2, en1, en2 = body_forces(
                p.eps, p.alpha, p.beta, (nu, nu), (0.0, phi0), t, traj.x1[k], traj.x2[k]
            )
            f, en = (f1, en1) if body == 1 else (f2, en2)
            assert abs(abs(f) - en) <= 1e-8, (t, body, kind, f, en)


def _compare_step(core_res, ref_res, speeds, tol=TOL):
    cs, rs = core_res.state, ref_res["state"]
    scale = 1.0 + abs(0.5 * (rs[0] + rs[1]))
    np.testing.assert_allclose(cs[:4], rs[:4], rtol=0, atol=tol * scale)
    np.testing.assert_allclose(_wrap(cs[4:6] - rs[4:6]), 0.0, atol=1e-9)
    assert tuple(cs[6:8]) == tuple(rs[6:8])
    assert core_res.mean_velocity == pytest.approx(ref_res["mean_velocity"], abs=tol * scale)
    np.testing.assert_allclose(core_res.stuck_fraction, ref_res["stuck_fraction"], atol=1e-8)
    nu_last = 0.5 * (speeds[-1][0] + speeds[-1][1])
    amp = math.hypot(0.5 * (rs[1] - rs[0]), 0.5 * (rs[3] - rs[2]) / nu_last)
    assert core_res.amplitude == pytest.approx(amp, abs=tol * (1 + amp))


def test_advance_piecewise_speeds_matches_reference(dyn):
    """Rotor 2 slower for a while, both nominal, a zero-length piece, detuning flipped."""
    p = PARAMS["proto"]
    nu, num = p.rotor_speed(+1), p.rotor_speed(-1)
    state = dyn.rest_state(p, math.pi / 2, +1)
    speeds = np.array([[nu, nu], [nu, nu - 0.1], [nu, nu], [nu, num], [num, num]])
    durations = np.array([100.0, 50.0, 100.0, 0.0, 150.0])
    core = dyn.advance(p, state, speeds, durations)
    ref = reference_advance(p.eps, p.alpha, p.beta, state, speeds, durations)
    _compare_step(core, ref, speeds)
    assert core.n_switches == _n_switches(ref["events"])


@pytest.mark.parametrize("name", ["proto", "sticky2"])
def test_advance_chained_control_steps_match_reference(dyn, name):
    """An agent-like loop: 120 calls of duration 2.5 with random piecewise speeds (two pieces
    per call, occasional detuning flips); the reference is run step by step from its own
    state, and every step's outputs are compared."""
    p = PARAMS[name]
    rng = np.random.default_rng(1234)
    lo = SQRT2 - p.eps * p.delta
    hi = min(SQRT2 + p.eps * p.delta, p.max_rotor_speed)
    state_c = dyn.rest_state(p, 2.0, +1)
    state_r = state_c.copy()
    n_stuck_steps = 0
    for _ in range(120):
        speeds = rng.uniform(lo, hi, size=(2, 2))
        if rng.random() < 0.5:
            speeds[:, 1] = speeds[:, 0]  # equal speeds: keep the phase shift
        durations = np.array([1.0, 1.5])
        core = dyn.advance(p, state_c, speeds, durations)
        ref = reference_advance(p.eps, p.alpha, p.beta, state_r, speeds, durations)
        _compare_step(core, ref, speeds)
        assert core.n_switches == _n_switches(ref["events"])
        n_stuck_steps += bool(np.any(ref["stuck_fraction"] > 0))
        state_c, state_r = core.state, ref["state"]
    if name == "sticky2":
        assert n_stuck_steps > 20  # the boundaries really fall into stick phases


@pytest.mark.parametrize("d1", [5.0, 5.5, 6.5, 9.0])
def test_advance_departure_at_piece_boundary(dyn, d1):
    """At rotor speed sqrt(2) - eps delta the 'sticky2' robot never leaves rest; switching
    to sqrt(2) + eps delta at t = d1 raises the forcing above the friction limit *at* the
    boundary, so the Coulomb law makes the body (or both) depart right there."""
    p = PARAMS["sticky2"]
    fast, slow = p.rotor_speed(+1), p.rotor_speed(-1)
    state = dyn.rest_state(p, 2.0, -1)
    assert tuple(state[6:8]) == (0.0, 0.0)
    f1, f2, en1, en2 = body_forces(
        p.eps, p.alpha, p.beta, (fast, fast), (slow * d1, 2.0 + slow * d1), 0.0, 0.0, 0.0
    )
    assert abs(f1) > en1 or abs(f2) > en2
    speeds = np.array([[slow, slow], [fast, fast]])
    durations = np.array([d1, 30.0])
    core = dyn.advance(p, state, speeds, durations)
    ref = reference_advance(p.eps, p.alpha, p.beta, state, speeds, durations)
    assert any(kind == "depart" and t == d1 for t, _, kind in ref["events"])
    _compare_step(core, ref, speeds)
    assert core.n_switches == _n_switches(ref["events"])
    # split into two calls: the departure happens at the start of the second call
    mid = dyn.advance(p, state, speeds[:1], durations[:1])
    assert np.all(mid.state[:4] == 0.0) and mid.stuck_fraction.tolist() == [1.0, 1.0]
    second = dyn.advance(p, mid.state, speeds[1:], durations[1:])
    np.testing.assert_allclose(second.state[:4], core.state[:4], rtol=0, atol=1e-9)
