"""Stable-Baselines3 ``VecEnv`` over the batched VibroBot engine: PPO trains without subprocesses.

All copies advance in one parallel compiled call (the same kernel as the Gymnasium env).
SB3's conventions apply: a copy that is truncated is reset in the same step, its last
observation is ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``
is True.  Seeding follows SB3: ``seed(s)`` makes copy ``i`` use ``s + i`` at the next reset,
so copy ``i`` reproduces ``gym.make("vibrobot_env/VibroBot-v1")`` reset with ``seed=s + i``.

Wrap it with ``VecMonitor`` for episode statistics (``make_sb3_vec_env`` does).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from vibrobot_env.envs import EngineObservation, VibroBotEngine, VibroBotEnv, action_space
from vibrobot_env.registration import ENV_ID


class VibroBotSB3VecEnv(EngineObservation, VecEnv):
    """``num_envs`` VibroBot-v1 copies as one SB3 ``VecEnv`` (see the module docstring)."""

    def __init__(self, num_envs: int, config: dict[str, Any] | None = None):
        self.engine = VibroBotEngine(num_envs, config)
        self.config = self.engine.config
        self.render_mode = None
        obs_space, act_space = self.engine.obs_layout.space(), action_space()
        self.copies = [EngineCopy(self.engine, i, obs_space, act_space) for i in range(num_envs)]
        super().__init__(num_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            _, self.reset_infos[i] = self.engine.reset_one(i, self._seeds[i], self._options[i] or None)
        self._reset_seeds()
        self._reset_options()
        return self.engine.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions).reshape(self.num_envs, 2)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        obs, rewards, terminated, truncated = self.engine.step_all(self._actions)
        self._actions = None
        infos: list[dict[str, Any]] = [self.engine.info(i) for i in range(self.num_envs)]
        dones = terminated | truncated
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = obs[i].copy()
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            obs[i], self.reset_infos[i] = self.engine.reset_one(int(i))
        self.engine.obs[:] = obs
        return obs.copy(), rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.engine.close()

    def _indices(self, indices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    # Like DummyVecEnv, the per-env calls go to one object per copy (EngineCopy).
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [self.copies[i].get_wrapper_attr(attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for i in self._indices(indices):
            setattr(self.copies[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [
            self.copies[i].get_wrapper_attr(method_name)(*method_args, **method_kwargs)
            for i in self._indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]


class EngineCopy:
    """One copy of the adapter's engine, standing where DummyVecEnv has an env object.

    ``get_attr``, ``set_attr`` and ``env_method`` act on these: attributes of the copy
    (``spec``, ``render_mode``, ``config``, ``params`` of its current episode, the spaces,
    ``metadata``) and of the engine are readable; attributes set through ``set_attr`` are
    stored on the copy; ``reset(seed=None, options=None)`` starts a new episode in this copy.
    """

    metadata = VibroBotEnv.metadata
    render_mode = None

    def __init__(
        self, engine: VibroBotEngine, index: int, observation_space: gym.Space, action_space: gym.Space
    ):
        self.engine = engine
        self.index = index
        self.spec = gym.spec(ENV_ID)
        self.observation_space = observation_space
        self.action_space = action_space

    @property
    def unwrapped(self) -> EngineCopy:
        return self

    @property
    def config(self) -> dict[str, Any]:
        return self.engine.config

    @property
    def params(self) -> Any:
        """The plant parameters of this copy's current episode."""
        return self.engine.episode_params[self.index]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        return self.engine.reset_one(self.index, seed, options)

    def has_wrapper_attr(self, name: str) -> bool:
        return hasattr(self, name) or hasattr(self.engine, name)

    def get_wrapper_attr(self, name: str) -> Any:
        if hasattr(self, name):
            return getattr(self, name)
        if hasattr(self.engine, name):
            return getattr(self.engine, name)
        raise AttributeError(f"VibroBot env copy {self.index} has no attribute {name!r}")

    def set_wrapper_attr(self, name: str, value: Any) -> None:
        setattr(self, name, value)


def make_sb3_vec_env(
    num_envs: int, config: dict[str, Any] | None = None, seed: int | None = None
) -> VecMonitor:
    """The SB3 adapter wrapped in ``VecMonitor``, seeded (copy i gets ``seed + i``)."""
    venv = VibroBotSB3VecEnv(num_envs, config)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
