"""The corrected MPC (agents/controllers/corrected_mpc.py, issue 23): its compiled model against
the numpy equations and an adaptive integrator, its observer against the exact plant's first
harmonic (tests/data/corrected_reference.json, measured on the exact plant by
scripts/make_corrected_reference.py), its refusals, that it reads only the observation, and a
short rollout on the exact plant."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from scipy.integrate import solve_ivp

from agents.benchmarking.registry import POLICY_NAMES, PREDICTIVE_NAMES, standard_policies
from agents.controllers import CorrectedAveragedController
from agents.controllers.corrected_mpc import CorrectedMPCController, project_to_bounds
from agents.controllers.mpc_common import engine_rollout
from agents.evaluation import Episode
from vibrobot_env.averaged_corrected import (
    corrected_branch,
    corrected_rhs_cartesian,
    corrected_rhs_cartesian_one,
)
from vibrobot_env.dynamics import PHI1, PHI2, STATE_SIZE
from vibrobot_env.envs import VibroBotEngine, kernel
from vibrobot_env.envs.data_contract import controls_to_action
from vibrobot_env.errors import UserInputError
from vibrobot_env.params import VibroParams

P = VibroParams.prototype()
REFERENCE = Path(__file__).resolve().parents[1] / "tests" / "data" / "corrected_reference.json"


def _one(prm, x, phi0, sign):
    nu = prm.rotor_speed(sign)
    chi = 0.5 * phi0
    r = prm.eps * prm.beta * nu * math.cos(chi)
    return np.array(
        corrected_rhs_cartesian_one(
            prm.eps, prm.beta, prm.alpha * nu * nu, nu, 0.5 * (nu * nu - 2.0), r, chi, *x
        )
    )


def _reference_means(prm, x, ph, plan, periods=5, slew=0.1):
    """Interval means of X' by solve_ivp on the numpy right-hand side, with the slew from the
    compiled kernel's plan_slew: chi = c/2 moves at rate/2 and A turns at rate/2 meanwhile."""
    y = [*x, 0.0]
    out = []
    for a0, sign in plan:
        phase = 0.5 * (a0 + 1.0) * math.pi
        nu = prm.rotor_speed(sign)
        dur = periods * 2.0 * math.pi / nu
        state = np.zeros(STATE_SIZE)
        state[PHI1], state[PHI2] = 0.0, ph
        rate, t_slew = kernel.plan_slew(state, phase, nu, prm.alpha, slew)
        t_slew = min(t_slew, dur)
        y[3] = 0.0
        for t0, t1, r in ((0.0, t_slew, rate), (t_slew, dur, 0.0)):
            if t1 <= t0:
                continue

            def rhs(t, z, c0=ph, r=r, t0=t0, sign=sign):
                dV, dc, dd = corrected_rhs_cartesian(prm, z[:3], c0 + r * (t - t0), sign)
                return [dV, dc - 0.5 * r * z[2], dd + 0.5 * r * z[1], z[0]]

            y = list(solve_ivp(rhs, (t0, t1), y, rtol=1e-10, atol=1e-12).y[:, -1])
            ph = (ph + r * (t1 - t0)) % (2.0 * math.pi)
        out.append(y[3] / dur)
    return np.array(out)


@pytest.mark.parametrize("substeps, tol", [(3, 3e-3), (24, 1e-5)])
def test_prediction_matches_solve_ivp(substeps, tol):
    ctrl = CorrectedMPCController(P, substeps=substeps)
    plan = [(0.6, 1.0), (0.6, 1.0), (-0.2, -1.0), (1.0, -1.0), (-1.0, 1.0)]
    x, ph = (0.8, 1.2, 1.6), 1.0
    ref = _reference_means(P, x, ph, plan)
    a0 = np.array([[p[0] for p in plan]])
    sg = np.array([[p[1] for p in plan]])
    means, _ = ctrl.predict_means(
        np.array([x[0]]), np.array([x[1]]), np.array([x[2]]), np.array([ph]), a0, sg
    )
    np.testing.assert_allclose(means[0], ref, rtol=0, atol=tol * ctrl.v_top)


