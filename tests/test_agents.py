"""Policies of agents/: predict contract, open-loop steady velocities, feedback, baselines."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import PROTOTYPE as P
from conftest import ROOT

from agents.controllers import (
    OBS_SIZE,
    AveragedModelController,
    ConstantPolicy,
    ExactMapController,
    FeedbackController,
    FeedbackGains,
    RandomPolicy,
    TabulatedInverse,
)
from agents.evaluation.metrics import segments, tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from vibrobot_env import controls_for_velocity
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.vibrobot import action_to_controls


@pytest.fixture(scope="module")
def core():
    return VibroBotEngine(1, None)


@pytest.fixture(scope="module")
def vmap():
    from vibrobot_env.exact_map import exact_velocity_map

    return exact_velocity_map(P)


@pytest.fixture(scope="module")
def policies(core):
    return [
        AveragedModelController.from_env(core),
        ExactMapController.from_env(core),
        FeedbackController.from_env(core),
        RandomPolicy(1),
        ConstantPolicy(),
    ]


def _obs(n, rng):
    low = np.array([-1, -1, -2, 0, -1, -1, -1, 0], dtype=np.float32)
    high = np.array([1, 1, 2, 2, 1, 1, 1, 1], dtype=np.float32)
    return rng.uniform(low, high, (n, OBS_SIZE)).astype(np.float32)


# ------------------------------------------------------------------------- predict contract
def test_predict_single_and_batched(policies):
    rng = np.random.default_rng(0)
    obs = _obs(5, rng)
    for pol in policies:
        a, state = pol.predict(obs[0])
        assert a.shape == (2,) and a.dtype == np.float32
        assert np.all(np.abs(a) <= 1.0)
        ab, state_b = pol.predict(obs, episode_start=np.ones(5, dtype=bool))
        assert ab.shape == (5, 2) and ab.dtype == np.float32
        if pol.state_size:
            assert state.shape == (pol.state_size,)
            assert state_b.shape == (5, pol.state_size)
        else:
            assert state is None and state_b is None
        if not isinstance(pol, RandomPolicy):
            # a batch gives the same actions as its rows one by one (fresh episodes)
            rows = np.array([pol.predict(o, episode_start=True)[0] for o in obs])
            np.testing.assert_allclose(ab, rows, atol=1e-6)


def test_predict_rejects_bad_observations(policies):
    for pol in policies:
        with pytest.raises(ValueError, match="shape"):
            pol.predict(np.zeros(7))
        with pytest.raises(ValueError, match="finite"):
            pol.predict(np.full(8, np.nan))


def test_open_loop_controllers_read_target_from_observation(core, vmap):
    v_top = core.scales.velocity
    targets = np.array([-2.0, -0.7, 0.5, 1.5, 2.8])
    obs = np.zeros((targets.size, OBS_SIZE), dtype=np.float32)
    obs[:, 1] = targets / v_top
    avg = AveragedModelController.from_env(core).predict(obs)[0]
    ref = controls_for_velocity(P, obs[:, 1].astype(np.float64) * v_top)
    for a, phi, s in zip(avg, ref.phi0, ref.detuning_sign, strict=True):
        phase, sign = action_to_controls(a)
        assert phase == pytest.approx(phi, abs=1e-6) and sign == s
    ex = ExactMapController.from_env(core).predict(obs)[0]
    for a, v in zip(ex, obs[:, 1].astype(np.float64) * v_top, strict=True):
        phase, sign = action_to_controls(a)
        assert vmap.velocity(phase, sign) == pytest.approx(v, abs=2e-6 * v_top)


def test_feedback_state_resets_on_episode_start(core):
    fb = FeedbackController.from_env(core)
    obs = np.zeros((2, OBS_SIZE), dtype=np.float32)
    obs[:, 1] = 0.5
    _, st = fb.predict(obs, episode_start=[True, True])
    obs2 = obs.copy()
    obs2[:, 0] = 0.45  # steady 0.05 v_top too slow: the integrator moves
    obs2[:, 6] = 0.45
    _, st = fb.predict(obs2, state=st, episode_start=[False, False])
    assert np.all(st[:, 0] > 0.0)
    a, st2 = fb.predict(obs2, state=st, episode_start=[True, False])
    assert st2[0, 0] == 0.0 and st2[1, 0] > st[1, 0]
    with pytest.raises(ValueError, match="episode_start"):
        fb.predict(obs2, state=st, episode_start=[True, False, True])


def test_tabulated_inverse_matches_exact_inverse(vmap):
    inv = TabulatedInverse(vmap.controls_for, vmap.v_min, vmap.v_max)
    v = np.linspace(vmap.v_min, vmap.v_max, 997)
    phi, sign = inv(v)
    assert np.max(np.abs(vmap.velocity(phi, sign) - v)) < 2e-3


def test_gain_arrays_broadcast():
    g = FeedbackGains(ki=np.array([0.1, 0.2, 0.3]))
    arr = g.as_arrays(3)
    assert arr["ki"].tolist() == [0.1, 0.2, 0.3] and arr["kp"].shape == (3,)
    with pytest.raises(ValueError, match="ki"):
        g.as_arrays(4)


def test_constant_and_random_baselines():
    c = ConstantPolicy(phi0=math.pi / 2, detuning_sign=-1)
    a, _ = c.predict(np.zeros(8))
    assert action_to_controls(a) == (pytest.approx(math.pi / 2), -1)
    r1, r2 = RandomPolicy(3), RandomPolicy(3)
    obs = np.zeros((4, 8))
    np.testing.assert_array_equal(r1.predict(obs)[0], r2.predict(obs)[0])
    with pytest.raises(ValueError):
        ConstantPolicy([0.0, 0.0], phi0=1.0)


# ------------------------------------------------------------------------- closed loop
def test_averaged_controller_lands_where_the_exact_map_says(core, vmap):
    """Open loop, the averaged controller settles at the exact map's velocity of its
    controls -- not at the target: that is the averaged model's steady-state error."""
    targets = [-1.5, 1.0, 2.0]
    ro = rollout(AveragedModelController.from_env(core), [Episode(v, 0) for v in targets], None, steps=40)
    for i, v in enumerate(targets):
        c = controls_for_velocity(P, v)
        expected = vmap.velocity(c.phi0, c.detuning_sign)
        steady = ro.velocity[i, -5:].mean()
        assert steady == pytest.approx(expected, abs=0.01)
        assert abs(expected - v) > 0.15  # the averaged model is off by > 0.15


