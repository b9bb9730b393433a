"""Stable-Baselines3 ``VecEnv`` over the batched VibroBot engine: PPO trains without subprocesses.

All copies advance in one parallel compiled call (the same kernel as the Gymnasium env).
SB3's conventions apply: a copy that is truncated is reset in the same step, its last
observation is ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``
is True.  Seeding follows SB3: ``seed(s)`` makes copy ``i`` use ``s + i`` at the next reset,
so copy ``i`` reproduces ``gym.make("vibrobot_env/VibroBot-v0")`` reset with ``seed=s + i``.

Wrap it with ``VecMonitor`` for episode statistics (``make_sb3_vec_env`` does).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from vibrobot_env.envs import kernel
from vibrobot_env.envs.core import VibroBotCore, check_action


class VibroBotSB3VecEnv(VecEnv):
    """``num_envs`` VibroBot-v0 copies as one SB3 ``VecEnv`` (see the module docstring)."""

    def __init__(self, num_envs: int, config: dict[str, Any] | None = None):
        self.core = VibroBotCore(num_envs, config)
        self.config = self.core.config
        self.render_mode = None
        obs_space = spaces.Box(kernel.OBS_LOW, kernel.OBS_HIGH, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        super().__init__(num_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            _, self.reset_infos[i] = self.core.reset_one(i, self._seeds[i], self._options[i] or None)
        self._reset_seeds()
        self._reset_options()
        return self.core.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_action(np.asarray(actions).reshape(self.num_envs, 2), self.num_envs)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        obs, rewards, truncated = self.core.step_all(self._actions)
        self._actions = None
        infos: list[dict[str, Any]] = [self.core.info(i) for i in range(self.num_envs)]
        for i in np.flatnonzero(truncated):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = True
            obs[i], self.reset_infos[i] = self.core.reset_one(int(i))
        self.core.obs[:] = obs
        return obs.copy(), rewards.astype(np.float32), truncated.copy(), infos

    def close(self) -> None:
        pass

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        if attr_name == "render_mode":
            return [None for _ in self._indices(indices)]
        if not hasattr(self, attr_name) and not hasattr(self.core, attr_name):
            raise AttributeError(f"VibroBotSB3VecEnv has no attribute {attr_name!r}")
        value = getattr(self, attr_name) if hasattr(self, attr_name) else getattr(self.core,
                                                                                   attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        raise AttributeError(f"VibroBotSB3VecEnv does not support setting {attr_name!r}")

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        raise AttributeError(f"VibroBotSB3VecEnv has no per-env method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


def make_sb3_vec_env(num_envs: int, config: dict[str, Any] | None = None,
                     seed: int | None = None) -> VecMonitor:
    """The SB3 adapter wrapped in ``VecMonitor``, seeded (copy i gets ``seed + i``)."""
    venv = VibroBotSB3VecEnv(num_envs, config)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