@pytest.mark.parametrize("phi0, sign", [(2.1, 1), (1.5, -1), (3.141592653589793, -1), (0.8, 1)])
def test_observer_converges_to_the_exact_first_harmonic(phi0, sign):
    """Constant controls on the nominal exact plant; the filter sees only the observations.
    After 60 intervals its (V + b, a, psi) is compared with the exact plant's steady velocity
    and the first rotor harmonic of (x2 - x1)/2 (the reference table).  Tolerances: 0.005 v_top,
    2 % of a, 0.02 rad.  Measured at these four nodes: within 1e-4 v_top, 0.7 % and 0.003 rad;
    the corrected model's own steady errors at the nominal plant are at most 0.007 v_top,
    2.4 % (phi0 >= 0.5) and 0.014 rad (docs/averaged_model.md)."""
    ref = json.loads(REFERENCE.read_text())["plants"]["nominal"]
    k = int(np.argmin(np.abs(np.asarray(ref["phi0"]) - phi0)))
    assert abs(ref["phi0"][k] - phi0) < 1e-9
    exact = ref["+1" if sign == 1 else "-1"]
    eng = VibroBotEngine(1, {"max_episode_steps": 80})
    obs, _ = eng.reset_one(0, seed=5, options={"target_schedule": 0.0})
    ctrl = CorrectedMPCController(P, v_top=eng.scales.velocity)
    action = controls_to_action(phi0, sign).astype(np.float32).astype(np.float64)
    state = np.zeros((1, ctrl.state_size))
    fresh = np.array([True])
    for _ in range(60):
        state = ctrl.observe(obs[None, :], state, fresh)
        state[:, ctrl.layout.a0] = action[0]
        state[:, ctrl.layout.sign] = action[1]
        obs = eng.step_all(action[None, :].astype(np.float32))[0][0]
        fresh = np.array([False])
    state = ctrl.observe(obs[None, :], state, fresh)
    est = ctrl.estimate(state)
    v_top = max(abs(v) for s in ("+1", "-1") for v in ref[s]["velocity"])
    assert abs(est["velocity"][0] + est["bias"][0] - exact["velocity"][k]) < 0.005 * v_top
    assert abs(est["amplitude"][0] / exact["amplitude"][k] - 1.0) < 0.02
    dpsi = (est["psi"][0] - exact["psi"][k] + math.pi) % (2.0 * math.pi) - math.pi
    assert abs(dpsi) < 0.02


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({"substeps": 0}, "substeps"),
        ({"velocity_noise": -1.0}, "velocity_noise"),
        ({"amplitude_noise": float("nan")}, "amplitude_noise"),
        ({"bias_walk": -0.1}, "bias_walk"),
        ({"bias_gain": 1.5}, "bias_gain"),
        ({"amplitude_ratio_gain": 2.0}, "amplitude_ratio_gain"),
        ({"extrapolation_steps": -1}, "extrapolation_steps"),
        ({"release_fraction": 0.8, "brake_fraction": 0.5}, "release_fraction"),
        ({"max_amplitude": 0.0}, "max_amplitude"),
        ({"deflection_limit": -3.0}, "deflection_limit"),
        ({"offset_limit": 0.0}, "offset_limit"),
        # the estimator's options (EstimatorOptions)
        ({"forcing_walk": -0.01}, "forcing_walk"),
        ({"forcing_prior": float("nan")}, "forcing_prior"),
        ({"forcing_limit": 0.0}, "forcing_limit"),
        ({"integral_gain": 1.5}, "integral_gain"),
        ({"integral_limit": -0.1}, "integral_limit"),
        ({"target_model": "cubic"}, "target_model"),
        ({"sine_steps": -2}, "sine_steps"),
        ({"eps_walk": -0.5}, "eps_walk"),
        ({"eps_limit": 0.0}, "eps_limit"),
        ({"bias_target_band": -1.0}, "bias_target_band"),
        ({"ratio_forcing": True, "forcing_walk": 0.01}, "forcing_walk"),
        ({"innovation_gate": 0.0}, "innovation_gate"),
        ({"innovation_gate": float("nan")}, "innovation_gate"),
        ({"alpha_walk": -0.01}, "alpha_walk"),
        ({"alpha_prior": float("inf")}, "alpha_prior"),
        ({"alpha_limit": 0.0}, "alpha_limit"),
    ],
)
def test_bad_settings_are_refused_with_the_value(kwargs, needle):
    with pytest.raises(UserInputError) as info:
        CorrectedMPCController(P, **kwargs)
    message = str(info.value)
    assert needle in message
    assert any(repr(v) in message for v in kwargs.values())