def test_corrected_controller_lands_near_the_target_where_the_paper_s_does_not(core, vmap):
    """Open loop on the nominal plant: the corrected theory's controls settle within 0.05
    (0.016 v_top) of the target by the exact map (an independent reference), where the
    paper's theory misses by more than 0.15 (issue 23: corrected model within 0.0072 v_top)."""
    from agents.controllers import CorrectedAveragedController

    targets = [-1.5, 1.0, 2.0]
    policy = CorrectedAveragedController.from_env(core)
    ro = rollout(policy, [Episode(v, 0) for v in targets], None, steps=40)
    for i, v in enumerate(targets):
        phi0, sign = policy.inverse(np.array([v]))
        assert vmap.velocity(float(phi0[0]), int(sign[0])) == pytest.approx(v, abs=0.05)
        assert ro.velocity[i, -5:].mean() == pytest.approx(v, abs=0.05)
        c = controls_for_velocity(P, v)
        assert abs(vmap.velocity(c.phi0, c.detuning_sign) - v) > 0.15


def test_feedback_removes_the_steady_state_error(core):
    targets = [-1.5, 1.0, 2.0]
    episodes = [Episode(v, 0) for v in targets]
    avg = rollout(AveragedModelController.from_env(core), episodes, None, steps=60)
    fb = rollout(FeedbackController.from_env(core, feedforward="averaged"), episodes, None, steps=60)
    for i, v in enumerate(targets):
        assert abs(avg.velocity[i, -5:].mean() - v) > 0.15
        assert fb.velocity[i, -5:].mean() == pytest.approx(v, abs=0.02)


