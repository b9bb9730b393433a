"""Stable-Baselines3 ``VecEnv`` over the batched VibroBot engine: PPO trains without subprocesses.

All copies advance in one parallel compiled call (the same kernel as the Gymnasium env).
SB3's conventions apply: a copy that is truncated is reset in the same step, its last
observation is ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``
is True; a terminated copy's info names its ``"termination"`` (``"collision"`` or
``"over_stretch"``), as the single env's does.  Actions must have shape ``(num_envs, 2)``,
``(num_envs, 1)`` with the velocity action (``ValueError`` otherwise, never a silent
reshape).  The env options of :mod:`vibrobot_env.envs.options` apply as in the single env:
with the privileged one, observations (and ``terminal_observation``) are dicts of arrays
``{"observation": ..., "privileged": ...}``, as ``VecNormalize`` and ``MultiInputPolicy``
take them.  Seeding follows SB3: ``seed(s)`` makes copy ``i`` use ``s + i`` at the next
reset, so copy ``i`` reproduces ``gym.make("vibrobot_env/VibroBot-v1")`` reset with
``seed=s + i``.

The per-env interface (``get_attr``, ``set_attr``, ``env_method``) acts on one
:class:`EngineCopy` per copy, as DummyVecEnv's acts on its envs: ``np_random``, ``reset``,
``step`` (that copy alone, no autoreset) and ``render`` (None: the adapter does not render)
work as on a ``gym.make`` env.  What the copies cannot do alone is refused, not ignored:
``set_attr`` of the episode length (``_max_episode_steps``, ``max_episode_steps``: all copies
share one compiled engine, whose horizon is the config's ``max_episode_steps``) or of any
attribute the copy or the engine defines (except ``np_random``).

Wrap it with ``VecMonitor`` for episode statistics (``make_sb3_vec_env`` does).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecMonitor

from vibrobot_env.envs import EngineObservation, VibroBotEngine, VibroBotEnv
from vibrobot_env.envs.data_contract import TERMINAL_EVENTS, check_action
from vibrobot_env.registration import ENV_ID


class VibroBotSB3VecEnv(EngineObservation, VecEnv):
    """``num_envs`` VibroBot-v1 copies as one SB3 ``VecEnv`` (see the module docstring)."""

    def __init__(self, num_envs: int, config: dict[str, Any] | None = None):
        self.engine = VibroBotEngine(num_envs, config)
        self.config = self.engine.config
        self.render_mode = None
        obs_space, act_space = self.engine.observation_space(), self.engine.options.action_space()
        self.copies = [EngineCopy(self.engine, i, obs_space, act_space) for i in range(num_envs)]
        super().__init__(num_envs, obs_space, act_space)
        self._actions: np.ndarray | None = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        for i in range(self.num_envs):
            _, self.reset_infos[i] = self.engine.reset_one(i, self._seeds[i], self._options[i] or None)
        self._reset_seeds()
        self._reset_options()
        return self.engine.present(self.engine.obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_action(actions, self.num_envs, self.engine.action_size)

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_async() must be called before step_wait()")
        obs, rewards, terminated, truncated = self.engine.step_all(self._actions)
        self._actions = None
        infos: list[dict[str, Any]] = [self.engine.info(i) for i in range(self.num_envs)]
        dones = terminated | truncated
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = self.engine.present(obs[i])
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if terminated[i]:
                infos[i]["termination"] = TERMINAL_EVENTS[infos[i]["terminal_event"]]
            obs[i], self.reset_infos[i] = self.engine.reset_one(int(i))
        self.engine.obs[:] = obs
        return self.engine.present(obs), rewards.astype(np.float32), dones, infos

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
        """Set ``attr_name`` on the copies (see the module docstring for what is refused)."""
        for i in self._indices(indices):
            self.copies[i].set_wrapper_attr(attr_name, value)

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
    (``spec``, ``render_mode``, ``config``, ``params`` of its current episode, ``np_random``
    (the copy's generator), the spaces, ``metadata``) and of the engine are readable;
    ``reset(seed=None, options=None)`` starts a new episode in this copy, ``step(action)``
    steps it alone (no autoreset, as a ``gym.make`` env), ``render()`` returns None.
    ``set_attr`` stores new attributes of the user's own and ``np_random`` (the generator
    this copy's next episodes draw from); it refuses the episode length and everything else
    the copy or the engine defines, which setting would change nothing.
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
        #: The attributes set through ``set_attr`` (the user's own, not the copy's).
        self.user_attributes: set[str] = set()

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
        obs, info = self.engine.reset_one(self.index, seed, options)
        return self.engine.present(obs), info

    @property
    def np_random(self) -> np.random.Generator:
        """The generator of this copy (plants, targets and noise of its episodes)."""
        return self.engine.rngs[self.index]

    @np_random.setter
    def np_random(self, value: np.random.Generator) -> None:
        if not isinstance(value, np.random.Generator):
            raise TypeError(f"np_random must be a numpy Generator, got {type(value).__name__}")
        self.engine.rngs[self.index] = value

    def step(self, action: Any):
        """Step this copy alone: ``(obs, reward, terminated, truncated, info)`` as the single
        env's step (no autoreset: call ``reset`` after the end, as with ``gym.make``)."""
        obs, reward, terminated, truncated, info = self.engine.step_one(self.index, action)
        if terminated:
            info["termination"] = TERMINAL_EVENTS[info["terminal_event"]]
        return self.engine.present(obs), reward, terminated, truncated, info

    def render(self) -> None:
        """None, with the single env's warning: the adapter has no render mode."""
        gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
        return None

    def has_wrapper_attr(self, name: str) -> bool:
        return hasattr(self, name) or hasattr(self.engine, name)

    def get_wrapper_attr(self, name: str) -> Any:
        if hasattr(self, name):
            return getattr(self, name)
        if hasattr(self.engine, name):
            return getattr(self.engine, name)
        raise AttributeError(f"VibroBot env copy {self.index} has no attribute {name!r}")

    def set_wrapper_attr(self, name: str, value: Any) -> None:
        if name in EPISODE_LENGTH_ATTRIBUTES:
            raise ValueError(
                f"set_attr({name!r}): the SB3 adapter's copies share one compiled engine, whose "
                f"episode length is its config's max_episode_steps "
                f"({self.engine.config['max_episode_steps']}); build the adapter with "
                f"config={{'max_episode_steps': {value!r}}} instead"
            )
        if name != "np_random" and name not in self.user_attributes:
            if hasattr(self, name) or hasattr(self.engine, name):
                raise ValueError(
                    f"set_attr({name!r}): {name!r} is the VibroBot env copy's own; setting it "
                    "would not change what the adapter does (build a new adapter instead)"
                )
            self.user_attributes.add(name)
        setattr(self, name, value)


#: The names ``set_attr`` refuses: the episode length is the engine's, the same for all copies.
EPISODE_LENGTH_ATTRIBUTES = ("_max_episode_steps", "max_episode_steps", "_elapsed_steps")


def make_sb3_vec_env(
    num_envs: int, config: dict[str, Any] | None = None, seed: int | None = None
) -> VecMonitor:
    """The SB3 adapter wrapped in ``VecMonitor``, seeded (copy i gets ``seed + i``)."""
    venv = VibroBotSB3VecEnv(num_envs, config)
    if seed is not None:
        venv.seed(seed)
    return VecMonitor(venv)
