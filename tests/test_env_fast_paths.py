"""The single env's fast paths give what the plain ones gave: targets drawn as the episode
goes, the compiled reset, and the step result built from one conversion of the output row.

Plausible bugs these catch: a chunked draw that restarts or skips the target stream, a target
row read beyond what was drawn, a reset state that differs from ``make_state``'s Coulomb
decision, a reset observation with a wrong normaliser, a step result whose reward, episode
end or info comes from the wrong slot.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from vibrobot_env import ENV_ID
from vibrobot_env.dynamics import amplitude_of, make_state
from vibrobot_env.envs import data_contract
from vibrobot_env.envs.engine import TARGET_CHUNK
from vibrobot_env.envs.targets import TargetStream

HOLD = np.array([-0.2, -1.0], dtype=np.float32)  # stays inside the envelope for 500+ steps


def test_open_horizon_targets_are_the_streams_whole_draw():
    steps = 3 * TARGET_CHUNK + 17
    env = gym.make(ENV_ID, max_episode_steps=steps + 5)
    _, info = env.reset(seed=4)
    seen = [info["target"]]
    shown = []
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(HOLD)
        assert not (terminated or truncated)
        seen.append(info["target"])
        shown.append(float(obs[data_contract.OBS_TARGET_VELOCITY]))
    engine = env.unwrapped.engine
    # the same stream, drawn in one call (its generator is seeded as reset seeds it)
    rng = np.random.default_rng(4)
    whole = TargetStream(
        np.random.default_rng(rng.integers(2**63)), engine.config["target"], engine.target_range
    )
    expected = whole.take(steps + 1)
    np.testing.assert_array_equal(seen[1:], expected[:steps])  # scored against
    v_top = engine.scales.velocity
    np.testing.assert_allclose(shown, (expected[1 : steps + 1] / v_top).astype(np.float32), rtol=0, atol=0)
    assert np.isfinite(engine.targets[0, : steps + 1]).all()


def test_targets_not_drawn_yet_are_nan_and_never_read():
    env = gym.make(ENV_ID)
    env.reset(seed=1)
    row = env.unwrapped.engine.targets[0]
    assert np.isfinite(row[:TARGET_CHUNK]).all() and np.isnan(row[TARGET_CHUNK:]).all()
    for _ in range(TARGET_CHUNK + 3):
        _, reward, terminated, _, info = env.step(HOLD)
        assert math.isfinite(reward) and math.isfinite(info["target"]) and not terminated
    assert np.isfinite(row[: 2 * TARGET_CHUNK]).all()


@pytest.mark.parametrize("config", [{}, {"domain_randomization": {"eps": [0.045, 0.06], "beta": [4.0, 4.8]}}])
def test_reset_is_make_states_rest_and_its_observation(config):
    env = gym.make(ENV_ID, config=config)
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        engine = env.unwrapped.engine
        prm = engine.episode_params[0]
        nu = prm.rotor_speed(+1)
        np.testing.assert_array_equal(engine.states[0], make_state(prm, rotor_speeds=(nu, nu)))
        amp = amplitude_of(engine.states[0], nu)
        assert info["amplitude"] == amp and info["X"] == 0.0 and info["time"] == 0.0
        assert obs[data_contract.OBS_SPRING_AMPLITUDE] == np.float32(amp / engine.scales.amplitude)
        assert obs[data_contract.OBS_TARGET_VELOCITY] == np.float32(info["target"] / engine.scales.velocity)
        assert obs[data_contract.OBS_MEAN_VELOCITY] == 0.0 and obs[data_contract.OBS_DETUNING_SIGN] == 1.0
        np.testing.assert_array_equal(engine.copy_params[0, data_contract.P_EPS], prm.eps)


def test_reset_with_a_state_keeps_it():
    env = gym.make(ENV_ID)
    state = [0.1, -0.2, 0.0, 0.3, 0.0, 1.0]
    obs, info = env.reset(seed=0, options={"state": state})
    st_ = env.unwrapped.engine.states[0]
    np.testing.assert_array_equal(st_[:6], state)
    assert info["X"] == pytest.approx(-0.05) and info["deflection"] == pytest.approx(-0.3)


def test_step_result_is_episode_end_and_the_info_table():
    rng = np.random.default_rng(0)
    for horizon in (math.inf, 7):
        for _ in range(20):
            row = rng.normal(size=data_contract.N_OUTPUT)
            row[data_contract.O_TERMINAL_EVENT] = rng.integers(0, 3)
            row[data_contract.O_STEPS] = rng.integers(0, 10)
            reward, terminated, truncated, info = data_contract.step_result(row, horizon)
            want_term, want_trunc = data_contract.episode_end(
                row[data_contract.O_TERMINAL_EVENT], row[data_contract.O_STEPS], horizon
            )
            assert reward == row[data_contract.O_REWARD] and type(reward) is float
            assert (terminated, truncated) == (bool(want_term), bool(want_trunc))
            assert type(terminated) is bool and type(truncated) is bool
            assert info == data_contract.info_from_outputs(row)


def test_bench_helpers_measure_what_they_say():
    """`vibrobot bench`'s episode length and reset cost (no timing asserted): a random policy
    keeps CartPole-v1 up for about 22 steps (a known figure), and a reset costs something."""
    from vibrobot_cli.bench import mean_episode_length, reset_cost

    assert 15 < mean_episode_length(gym.make("CartPole-v1"), 4000) < 30
    assert reset_cost(gym.make(ENV_ID), resets=50) > 0.0


def test_v0_episodes_after_a_full_one_are_reproducible():
    """A closed horizon never grows its targets: a v0 episode run to truncation (and a step
    past it) leaves the next seeded episode the same as a fresh env's (the lazy targets once
    doubled v0's schedule length at the last step, changing every later episode)."""
    action = np.array([0.3, 1.0], dtype=np.float32)

    def episode(env, seed):
        env.reset(seed=seed)
        rewards = []
        for _ in range(200):
            _, r, _, truncated, _ = env.step(action)
            rewards.append(r)
            if truncated:
                break
        return rewards

    env = gym.make("vibrobot_env/VibroBot-v0")
    first = episode(env, 3)
    with pytest.warns(UserWarning, match="already returned terminated = True or truncated = True"):
        env.unwrapped.step(action)  # on past the truncation, as v0 allows (warned)
    again = episode(env, 3)
    fresh = episode(gym.make("vibrobot_env/VibroBot-v0"), 3)
    assert first == fresh and again == fresh
    assert env.unwrapped.engine.targets.shape[1] == env.unwrapped.engine.max_steps


def test_a_target_range_the_observation_cannot_show_is_refused_at_reset_not_construction():
    env = gym.make(ENV_ID, config={"target": {"range": [-50.0, 50.0]}})  # builds
    env.reset(seed=0, options={"target_schedule": 0.01})  # a schedule of its own is fine
    with pytest.raises(ValueError, match="beyond what the observation can show"):
        env.reset(seed=0)
