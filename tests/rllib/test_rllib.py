"""RLlib's PPO on VibroBot-v1 (scripts/rllib_ppo.py), in ``.venv-rllib`` (gymnasium 1.2.2).

Not collected by the main suite (``norecursedirs`` in pyproject.toml); run it with
``make test-rllib`` (= ``.venv-rllib/bin/python -m pytest tests/rllib``).
"""

from __future__ import annotations

import importlib.util
import math
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("rllib_ppo", ROOT / "scripts" / "rllib_ppo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def ray_local():
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, object_store_memory=128 * 2**20)
    yield ray
    ray.shutdown()


def test_gymnasium_is_rllibs_pin():
    import ray

    assert gym.__version__ == "1.2.2", gym.__version__
    assert tuple(int(x) for x in ray.__version__.split(".")[:2]) >= (2, 40)


def test_registered_env_creator_passes_the_config():
    from ray.tune.registry import ENV_CREATOR, _global_registry

    rl = _script()
    name = rl.register()
    creator = _global_registry.get(ENV_CREATOR, name)
    env = creator({"max_episode_steps": 3, "target": {"kind": "constant"}})
    assert env.spec.id == "vibrobot_env/VibroBot-v1"
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    for _ in range(3):
        obs, reward, terminated, truncated, _ = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert truncated and not terminated and math.isfinite(reward)


@pytest.mark.parametrize("num_env_runners", [0, 1])
def test_ppo_builds_and_trains_one_iteration(ray_local, num_env_runners):
    rl = _script()
    algo = rl.build_config(tiny=True, num_env_runners=num_env_runners, seed=1).build_algo()
    try:
        res = algo.train()
    finally:
        algo.stop()
    assert res["training_iteration"] == 1
    assert res["env_runners"]["num_env_steps_sampled_lifetime"] >= 64
    loss = res["learners"]["default_policy"]["policy_loss"]
    assert math.isfinite(float(loss))
    # 16-step episodes: several completed within the iteration
    assert math.isfinite(float(res["env_runners"]["episode_return_mean"]))
