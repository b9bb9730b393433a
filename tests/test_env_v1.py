"""VibroBot-v1: the spring envelope ends episodes, termination never pays, the episode length
is Gymnasium's, the episode contract refuses bad input, and v0 still reproduces the first build.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import vibrobot_env
from tests.data.make_v0_golden import trajectories as v0_trajectories
from vibrobot_env import SpringEnvelope, VibroParams, simulate
from vibrobot_env.config import make_config
from vibrobot_env.envs import data_contract
from vibrobot_env.envs.vibrobot import VibroBotEnv

ENV_ID = "vibrobot_env/VibroBot-v1"
PI_PLUS = np.array([1.0, 1.0], dtype=np.float32)
DATA = Path(__file__).parent / "data"


def toggling(k: int) -> np.ndarray:
    """phi0 = pi with the detuning sign flipped every step: the resonance exploit of v0."""
    return np.array([1.0, 1.0 if k % 2 == 0 else -1.0], dtype=np.float32)


def check_identities(obs: np.ndarray, info: dict, v_top: float, a_scale: float) -> None:
    """The documented observation identities, which hold only if nothing clipped."""
    assert obs[data_contract.OBS_MEAN_VELOCITY] == pytest.approx(info["mean_velocity"] / v_top, abs=1e-5)
    assert obs[data_contract.OBS_TRACKING_ERROR] == pytest.approx(
        obs[data_contract.OBS_TARGET_VELOCITY] - obs[data_contract.OBS_MEAN_VELOCITY], abs=1e-5
    )
    assert obs[data_contract.OBS_SPRING_AMPLITUDE] == pytest.approx(info["amplitude"] / a_scale, abs=1e-5)
    for i in (
        data_contract.OBS_MEAN_VELOCITY,
        data_contract.OBS_TARGET_VELOCITY,
        data_contract.OBS_TRACKING_ERROR,
        data_contract.OBS_SPRING_AMPLITUDE,
        data_contract.OBS_PREVIOUS_MEAN_VELOCITY,
    ):
        assert data_contract.OBS_LOW[i] < obs[i] < data_contract.OBS_HIGH[i] or obs[i] == 0.0


# ----------------------------------------------------------------------------- the envelope
def test_defaults_are_the_prototype_spring_in_metres():
    cfg = make_config()
    assert cfg["version"] == 1
    assert cfg["envelope"] == {
        "rest_length": pytest.approx(0.75 / 0.03),
        "max_stretch": pytest.approx(0.75 / 0.03),
    }
    physical = make_config(
        {
            "plant": {
                "physical": {
                    "M": 0.1,
                    "m": 0.03,
                    "l": 0.03,
                    "omega": 25.0,
                    "k": 0.1,
                    "rest_length": 0.3,
                    "max_stretch": 0.6,
                }
            }
        }
    )
    assert physical["envelope"] == {"rest_length": pytest.approx(10.0), "max_stretch": pytest.approx(20.0)}
    assert physical["plant"]["eps"] == pytest.approx(VibroParams.prototype().eps)


def test_sign_toggling_terminates_with_a_reason_and_identities_hold_every_step():
    for cfg, seed in (({}, 0), ({"domain_randomization": {"beta": [4.0, 5.3]}}, 3)):
        env = gym.make(ENV_ID, config=cfg)
        env.reset(seed=seed)
        engine = env.unwrapped.engine
        v_top, a_scale = engine.scales.velocity, engine.scales.amplitude
        for k in range(200):
            obs, reward, terminated, truncated, info = env.step(toggling(k))
            assert info["amplitude"] / a_scale < data_contract.OBS_HIGH[data_contract.OBS_SPRING_AMPLITUDE]
            check_identities(obs, info, v_top, a_scale)
            if terminated:
                break
        assert terminated and not truncated and k < 20
        assert info["termination"] in ("collision", "over_stretch")
        limit = -25.0 if info["termination"] == "collision" else 25.0
        assert info["deflection"] == pytest.approx(limit, abs=1e-9)  # the state at contact
        assert info["time"] < (k + 1) * engine.config["periods_per_step"] * 2 * math.pi / 1.4
        assert reward < 0.0


def test_contact_instant_and_state_match_simulate_with_the_envelope():
    """Constant controls from phi0 = pi with a tight envelope: the env ends at the instant and
    state that `simulate` (the exact core's own event) reports."""
    params = VibroParams.prototype()
    env = gym.make(ENV_ID, config={"envelope": {"rest_length": 8.0, "max_stretch": 9.0}})
    env.reset(seed=0, options={"state": [0, 0, 0, 0, 0.0, math.pi], "target_schedule": 1.0})
    for _ in range(200):
        _, _, terminated, _, info = env.step(PI_PLUS)
        if terminated:
            break
    assert terminated
    traj = simulate(
        params, math.pi, +1, np.linspace(0, info["time"] + 50, 4001), envelope=SpringEnvelope(8.0, 9.0)
    )
    assert traj.event == info["termination"]
    assert info["time"] == pytest.approx(traj.event_time, abs=1e-9)
    assert info["X"] == pytest.approx(0.5 * (traj.final_state[0] + traj.final_state[1]), abs=1e-8)


def test_terminated_copies_are_frozen_and_the_step_after_warns_once():
    env = VibroBotEnv(config={"envelope": {"rest_length": 5.0, "max_stretch": 5.0}})
    env.reset(seed=0)
    for k in range(100):
        obs, _, terminated, _, _ = env.step(toggling(k))
        if terminated:
            break
    state = env.engine.states[0].copy()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        again = [env.step(PI_PLUS) for _ in range(3)]
    assert sum("already returned terminated" in str(w.message) for w in caught) == 1
    for o, r, term, trunc, info in again:
        np.testing.assert_array_equal(o, obs)
        assert r == 0.0 and term and not trunc and info["termination"]
    np.testing.assert_array_equal(env.engine.states[0], state)  # not integrated past contact
    env.reset(seed=1)
    env.step(PI_PLUS)  # a fresh episode steps normally again


# ----------------------------------------------------------------------------- termination never pays
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    steps=st.integers(0, 30),
    target=st.floats(-3.0, 3.0),
    weight=st.floats(0.0, 0.3),
)
def test_terminating_scores_below_standing_still_for_the_rest(seed, steps, target, weight):
    """From a reachable state (random controls for a while), the step that ends the episode at
    the envelope returns less than standing still for the rest of the episode, whose return
    under v1's reward (the improvement over standing still) is 0."""
    env = VibroBotEnv(config={"reward": {"control_change_weight": weight}})
    env.reset(seed=seed, options={"target_schedule": target})
    rng = np.random.default_rng(seed)
    terminated = False
    for _ in range(steps):
        _, reward, terminated, _, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        if terminated:
            break
    k = 0
    while not terminated:
        _, reward, terminated, _, _ = env.step(toggling(k))
        k += 1
        assert k < 200
    standing_still_return = 0.0  # (|r| - |0 - r|) / v_top = 0 per remaining step
    assert reward < standing_still_return - 0.999  # at least the terminal penalty (1) below


