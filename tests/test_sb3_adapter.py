"""The SB3 adapter's per-env interface behaves like SB3's own DummyVecEnv over gym.make envs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

from agents.rl.sb3_vec_env import VibroBotSB3VecEnv
from vibrobot_env import ENV_ID


@pytest.fixture(scope="module")
def pair():
    ours = VibroBotSB3VecEnv(3)
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(3)])
    yield ours, dummy
    ours.close()
    dummy.close()


def test_get_attr_spec_and_render_mode_like_dummy(pair):
    ours, dummy = pair
    for name in ("spec", "render_mode"):
        got, ref = ours.get_attr(name), dummy.get_attr(name)
        assert len(got) == len(ref) == 3
        if name == "spec":
            assert [s.id for s in got] == [s.id for s in ref] == [ENV_ID] * 3
            assert got[0].max_episode_steps == ref[0].max_episode_steps
        else:
            assert got == ref
    assert ours.get_attr("spec", indices=[2])[0].id == ENV_ID
    with pytest.raises(AttributeError):
        ours.get_attr("no_such_attribute")
    with pytest.raises(AttributeError):
        dummy.get_attr("no_such_attribute")


def test_set_attr_then_get_attr_per_index(pair):
    ours, dummy = pair
    for venv in pair:
        venv.set_attr("my_flag", 7, indices=[0, 2])
        venv.set_attr("my_flag", 1, indices=1)
        assert venv.get_attr("my_flag") == [7, 1, 7]
    assert ours.get_attr("params", indices=0)[0] == dummy.get_attr("params", indices=0)[0]


def test_env_method_reset_gives_the_single_env_observation(pair):
    ours, dummy = pair
    got = ours.env_method("reset", seed=11, indices=[1])
    ref = dummy.env_method("reset", seed=11, indices=[1])
    np.testing.assert_array_equal(got[0][0], ref[0][0])
    assert got[0][1] == ref[0][1]


def test_wrappers_forward_the_interface():
    venv = VecNormalize(VecMonitor(VibroBotSB3VecEnv(2)))
    assert [s.id for s in venv.get_attr("spec")] == [ENV_ID] * 2
    venv.set_attr("tag", "x")
    assert venv.get_attr("tag") == ["x", "x"]
    venv.close()
