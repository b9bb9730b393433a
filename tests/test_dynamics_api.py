"""Parameters, public API contracts and bad input of the physics core."""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PROTOTYPE

from vibrobot_env import (
    STATE_SIZE,
    SwitchAccumulationError,
    VibroParams,
    advance,
    advance_batch,
    dynamics,
    make_state,
    rest_state,
    simulate,
)


# ----------------------------------------------------------------------------- parameters
def test_prototype_matches_eq_36():
    # the paper prints eps = 0.052, alpha = 0.44, beta = 4.41
    assert PROTOTYPE.eps == pytest.approx(0.052, abs=5e-4)
    assert PROTOTYPE.alpha == pytest.approx(0.44, abs=5e-3)
    assert PROTOTYPE.beta == pytest.approx(4.41, abs=5e-3)
    assert PROTOTYPE.delta == 1.0


def test_from_physical_is_eq_5_with_omega_the_time_scale():
    M, m, l, omega, k, g = 0.1, 0.03, 0.03, 25.0, 0.1, 9.81
    c = (M + m) * omega**2  # omega = sqrt(c / (M + m))
    p = VibroParams.from_physical(M, m, l, omega, k, g)
    assert p.eps == pytest.approx((M + m) * k * g / (c * l), rel=1e-14)
    assert p.alpha == pytest.approx(m * c * l / ((M + m) ** 2 * g), rel=1e-14)
    assert p.beta == pytest.approx(p.alpha / k, rel=1e-14)
    assert p.mass_ratio == pytest.approx(m / (M + m), rel=1e-14)  # eps * beta, below eq. (9)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"eps": -0.1}, "eps"),
        ({"alpha": 0.0}, "alpha"),
        ({"beta": math.nan}, "beta"),
        ({"delta": math.inf}, "delta"),
        ({"delta": -1.0}, "delta"),
    ],
)
def test_invalid_params_name_the_parameter(kwargs, name):
    base = {"eps": 0.05, "alpha": 0.4, "beta": 4.0, "delta": 1.0}
    with pytest.raises(ValueError, match=name):
        VibroParams(**{**base, **kwargs})


def test_lift_off_condition_is_checked():
    # alpha * (sqrt(2) + eps delta)^2 > 1: the bodies would leave the plane (eq. 9)
    with pytest.raises(ValueError, match=r"no-lift-off condition \(9\)"):
        VibroParams(eps=0.05, alpha=0.48, beta=4.0, delta=1.0)
    with pytest.raises(ValueError, match="omega"):
        VibroParams.from_physical(M=0.1, m=0.03, l=0.03, omega=-25.0, k=0.1)


def test_params_are_frozen():
    with pytest.raises(AttributeError):
        PROTOTYPE.eps = 0.1  # type: ignore[misc]


# ----------------------------------------------------------------------------- API contracts
def test_default_start_is_rest_with_phase_shift():
    traj = simulate(PROTOTYPE, 1.0, -1, [0.0, 1.0])
    np.testing.assert_allclose([traj.x1[0], traj.x2[0], traj.v1[0], traj.v2[0]], 0.0, atol=1e-15)
    assert traj.phi1[0] == 0.0 and traj.phi2[0] == 1.0
    nu = PROTOTYPE.rotor_speed(-1)
    assert traj.phi1[1] == pytest.approx(nu)
    np.testing.assert_allclose(traj.X, 0.5 * (traj.x1 + traj.x2))


def test_simulate_and_advance_agree():
    nu = PROTOTYPE.rotor_speed(+1)
    t = np.array([0.0, 50.0, 123.4])
    traj = simulate(PROTOTYPE, math.pi, +1, t)
    st = rest_state(PROTOTYPE, math.pi, +1)
    for k in range(1, t.size):
        st = advance(PROTOTYPE, st, [nu, nu], t[k] - t[k - 1]).state
        assert st[0] == pytest.approx(traj.x1[k], abs=1e-10)
        assert st[3] == pytest.approx(traj.v2[k], abs=1e-10)


def test_batch_equals_single_calls():
    rng = np.random.default_rng(0)
    params = [PROTOTYPE, PROTOTYPE.replace(eps=0.08), PROTOTYPE.replace(beta=3.0, delta=0.5)]
    states = np.array([rest_state(p, phi, 1) for p, phi in zip(params, rng.uniform(0, 6, 3), strict=True)])
    nu = [p.rotor_speed(1) for p in params]
    speeds = np.array([[[n, n - 0.05], [n, n]] for n in nu])
    durations = np.array([[7.0, 30.0]] * 3)
    batch = advance_batch(params, states, speeds, durations)
    for i, p in enumerate(params):
        single = advance(p, states[i], speeds[i], durations[i])
        np.testing.assert_array_equal(batch.states[i], single.state)
        assert batch.mean_velocity[i] == single.mean_velocity
        assert batch.amplitude[i] == single.amplitude