def test_reward_is_the_improvement_over_standing_still():
    env = VibroBotEnv()
    env.reset(seed=0, options={"state": [0, 0, 0, 0, 0.0, math.pi], "target_schedule": 2.0})
    v_top = env.engine.scales.velocity
    for _ in range(5):
        _, reward, _, _, info = env.step(PI_PLUS)
        v = info["mean_velocity"]
        assert reward == pytest.approx((abs(2.0) - abs(v - 2.0)) / v_top, abs=1e-12)


# ----------------------------------------------------------------------------- the episode length
def test_episode_length_is_the_spec_and_make_max_episode_steps_works():
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 200
    long = gym.make(ENV_ID, max_episode_steps=500, config={"target": {"kind": "steps"}})
    assert long.spec.max_episode_steps == 500
    long.reset(seed=2)
    n = 0
    while True:
        _, _, terminated, truncated, info = long.step(np.array([-0.2, -1.0], dtype=np.float32))
        n += 1
        assert not terminated
        if truncated:
            break
    assert n == 500
    targets = long.unwrapped.engine.targets[0, :500]
    changes = np.flatnonzero(np.diff(targets) != 0)
    assert changes.size >= 5 and changes.max() > 300  # the schedule spans all 500 steps


def test_time_wrappers_see_the_horizon():
    from gymnasium.wrappers import TimeAwareObservation

    assert TimeAwareObservation(gym.make(ENV_ID, max_episode_steps=321)).max_timesteps == 321
    assert TimeAwareObservation(gym.make(ENV_ID)).max_timesteps == 200
    contrib = pytest.importorskip("sb3_contrib.common.wrappers")
    assert contrib.TimeFeatureWrapper(gym.make(ENV_ID, max_episode_steps=77))._max_steps == 77


def test_make_vec_episode_length():
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point", max_episode_steps=7)
    venv.reset(seed=0)
    flags = [venv.step(np.zeros((2, 2), dtype=np.float32))[3] for _ in range(7)]
    assert [bool(f.all()) for f in flags] == [False] * 6 + [True]
    with pytest.raises(ValueError, match="max_episode_steps"):
        gym.make_vec(
            ENV_ID,
            num_envs=2,
            vectorization_mode="vector_entry_point",
            max_episode_steps=7,
            config={"max_episode_steps": 9},
        )


def test_single_env_refuses_a_config_horizon_that_the_time_limit_would_contradict():
    with pytest.raises(ValueError, match=r"max_episode_steps=300"):
        gym.make(ENV_ID, config={"max_episode_steps": 300})