def test_feedback_on_an_off_nominal_plant(core):
    """A plant with 20 % more friction and another detuning: the exact map is off, the
    feedback controller still converges to the target."""
    plant = P.replace(eps=0.062, beta=3.8, delta=1.15)
    episodes = [Episode(v, 0, params=plant) for v in (-1.2, 1.5)]
    ex = rollout(ExactMapController.from_env(core), episodes, None, steps=60)
    fb = rollout(FeedbackController.from_env(core), episodes, None, steps=60)
    for i, v in enumerate((-1.2, 1.5)):
        assert abs(fb.velocity[i, -5:].mean() - v) < 0.03
        assert abs(fb.velocity[i, -5:].mean() - v) < abs(ex.velocity[i, -5:].mean() - v)


def test_metrics_on_a_synthetic_rollout():
    from agents.evaluation.rollout import Rollout

    t = np.arange(1, 11, dtype=float) * 20.0
    target = np.array([[1.0] * 5 + [-1.0] * 5])
    vel = np.array([[0.0, 0.5, 1.0, 1.0, 1.0, 0.0, -1.0, -1.0, -1.0, -1.0]])
    phase = np.array([[1.0] * 5 + [2.0] * 5])
    sign = np.array([[1] * 5 + [-1] * 5])
    ro = Rollout(vel, target, phase, phase, sign, t[None], vel, vel, vel, [P], v_top=2.0)
    m = tracking_metrics(ro, settle_band=0.05, steady_window=2)
    assert m["mean_abs_error"][0] == pytest.approx((0.5 + 0.25 + 0.5) / 10)
    assert m["steady_state_error"][0] == 0.0
    # settles at step 2 of segment 1 (t = 40 from its start at 0) and step 1 of segment 2
    assert m["settling_time"][0] == pytest.approx((40.0 + 20.0) / 2)
    assert m["control_changes"][0] == 1 and m["sign_changes"][0] == 1
    assert segments(target[0]) == [(0, 5), (5, 10)]


def test_default_gains_are_the_tuned_gains():
    """FeedbackGains() is the result of the tuning (its log agents/feedback_tuning.json), the
    tuning starts from TUNING_START (the log's start), and one changed gain changes only it."""
    from agents.controllers.feedback import TUNED_GAINS
    from agents.controllers.tuning import TUNING_START

    log = json.loads((ROOT / "agents" / "feedback_tuning.json").read_text())
    best = {k: float(v) for k, v in log["best"].items()}  # "inf" is stored as a string
    assert FeedbackGains().to_dict() == best
    assert TUNED_GAINS == FeedbackGains()
    assert TUNING_START.to_dict() == {k: float(v) for k, v in log["start"].items()}
    changed = FeedbackGains(ki=0.3).to_dict()
    assert {k for k in best if changed[k] != best[k]} == {"ki"}
    assert FeedbackController(P, gains=FeedbackGains(ki=0.3)).gains.kp == best["kp"]


def test_evaluation_package_names_the_rollout_function_whatever_was_imported_first():
    """``from agents.evaluation import rollout`` is the function even after the submodule
    ``agents.evaluation.rollout`` was imported (a lazy re-export returned the module)."""
    import subprocess
    import sys

    code = (
        "import agents.evaluation.rollout\n"
        "from agents.evaluation import rollout, tracking_metrics\n"
        "assert callable(rollout) and rollout.__name__ == 'rollout', rollout\n"
        "assert tracking_metrics.__module__ == 'agents.evaluation.metrics'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