def test_advance_does_not_modify_its_input():
    st = rest_state(PROTOTYPE, 2.0, 1)
    copy = st.copy()
    advance(PROTOTYPE, st, [1.4, 1.4], 10.0)
    np.testing.assert_array_equal(st, copy)


def test_angles_are_continuous_across_calls():
    """Changing the speeds between calls keeps the rotor angles continuous (no forcing jump)."""
    st = rest_state(PROTOTYPE, 0.5, 1)
    nu = PROTOTYPE.rotor_speed(1)
    r1 = advance(PROTOTYPE, st, [nu, nu - 0.1], 3.0)
    phase = (r1.state[5] - r1.state[4]) % (2 * math.pi)
    assert phase == pytest.approx(0.5 - 0.3, abs=1e-12)
    one_call = advance(PROTOTYPE, st, [[nu, nu - 0.1], [nu, nu]], [3.0, 4.0])
    two_calls = advance(PROTOTYPE, r1.state, [nu, nu], 4.0)
    np.testing.assert_allclose(two_calls.state[:4], one_call.state[:4], atol=1e-12)


def test_switch_log_is_consistent_with_samples():
    """Strong friction, weak forcing: long stick phases; the log brackets the stuck samples."""
    p = VibroParams(eps=0.3, alpha=0.3, beta=0.3, delta=1.0)
    t = np.linspace(0.0, 200.0, 4001)
    traj = simulate(p, math.pi, +1, t)
    assert (traj.mode1 == 0).mean() > 0.2
    assert np.all(np.diff(traj.switch_times) >= 0.0)
    # replay the log: the mode of body 0 at every sample follows from the switches before it
    for body, modes in ((0, traj.mode1), (1, traj.mode2)):
        sel = traj.switch_bodies == body
        times, new = traj.switch_times[sel], traj.switch_modes[sel]
        idx = np.searchsorted(times, t, side="left") - 1
        ok = idx >= 0
        far = np.min(np.abs(t[:, None] - times[None, :]), axis=1) > 1e-9
        np.testing.assert_array_equal(new[idx[ok & far]], modes[ok & far])


