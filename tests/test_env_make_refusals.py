"""Issue 20 item 2 through ``gym.make``: a refused ``reset`` or ``step`` leaves the episode as
it was, Gymnasium's own wrappers included (vibrobot_env.envs.refused_calls).

The reference is an env made the same way, with the same seed and actions, that never got
the refused call; episode lengths are counted here, step by step, not read from the env.
"""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vibrobot_env import ENV_ID
from vibrobot_env.registration import ENV_ID_V0

NAN = float("nan")
SEED = 3
REFUSED_RESET = {"options": {"target_schedule": NAN}}


def action(k: int) -> np.ndarray:
    return np.array([np.sin(0.3 * k), 1.0], dtype=np.float32)


def episode(env, refuse_at=None, refusal=lambda env: env.reset(**REFUSED_RESET), limit=10_000):
    """Reset with SEED, step until the episode ends (refusing at step ``refuse_at``); returns
    the steps taken and every (obs, reward, terminated, truncated)."""
    env.reset(seed=SEED)
    rows = []
    for k in range(limit):
        if k == refuse_at:
            with pytest.raises((ValueError, TypeError, gym.error.Error)):
                refusal(env)
        obs, reward, terminated, truncated, _ = env.step(action(k))
        rows.append((obs.tobytes(), reward, terminated, truncated))
        if terminated or truncated:
            return k + 1, rows
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize(
    ("make_kwargs", "steps", "refuse_at"),
    [({"max_episode_steps": 20}, 20, 15), ({}, 200, 190), ({"max_episode_steps": 7}, 7, 0)],
    ids=["override_20", "registered_200", "override_7_at_start"],
)
def test_refused_reset_keeps_the_episode_length_through_make(make_kwargs, steps, refuse_at):
    """The issue's case: refused at step 15 of 20, the episode ran 35 steps on main."""
    config = {"target": {"kind": "constant"}}  # no envelope hit: the episode runs to its end
    expected = episode(gym.make(ENV_ID, config=config, **make_kwargs))
    got = episode(gym.make(ENV_ID, config=config, **make_kwargs), refuse_at)
    assert expected[0] == steps
    assert got == expected


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(steps=st.integers(1, 12), data=st.data())
def test_refused_calls_anywhere_keep_the_episode_through_make(steps, data):
    refuse_at = data.draw(st.integers(0, steps - 1))
    refusal = data.draw(
        st.sampled_from(
            [
                lambda env: env.reset(**REFUSED_RESET),
                lambda env: env.reset(seed=-1),
                lambda env: env.reset(options={"state": [0.0, 40.0, 0, 0, 0, 0]}),
                lambda env: env.step(np.array([NAN, 1.0], dtype=np.float32)),
                lambda env: env.step([0.5, "1"]),
            ]
        )
    )
    expected = episode(gym.make(ENV_ID, max_episode_steps=steps))
    got = episode(gym.make(ENV_ID, max_episode_steps=steps), refuse_at, refusal)
    assert got == expected
    assert len(got[1]) == steps


def test_refused_reset_restores_the_time_limits_count():
    env = gym.make(ENV_ID, max_episode_steps=20)
    env.reset(seed=SEED)
    for k in range(15):
        env.step(action(k))
    with pytest.raises(ValueError):
        env.reset(**REFUSED_RESET)
    assert env.get_wrapper_attr("_elapsed_steps") == 15


@pytest.mark.parametrize("env_id", [ENV_ID, ENV_ID_V0])
def test_step_after_a_refused_first_reset_needs_a_reset(env_id):
    """The env was never reset: step is refused as before any reset (Gymnasium's
    ResetNeeded), and the passive checker still checks the first reset that succeeds and the
    first step (on main its step check failed with a TypeError for ever after)."""
    env = gym.make(env_id)
    with pytest.raises(ValueError):
        env.reset(**REFUSED_RESET)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(action(0))
    checker = _checker(env)
    assert not checker.checked_reset and not checker.checked_step
    fresh = gym.make(env_id)
    for e in (env, fresh):
        e.reset(seed=SEED)
    for k in range(3):
        a, b = env.step(action(k)), fresh.step(action(k))
        assert a[0].tobytes() == b[0].tobytes() and a[1:4] == b[1:4]
    assert checker.checked_reset and checker.checked_step


def test_refused_first_step_is_still_checked_later():
    env = gym.make(ENV_ID)
    env.reset(seed=SEED)
    with pytest.raises(ValueError):
        env.step(np.array([NAN, 0.0], dtype=np.float32))
    checker = _checker(env)
    assert not checker.checked_step
    env.step(action(0))
    assert checker.checked_step


def test_the_spec_the_stack_and_make_vec_stay_what_they_were():
    env = gym.make(ENV_ID, max_episode_steps=20)
    assert env.spec.max_episode_steps == 20 and gym.make(ENV_ID).spec.max_episode_steps == 200
    assert [type(w).__name__ for w in _stack(env)] == ["TimeLimit", "OrderEnforcing", "PassiveEnvChecker"]
    assert gym.spec(ENV_ID).additional_wrappers == ()  # make_vec's vector entry point refuses any
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert type(venv).__name__ == "VibroBotVectorEnv"


def test_a_refused_reset_restores_only_the_wrappers_that_passed_it_down():
    """A second TimeLimit around the same env, not in the refused call, keeps its count."""
    env = gym.make(ENV_ID, max_episode_steps=20)
    other = gym.wrappers.TimeLimit(env.unwrapped, 50)
    env.reset(seed=SEED)
    for k in range(4):
        env.step(action(k))
    other._elapsed_steps = 9
    with pytest.raises(ValueError):
        env.reset(**REFUSED_RESET)
    assert env.get_wrapper_attr("_elapsed_steps") == 4
    assert other._elapsed_steps == 9


def test_a_wrapper_above_time_limit_sees_the_same_episode():
    config = {"target": {"kind": "constant"}}
    wrap = gym.wrappers.RecordEpisodeStatistics
    expected = episode(wrap(gym.make(ENV_ID, config=config, max_episode_steps=12)))
    got = episode(wrap(gym.make(ENV_ID, config=config, max_episode_steps=12)), 5)
    assert got == expected


@pytest.mark.parametrize("how", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))])
def test_a_copied_guard_restores_its_own_wrappers(how):
    env = gym.make(ENV_ID, max_episode_steps=20)
    env.reset(seed=SEED)
    for k in range(15):
        env.step(action(k))
    clone = how(env)
    with pytest.raises(ValueError):
        clone.reset(**REFUSED_RESET)
    assert clone.get_wrapper_attr("_elapsed_steps") == 15
    steps = 15
    while not any(clone.step(action(steps))[2:4]):
        steps += 1
    assert steps + 1 == 20
    assert env.get_wrapper_attr("_elapsed_steps") == 15


def _stack(env):
    out = []
    while isinstance(env, gym.Wrapper):
        out.append(env)
        env = env.env
    return out


def _checker(env):
    (checker,) = [w for w in _stack(env) if isinstance(w, gym.wrappers.PassiveEnvChecker)]
    return checker