def _rollout_obs_actions(plant: dict | None, seed: int = 3):
    config = {"max_episode_steps": 40} if plant is None else {"max_episode_steps": 40, "plant": plant}
    ctrl = CorrectedMPCController(P, v_top=VibroBotEngine(1, None).scales.velocity, seed=seed)
    seen = []

    def recording(engine):
        class Recorder:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                actions, new_state = ctrl.predict(obs, state, episode_start, deterministic)
                seen.append((np.array(obs, copy=True), np.array(actions, copy=True)))
                return actions, new_state

        return Recorder()

    ro, _ = engine_rollout(recording, [Episode(1.5, 11)], config)
    return ro, seen


def test_reads_only_the_observation():
    """On a plant whose true parameters differ from the nominal model, the controller still
    tracks; and its actions are a function of the observation sequence alone: replaying the
    recorded observations into a fresh controller, with no env at all, gives the same actions."""
    other = {"eps": 0.06, "alpha": 0.40, "beta": 5.0, "delta": 0.85}
    ro, seen = _rollout_obs_actions(other)
    assert ro.params[0].beta == pytest.approx(5.0)
    err = np.abs(ro.velocity[0, -5:] - ro.target[0, -5:]).mean() / ro.v_top
    assert err < 0.05, err
    replay = CorrectedMPCController(P, v_top=VibroBotEngine(1, None).scales.velocity, seed=3)
    state = None
    for j, (obs, actions) in enumerate(seen):
        got, state = replay.predict(obs, state, np.array([j == 0]))
        np.testing.assert_array_equal(got, actions)


def test_short_rollout_on_the_exact_plant_lands_near_the_target():
    eng = VibroBotEngine(1, None)
    episodes = [Episode(1.5, 11), Episode(-1.0, 12), Episode(2.6, 13)]

    def run():
        ctrl = CorrectedMPCController.from_env(eng, seed=3)
        return engine_rollout(lambda e: ctrl, episodes, {"max_episode_steps": 40})

    (a, diag), (b, _) = run(), run()
    np.testing.assert_array_equal(a.velocity, b.velocity)
    err = np.abs(a.velocity[:, -5:] - a.target[:, -5:]).mean(axis=1) / a.v_top
    assert np.all(err < 0.02), err
    assert np.all(diag["terminal_events"] == 0.0)


def test_registry_rows():
    assert "corrected" in POLICY_NAMES and "corrected_mpc" in POLICY_NAMES
    assert "corrected_mpc" in PREDICTIVE_NAMES
    pols = standard_policies(include=["corrected", "corrected_mpc"])
    assert isinstance(pols["corrected"], CorrectedAveragedController)
    assert isinstance(pols["corrected_mpc"], CorrectedMPCController)


