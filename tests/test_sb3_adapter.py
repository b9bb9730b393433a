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


# ------------------------------------------------ issue 20, item 4: side by side with DummyVecEnv
#: A spring envelope so tight that the first steps reach it (episodes that terminate).
TIGHT = {"envelope": {"rest_length": 0.3, "max_stretch": 0.3}}


def fresh_pair(n: int = 3, seed: int = 5, config=None):
    """The adapter and DummyVecEnv over gym.make envs, seeded alike and reset (copy i: seed + i)."""
    ours = VibroBotSB3VecEnv(n, config)
    kw = {} if config is None else {"config": config}
    dummy = DummyVecEnv([lambda: gym.make(ENV_ID, **kw) for _ in range(n)])
    for venv in (ours, dummy):
        venv.seed(seed)
    np.testing.assert_array_equal(ours.reset(), dummy.reset())
    return ours, dummy


def pump(n: int) -> np.ndarray:
    """The same action for every copy."""
    return np.tile([1.0, 1.0], (n, 1))


def test_terminated_steps_name_their_termination_like_dummy():
    ours, dummy = fresh_pair(config=TIGHT)
    seen = 0
    for _ in range(20):
        o1, r1, d1, i1 = ours.step(pump(3))
        o2, r2, d2, i2 = dummy.step(pump(3))
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(d1, d2)
        for a, b in zip(i1, i2, strict=True):
            assert ("termination" in a) == ("termination" in b)
            if "termination" in b:
                assert a["termination"] == b["termination"]
                seen += 1
        if seen:
            break
    assert seen, "no episode reached the envelope: the test needs one"
    ours.close()
    dummy.close()


@pytest.mark.parametrize("shape", [(6,), (2, 3), (3, 2, 1), (3,)])
def test_actions_of_the_wrong_shape_are_refused_like_dummy(shape):
    ours, dummy = fresh_pair()
    actions = np.zeros(shape)
    with pytest.raises(Exception):  # noqa: B017 - the reference raises whatever its env raises
        dummy.step(actions)
    with pytest.raises(ValueError, match=r"shape \(3, 2\)"):
        ours.step(actions)
    ours.close()
    dummy.close()


def test_set_attr_max_episode_steps_is_refused_not_ignored():
    ours, dummy = fresh_pair(1)
    dummy.set_attr("_max_episode_steps", 10)
    dones = [dummy.step(np.zeros((1, 2)))[2][0] for _ in range(10)]
    assert dones == [False] * 9 + [True]  # the reference truncates after 10 steps
    with pytest.raises(ValueError, match="max_episode_steps"):
        ours.set_attr("_max_episode_steps", 10)
    with pytest.raises(ValueError, match="max_episode_steps"):
        ours.set_attr("max_episode_steps", 10)
    # a new attribute of the user's own is stored, as in DummyVecEnv
    ours.set_attr("note", "x")
    assert ours.get_attr("note") == ["x"]
    ours.close()
    dummy.close()


def test_np_random_render_and_step_through_the_per_env_interface_like_dummy():
    ours, dummy = fresh_pair()
    got, ref = ours.get_attr("np_random"), dummy.get_attr("np_random")
    assert len(got) == len(ref) == 3
    assert all(isinstance(g, np.random.Generator) for g in got + ref)
    with pytest.warns(UserWarning, match="render_mode") as record:
        assert ours.env_method("render") == dummy.env_method("render") == [None] * 3
    assert len(record) == 6  # each copy warns, as each gym.make env does
    action = np.array([0.3, -1.0])
    got = ours.env_method("step", action, indices=[1])
    ref = dummy.env_method("step", action, indices=[1])
    assert len(got) == len(ref) == 1
    (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = got[0], ref[0]
    np.testing.assert_array_equal(o1, o2)
    assert (r1, te1, tr1) == (r2, te2, tr2)
    assert i1.keys() == i2.keys()
    # the vector step afterwards continues from there in both
    np.testing.assert_array_equal(ours.step(pump(3))[0], dummy.step(pump(3))[0])
    ours.close()
    dummy.close()