def test_same_seed_same_schedule_however_long_the_episode():
    a = gym.make(ENV_ID, max_episode_steps=1000)
    b = gym.make(ENV_ID, max_episode_steps=50)
    a.reset(seed=9)
    b.reset(seed=9)
    for _ in range(40):
        oa = a.step(PI_PLUS)[0]
        ob = b.step(PI_PLUS)[0]
        np.testing.assert_array_equal(oa, ob)


# ----------------------------------------------------------------------------- bad input at reset
def test_reset_validates_params_like_the_constructor():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="reset option 'params'.*rotor speed"):
        env.reset(seed=0, options={"params": VibroParams(0.05, 0.3, 4.41, 2.0)})
    with pytest.raises(ValueError, match="reset option 'params'"):
        env.reset(seed=0, options={"params": {"alpha": 0.6}})


def test_reset_refuses_targets_the_observation_cannot_show():
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=r"target velocity 100 "):
        env.reset(seed=0, options={"target_schedule": 100.0})
    with pytest.raises(ValueError, match=r"target velocity 40 "):
        env.reset(seed=0, options={"target_schedule": [(0, 1.0), (5, -40.0)]})


@pytest.mark.parametrize(
    "override, message",
    [
        (
            {"plant": {"physical": {"M": 0.1, "m": 0.03, "l": 0.03, "omega": 25.0, "k": 0.1}, "eps": 0.05}},
            "cannot be combined",
        ),
        (
            {
                "plant": {
                    "physical": {"M": 0.1, "m": 0.03, "l": 0.03, "omega": 25.0, "k": 0.1, "rest_length": 0.5}
                },
                "envelope": {"rest_length": 10.0},
            },
            "cannot be combined",
        ),
        ({"plant": {"eps": "0.05"}}, "must be a number"),
        ({"envelope": {"rest_length": -1.0}}, "envelope.rest_length"),
        ({"max_episode_steps": 10**9}, "max_episode_steps"),
        ({"periods_per_step": 10**6}, "periods_per_step"),
        ({"target": {"min_hold": 10, "max_hold": 5}}, "target.max_hold"),
        ({"version": 0}, "does not match"),
    ],
)
def test_bad_v1_config_names_the_key(override, message):
    with pytest.raises(ValueError, match=message):
        VibroBotEnv(config=override)


def test_numpy_numbers_are_accepted():
    cfg = make_config(
        {"periods_per_step": np.int64(2), "phase_slew": np.float32(0.1), "plant": {"eps": np.float64(0.05)}}
    )
    assert cfg["periods_per_step"] == 2


# ----------------------------------------------------------------------------- checkers and v0
def test_env_checkers_are_silent_on_v1_made_from_outside():
    import subprocess
    import sys

    code = (
        "import warnings, gymnasium as gym\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "warnings.simplefilter('error')\n"
        "env = gym.make('vibrobot_env:vibrobot_env/VibroBot-v1')\n"
        "check_env(env.unwrapped)\n"
        "from stable_baselines3.common.env_checker import check_env as sb3_check\n"
        "sb3_check(gym.make('vibrobot_env:vibrobot_env/VibroBot-v1'), warn=True)\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("ok")


def test_v0_reproduces_the_first_build_bit_for_bit():
    golden = np.load(DATA / "v0_golden.npz")
    now = v0_trajectories()
    assert set(golden.files) == set(now)
    for key in golden.files:
        np.testing.assert_array_equal(now[key], golden[key], err_msg=key)


def test_env_ids():
    assert vibrobot_env.ENV_ID == ENV_ID
    assert "vibrobot_env/VibroBot-v0" in gym.registry


def test_invalid_slew_is_refused_before_the_exact_map_is_computed(monkeypatch):
    from vibrobot_env.envs import engine as engine_module

    def no_map(params):
        raise AssertionError("the exact map was computed before the config was validated")

    monkeypatch.setattr(engine_module, "plant_scales", no_map)
    with pytest.raises(ValueError, match="domain_randomization"):
        VibroBotEnv(config={"plant": {"eps": 0.06}, "domain_randomization": {"alpha": [0.40, 0.50]}})


def test_failure_messages_say_what_failed():
    from vibrobot_env.dynamics import STATUS_DEGENERATE, STATUS_TOO_MANY_SWITCHES

    engine = VibroBotEnv().engine
    too_many = str(engine._failure(0, STATUS_TOO_MANY_SWITCHES, np.zeros(2)))
    degenerate = str(engine._failure(0, STATUS_DEGENERATE, np.zeros(2)))
    assert "switches accumulated" in too_many and "degenerate" not in too_many
    assert "degenerate contact" in degenerate and "accumulated" not in degenerate