# ---------------------------------------------------------------------- online forcing scale
@pytest.mark.parametrize(
    ("field", "scale", "keyword", "effect"),
    [("beta", 1.25, "forcing", 0.004), ("alpha", 0.85, "alpha_scale", 0.1)],
)
def test_a_parameter_scale_is_the_model_with_that_parameter_scaled(field, scale, keyword, effect):
    """The kernel's per-plan forcing scale (beta) or alpha scale against a controller whose
    nominal plant has that parameter multiplied by it (an independent construction of the
    same model)."""
    scaled = CorrectedMPCController(replace(P, **{field: scale * getattr(P, field)}))
    ctrl = CorrectedMPCController(P)
    V, c, d, ph = (np.array([v]) for v in (0.8, 1.2, 1.6, 1.0))
    a0 = np.array([[0.6, 0.6, -0.2, 1.0]])
    sg = np.array([[1.0, 1.0, -1.0, -1.0]])
    ref, ref_amp = scaled.predict_means(V, c, d, ph, a0, sg)
    got, got_amp = ctrl.predict_means(V, c, d, ph, a0, sg, **{keyword: np.array([scale])})
    np.testing.assert_allclose(got, ref, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(got_amp, ref_amp, rtol=1e-13, atol=1e-13)
    nominal, _ = ctrl.predict_means(V, c, d, ph, a0, sg)
    assert np.abs(got - nominal).max() > effect  # the scale matters (beta: 0.0098 here)


def _fixed_plant_rollout(
    plant: dict, target: float, steps: int = 60, seed: int = 4, controller_seed: int = 3, **kwargs
):
    """An episode on the default env config (no privileged observation) whose plant is drawn
    from a degenerate randomisation box at ``plant``: the controller knows only the nominal
    parameters and the observation.  Returns the controller, its estimates over the episode,
    the observations and the actions."""
    config = {
        "max_episode_steps": steps,
        "domain_randomization": {k: [v, v] for k, v in plant.items()},
    }
    eng = VibroBotEngine(1, config)
    assert not eng.config["observation"].get("privileged", {}).get("enabled", False)
    ctrl = CorrectedMPCController.from_env(eng, seed=controller_seed, **kwargs)
    assert ctrl.params == P  # the model's parameters are the nominal ones
    obs, _ = eng.reset_one(0, seed=seed, options={"target_schedule": target})
    assert isinstance(obs, np.ndarray) and obs.ndim == 1  # the flat deployable observation
    state, start = None, np.array([True])
    estimates, seen = [], []
    for _ in range(steps):
        actions, state = ctrl.predict(obs[None, :], state, start)
        seen.append((obs[None, :].copy(), actions.copy()))
        start = np.array([False])
        obs = eng.step_all(actions.astype(np.float32))[0][0]
        estimates.append(ctrl.estimate(state))
    return ctrl, estimates, seen, obs


@pytest.mark.parametrize(
    "plant",
    [
        {"beta": 5.0, "delta": 0.85},  # beta / delta 1.33 x nominal
        {"beta": 3.7, "delta": 1.15},  # 0.73 x nominal
        {"eps": 0.06, "alpha": 0.40, "beta": 4.9, "delta": 1.1},
    ],
)
def test_forcing_estimate_converges_towards_the_true_ratio(plant):
    """The filter's forcing scale after 60 intervals of tracking, against the plant's true
    ``(beta / delta) / (beta0 / delta0)`` taken from the env config (the steady map over the
    box depends mostly on that ratio, docs/mpc.md).  It must have closed at least 80 % of the
    gap from the nominal 1 and be within 0.08 of the ratio (the third plant: eps and alpha
    off, the ratio nearly nominal; the estimate must not wander).  Measured: 1.303 against
    1.334, 0.739 against 0.729, 1.024 against 1.010; with ``forcing_walk=0`` it stays 1."""
    full = {"eps": P.eps, "alpha": P.alpha, "beta": P.beta, "delta": P.delta, **plant}
    true = (full["beta"] / full["delta"]) / (P.beta / P.delta)
    _, estimates, _, obs = _fixed_plant_rollout(full, 1.5, forcing_walk=0.01)
    late = np.array([e["forcing_scale"][0] for e in estimates[-10:]])
    assert np.all(np.abs(late - true) < 0.08), (late, true)
    if abs(true - 1.0) > 0.1:
        assert np.all(np.abs(late - true) < 0.2 * abs(true - 1.0)), (late, true)


def test_forcing_option_reads_only_the_observation():
    """Deployability with the forcing estimate on: on a plant off the nominal one the
    controller tracks, and replaying its recorded observations into a fresh controller with
    no env gives the same actions (nothing else is read)."""
    plant = {"eps": 0.06, "alpha": 0.40, "beta": 5.0, "delta": 0.85}
    kwargs = {"forcing_walk": 0.01, "integral_gain": 0.2, "target_model": "sine"}
    ctrl, _, seen, obs = _fixed_plant_rollout(plant, 1.5, steps=40, **kwargs)
    assert abs(obs[0] * ctrl.v_top - 1.5) < 0.05 * ctrl.v_top
    replay = CorrectedMPCController(P, v_top=ctrl.v_top, seed=3, **kwargs)
    state = None
    for j, (o, actions) in enumerate(seen):
        got, state = replay.predict(o, state, np.array([j == 0]))
        np.testing.assert_array_equal(got, actions)


# ---------------------------------------------------------------------- the target path
def _shown(ctrl, targets):
    state = np.zeros((1, ctrl.state_size))
    paths = []
    for k, r in enumerate(targets):
        path, state = ctrl.target_path(state, np.array([r]), np.array([k == 0]))
        paths.append(path[0])
    return paths


@pytest.mark.parametrize("period", [40, 80, 160])
def test_sine_target_model_continues_a_sinusoid(period):
    """After five shown targets of ``c + A sin(2 pi k / P + theta)`` the path over the horizon
    is the sinusoid's future (math.sin, the schedule's own formula), within 1e-9 v_top."""
    ctrl = CorrectedMPCController(P, target_model="sine")
    c, amp, th = 0.4, 1.1, 0.7

    def r(k):
        return c + amp * math.sin(2.0 * math.pi * k / period + th)

    paths = _shown(ctrl, [r(k) for k in range(12)])
    reachable = corrected_branch(P).velocity
    for k in range(4, 12):
        want = np.clip([r(k + j) for j in range(ctrl.horizon)], np.nanmin(reachable), np.nanmax(reachable))
        np.testing.assert_allclose(paths[k], want, rtol=0, atol=1e-9 * ctrl.v_top)


def test_sine_target_model_leaves_ramps_and_steps_to_the_linear_path():
    ctrl = CorrectedMPCController(P, target_model="sine", extrapolation_steps=1)
    ramp = [0.5 + 0.03 * k for k in range(8)]
    path = _shown(ctrl, ramp)[-1]
    np.testing.assert_allclose(path, [ramp[-1]] + [ramp[-1] + 0.03] * (ctrl.horizon - 1), atol=1e-12)
    steps = [0.5] * 5 + [2.0] * 3
    paths = _shown(ctrl, steps)
    np.testing.assert_allclose(paths[5], 2.0, atol=1e-12)  # the step itself: held
    np.testing.assert_allclose(paths[-1], 2.0, atol=1e-12)


def test_an_unknown_option_is_refused_by_name():
    with pytest.raises(UserInputError, match="forcing_wlak"):
        CorrectedMPCController(P, forcing_wlak=0.003)


# ---------------------------------------------------------------------- clip-consistent filter
def _conditional_by_precision(x, P, active, value):
    """The Gaussian N(x, P) conditioned on x[active] = value, by the precision matrix
    L = P^-1 (an independent route from project_to_bounds' covariance form): the free part's
    mean is x_f - L_ff^-1 L_fa (value - x_a) and its covariance L_ff^-1."""
    L = np.linalg.inv(P)
    free = ~active
    Lff = L[np.ix_(free, free)]
    mean = x.copy()
    mean[active] = value
    mean[free] = x[free] - np.linalg.solve(Lff, L[np.ix_(free, active)] @ (value - x[active]))
    cov = np.zeros_like(P)
    cov[np.ix_(free, free)] = np.linalg.inv(Lff)
    return mean, cov


@settings(max_examples=60, deadline=None)
@given(
    hst.integers(2, 6),
    hst.integers(0, 2**32 - 1),
    hst.lists(hst.floats(-3.0, 3.0), min_size=6, max_size=6),
)
def test_projection_is_the_gaussian_conditional_at_the_bounds(k, seed, x_list):
    """project_to_bounds against the conditional Gaussian by the precision matrix, for random
    covariances and estimates with the last two components bounded to [-1, 1]: the result
    lies in the box, the components it moved onto a bound sit exactly there with zero variance
    and cross-covariance, the rest is the conditional given them, and P+ stays positive
    semi-definite.  Inside the box nothing changes."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(k, k))
    P = A @ A.T + 0.1 * np.eye(k)
    x = np.array(x_list[:k])
    lower = np.full(k, -np.inf)
    upper = np.full(k, np.inf)
    lower[-2:], upper[-2:] = -1.0, 1.0
    got, got_P, clipped = project_to_bounds(x[None], P[None], lower, upper)
    got, got_P = got[0], got_P[0]
    assert np.all(got >= lower) and np.all(got <= upper)
    assert clipped[0] == bool(np.any((x < lower) | (x > upper)))
    if not clipped[0]:
        np.testing.assert_array_equal(got, x)
        np.testing.assert_array_equal(got_P, P)
        return
    active = (np.abs(got - lower) == 0.0) | (np.abs(got - upper) == 0.0)
    assert np.any(active)
    assert np.all(np.abs(got_P[active]) < 1e-12)
    mean, cov = _conditional_by_precision(x, P, active, got[active])
    np.testing.assert_allclose(got, mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(got_P, cov, rtol=1e-8, atol=1e-9)
    assert np.linalg.eigvalsh(got_P).min() > -1e-10


def test_projection_of_one_bound_moves_a_correlated_state_by_its_regression():
    """Hand-computed: V = 1 and b = -0.5 with variances 4 and 1 and covariance -1.5, b bounded
    to [-0.3, 0.3].  Held at -0.3, b has moved by +0.2, so V moves by (-1.5 / 1) 0.2 = -0.3,
    and V's variance becomes 4 - 1.5^2 / 1 = 1.75."""
    P = np.array([[[4.0, -1.5], [-1.5, 1.0]]])
    got, got_P, clipped = project_to_bounds(
        np.array([[1.0, -0.5]]), P, np.array([-np.inf, -0.3]), np.array([np.inf, 0.3])
    )
    assert clipped[0]
    np.testing.assert_allclose(got[0], [0.7, -0.3], atol=1e-15)
    np.testing.assert_allclose(got_P[0], [[1.75, 0.0], [0.0, 0.0]], atol=1e-15)


def _unreachable_observations(ctrl, steps):
    """A synthetic observation sequence of an unreachable target: phi0 = pi and sign +1
    applied throughout, the measured velocity stuck at 0.3 v_top (settled) and the amplitude
    at 0.9 of the model's steady one, target 0.9 v_top.  Yields the observation and the
    filter's carried state after it."""
    from vibrobot_env.envs import data_contract as dc

    a_model = float(ctrl.model_steady_amplitude(np.array([math.pi]), np.array([1.0]))[0])
    st = ctrl.initial_state(1)
    for k in range(steps):
        obs = np.zeros((1, dc.OBS_SIZE))
        obs[0, dc.OBS_MEAN_VELOCITY] = 0.3 if k > 0 else 0.0
        obs[0, dc.OBS_PREVIOUS_MEAN_VELOCITY] = 0.3 if k > 1 else 0.0
        obs[0, dc.OBS_SPRING_AMPLITUDE] = (0.9 * a_model if k > 0 else 0.0) / ctrl.amplitude_scale
        obs[0, dc.OBS_PHASE_SHIFT] = 1.0
        obs[0, dc.OBS_TARGET_VELOCITY] = 0.9
        st[:, ctrl.layout.a0] = 1.0
        st[:, ctrl.layout.sign] = 1.0
        st = ctrl.observe(obs, st, np.array([k == 0]))
        yield obs, st


@pytest.mark.parametrize("project", [False, True])
def test_a_clipped_bias_is_held_with_its_covariance(project):
    """An unreachable target (the plant stuck at 0.3 v_top where the model, at any forcing
    scale its amplitude allows, runs at 0.6-0.8): the bias ``b`` runs into its clip
    ``offset_limit``.  The estimates stay inside their bounds either way.  With
    ``project_clips`` the covariance says so: after an update that held ``b`` at the clip, b's
    variance is the walk alone, ``(bias_walk v_top)^2`` (it was zero after the projection),
    and its cross-covariances are zero (the dynamics do not mix b in).  Without, the filter
    keeps a larger variance for a ``b`` it cannot move."""
    v_top = VibroBotEngine(1, None).scales.velocity
    kwargs = {"forcing_walk": 0.003, "forcing_prior": 0.1, "forcing_amplitude_only": True}
    ctrl = CorrectedMPCController(P, v_top=v_top, project_clips=project, **kwargs)
    walk_var = (ctrl.estimator.bias_walk * v_top) ** 2
    clipped_steps = 0
    for _, st in _unreachable_observations(ctrl, 40):
        e = ctrl.estimate(st)
        assert abs(e["bias"][0]) <= ctrl.offset_limit * v_top
        assert abs(math.log(e["forcing_scale"][0])) <= ctrl.estimator.forcing_limit
        Pm = ctrl.covariance(st)[0]
        assert np.linalg.eigvalsh(Pm).min() > -1e-12
        if abs(abs(e["bias"][0]) - ctrl.offset_limit * v_top) < 1e-12:
            clipped_steps += 1
            if project:
                assert Pm[3, 3] == pytest.approx(walk_var, rel=1e-9)
                np.testing.assert_allclose(np.delete(Pm[3], 3), 0.0, atol=1e-15)
            else:
                assert Pm[3, 3] > 2.0 * walk_var
    assert clipped_steps >= 30


#: The suite's constant_dr episode 23 (full suite, seed 9002023): a plant whose top speed,
#: 0.78 v_top, is below the target of 0.90 v_top.
UNREACHABLE_PLANT = {"eps": 0.06121671292464834, "alpha": 0.4466025436427459, "beta": 3.9028619941427154}
UNREACHABLE_PLANT["delta"] = 1.1903862418138749


@pytest.mark.xfail(
    strict=True,
    reason="known: the forcing scale runs the wrong way on this plant (docs/mpc.md, third round)",
)
@pytest.mark.parametrize("project", [False, True])
def test_forcing_scale_does_not_run_the_wrong_way_on_an_unreachable_target(project):
    """The divergence of docs/mpc.md ("A clip-consistent filter", third round), alone in one
    episode: with the sampler's seed 7 the final choice's filter sends exp(theta) to 1.30 on
    a plant whose true beta / delta ratio is 0.74 (from the env config), and 60 intervals in
    it still sits at 0.83 with the filter's V 0.12 v_top off the plant's; with
    ``project_clips`` 1.30 and 1.13, the plant at 0.35 v_top.  What it should do: never
    above 1.1 (the nominal model plus 0.1), and end within 0.08 of the ratio.  Strict: this
    fails as soon as a change fixes it, so the mark must then go."""
    true = (UNREACHABLE_PLANT["beta"] / UNREACHABLE_PLANT["delta"]) / (P.beta / P.delta)
    v_top = VibroBotEngine(1, None).scales.velocity
    options = {"forcing_walk": 0.003, "forcing_prior": 0.1, "forcing_amplitude_only": True}
    _, estimates, _, _ = _fixed_plant_rollout(
        UNREACHABLE_PLANT,
        0.9 * v_top,
        controller_seed=7,
        max_amplitude=math.inf,
        project_clips=project,
        **options,
    )
    scale = np.array([e["forcing_scale"][0] for e in estimates])
    assert scale.max() <= 1.1, scale.max()
    assert np.all(np.abs(scale[-10:] - true) < 0.08), (scale[-10:], true)


@pytest.mark.parametrize("lookahead, brakes", [(False, False), (True, True)])
def test_the_brake_lookahead_starts_one_interval_earlier(lookahead, brakes):
    """The runaway brake's start rule on a hand-made pair of amplitudes (a fast sine's
    runaway, docs/mpc.md): 5.96 then 7.70 l, a growth of 1.74 l >= brake_growth 1.5.  The
    level is 0.64 of the envelope's half-width, 0.64 * 12.5 = 8.0 l: 7.70 alone is below it,
    7.70 + 1.74 = 9.44 one interval ahead is above it."""
    from vibrobot_env.envs import data_contract as dc

    ctrl = CorrectedMPCController(P, brake_growth=1.5, brake_lookahead=lookahead)
    assert ctrl.brake_amplitude == pytest.approx(0.64 * 12.5)
    obs = np.zeros((1, dc.OBS_SIZE))
    st = ctrl.initial_state(1)
    obs[0, dc.OBS_SPRING_AMPLITUDE] = 5.96 / ctrl.amplitude_scale
    assert not ctrl._supervise(obs, st, np.array([True]))[0]
    obs[0, dc.OBS_SPRING_AMPLITUDE] = 7.70 / ctrl.amplitude_scale
    assert ctrl._supervise(obs, st, np.array([False]))[0] == brakes


@pytest.mark.parametrize(
    "kwargs, needle",
    [({"lookahead_sign_hold": -1}, "lookahead_sign_hold"), ({"forcing_sign_hold": 1.5}, "forcing_sign_hold")],
)
def test_sign_hold_options_are_refused_with_the_value(kwargs, needle):
    with pytest.raises(UserInputError, match=needle) as info:
        CorrectedMPCController(P, **kwargs)
    assert repr(next(iter(kwargs.values()))) in str(info.value)