# ----------------------------------------------------------------------------- bad input
def test_non_finite_state_raises():
    st = rest_state(PROTOTYPE, 1.0, 1)
    st[2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        advance(PROTOTYPE, st, [1.4, 1.4], 1.0)
    with pytest.raises(ValueError, match="finite"):
        simulate(PROTOTYPE, 1.0, 1, [0.0, 1.0], state0=st)
    with pytest.raises(ValueError, match="finite"):
        make_state(PROTOTYPE, x1=np.inf)


@pytest.mark.parametrize(
    "t_eval", [[0.0, 2.0, 1.0], [0.0, 1.0, 1.0], [-1.0, 1.0], [], [[0, 1]], [0.0, np.nan]]
)
def test_bad_t_eval_raises(t_eval):
    with pytest.raises(ValueError, match="t_eval"):
        simulate(PROTOTYPE, 1.0, 1, t_eval)


def test_negative_interval_raises():
    with pytest.raises(ValueError, match="durations"):
        advance(PROTOTYPE, rest_state(PROTOTYPE), [1.4, 1.4], -1.0)
    with pytest.raises(ValueError, match="durations"):
        advance_batch(PROTOTYPE, np.tile(rest_state(PROTOTYPE), (2, 1)), [[1.4, 1.4]], [-0.5])


@pytest.mark.parametrize("shape", [(7,), (9,), (2, 8)])
def test_wrong_state_shape_raises(shape):
    with pytest.raises(ValueError, match="shape"):
        advance(PROTOTYPE, np.zeros(shape), [1.4, 1.4], 1.0)
    with pytest.raises(ValueError, match="shape"):
        advance_batch(PROTOTYPE, np.zeros((3, STATE_SIZE + 1)), [[1.4, 1.4]], [1.0])


def test_inconsistent_mode_raises():
    st = rest_state(PROTOTYPE)
    st[2] = 0.5  # moving forwards ...
    st[6] = -1.0  # ... but marked as sliding backwards
    with pytest.raises(ValueError, match="mode"):
        advance(PROTOTYPE, st, [1.4, 1.4], 1.0)


@pytest.mark.parametrize("sign", [0, 2, 0.5, "+", None, np.nan])
def test_bad_detuning_sign_raises(sign):
    with pytest.raises(ValueError, match="detuning_sign"):
        simulate(PROTOTYPE, 1.0, sign, [0.0, 1.0])


def test_bad_rotor_speed_raises():
    with pytest.raises(ValueError, match=r"\(9\)"):
        advance(PROTOTYPE, rest_state(PROTOTYPE), [1.4, 1.6], 1.0)  # alpha * 1.6^2 > 1
    with pytest.raises(ValueError, match="natural frequency"):
        advance(PROTOTYPE, rest_state(PROTOTYPE), [math.sqrt(2), 1.4], 1.0)
    with pytest.raises(ValueError, match="shape"):
        advance(PROTOTYPE, rest_state(PROTOTYPE), [[1.4, 1.4, 1.4]], 1.0)


def test_switch_accumulation_raises_and_loses_nothing(monkeypatch):
    monkeypatch.setattr(dynamics.api, "switch_budget", lambda duration: 5)
    st = rest_state(PROTOTYPE, math.pi, 1)
    copy = st.copy()
    with pytest.raises(SwitchAccumulationError, match="switches"):
        advance(PROTOTYPE, st, [1.4, 1.4], 100.0)
    np.testing.assert_array_equal(st, copy)
    with pytest.raises(SwitchAccumulationError, match="system 0"):
        advance_batch(PROTOTYPE, st[None, :], [[1.4, 1.4]], [100.0])
    with pytest.raises(SwitchAccumulationError):
        simulate(PROTOTYPE, math.pi, 1, [0.0, 100.0])


# ----------------------------------------------------------------------------- switch log memory
TRAJECTORY_FIELDS = (
    "t",
    "x1",
    "x2",
    "v1",
    "v2",
    "X",
    "mode1",
    "mode2",
    "phi1",
    "phi2",
    "final_state",
    "n_switches",
    "switch_times",
    "switch_bodies",
    "switch_modes",
    "event",
    "event_time",
)


@pytest.mark.parametrize("case", ["rest", "in phase", "backwards", "state0", "envelope"])
def test_switch_log_grows_from_any_first_buffer_bit_identically(monkeypatch, case):
    """Issue 13, item 9: the log starts small and doubles; the result is the same bit for bit
    as with the old buffer preallocated at the switch bound, whatever the first size."""
    t = np.linspace(0.0, 300.0, 601)
    kwargs = {
        "rest": dict(phi0=math.pi, detuning_sign=1),
        "in phase": dict(phi0=0.0, detuning_sign=1),
        "backwards": dict(phi0=2.0, detuning_sign=-1),
        "state0": dict(
            phi0=0.0, detuning_sign=-1, state0=make_state(PROTOTYPE, 0.1, -0.2, 0.3, 0.0, 1.0, 2.5)
        ),
        "envelope": dict(phi0=1.0, detuning_sign=1, envelope=dynamics.SpringEnvelope(2.0, 0.05)),
    }[case]
    monkeypatch.setattr(
        dynamics.api, "SWITCH_LOG_FIRST_ROWS", dynamics.switch_budget(float(t[-1])) + 2
    )  # the old preallocation
    reference = simulate(PROTOTYPE, t_eval=t, **kwargs)
    assert reference.n_switches > 20 or case == "envelope"
    for first in (0, 1, 3, 16):
        monkeypatch.setattr(dynamics.api, "SWITCH_LOG_FIRST_ROWS", first)
        traj = simulate(PROTOTYPE, t_eval=t, **kwargs)
        for name in TRAJECTORY_FIELDS:
            assert np.array_equal(getattr(traj, name), getattr(reference, name)), (first, name)
        assert traj.switch_times.size == traj.n_switches


MEMORY_PROBE = """
import math, re, resource
from vibrobot_env import VibroParams, simulate
P = VibroParams.prototype()
simulate(P, math.pi, 1, [0.0, 10.0])  # load the compiled code before the limit
with open("/proc/self/status") as f:
    size = int(re.search(r"VmSize:\\s+(\\d+) kB", f.read()).group(1)) * 1024
resource.setrlimit(resource.RLIMIT_AS, (size + ALLOWANCE, resource.RLIM_INFINITY))
traj = simulate(P, math.pi, 1, [0.0, 1e5])
print(traj.n_switches, traj.switch_times.size)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs /proc and RLIMIT_AS")
def test_long_horizon_takes_memory_for_its_switches_not_for_the_bound():
    """Issue 13, item 9: simulate over [0, 1e5] (~1e5 switches, 2.4 MB of log) runs within
    256 MB more address space; it used to reserve its bound of 1e8 switches (2.4 GB)."""
    import subprocess

    import vibrobot_env

    root = str(Path(vibrobot_env.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([root, os.environ.get("PYTHONPATH", "")])}
    code = MEMORY_PROBE.replace("ALLOWANCE", str(256 * 2**20))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    n_switches, logged = (int(v) for v in run.stdout.split())
    assert n_switches == logged == simulate(PROTOTYPE, math.pi, 1, [0.0, 1e5]).n_switches
