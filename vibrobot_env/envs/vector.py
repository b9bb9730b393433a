"""Native vector version of VibroBot-v0: all copies advance in one parallel compiled call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vibrobot_env.envs.data_contract import INFO_KEYS
from vibrobot_env.envs.engine import EngineObservation, VibroBotEngine


class VibroBotVectorEnv(EngineObservation, VectorEnv):
    """``num_envs`` copies of :class:`~vibrobot_env.envs.vibrobot.VibroBotEnv`.

    Autoreset follows gymnasium's NEXT_STEP mode: the step after a copy's episode end resets
    it (its action is ignored, reward 0) and returns the first observation of the new
    episode.  Truncation is done by the env itself after ``max_episode_steps``.  ``info`` is a
    dict of arrays (keys :data:`INFO_KEYS`, each with its ``_key`` mask); after a reset the
    entries of the reset copies describe the new episode's start.

    ``reset(seed=s)`` seeds copy ``i`` with ``s + i``; ``reset(options={"reset_mask": mask,
    ...})`` resets only the masked copies.  Other options are those of the single env and
    apply to every reset copy.  A refused ``reset`` or ``step`` changes no copy; copies of the
    env (``pickle``, ``copy.deepcopy``) are exact.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        config: dict[str, Any] | str | None = None,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
        version: int = 1,
    ):
        if render_mode is not None:
            raise ValueError(
                f"VibroBotVectorEnv does not render; use the single env (got render_mode={render_mode!r})"
            )
        if max_episode_steps is not None:  # gym.make_vec passes the spec's episode length
            config = _with_horizon(config, max_episode_steps, version)
        self.engine = VibroBotEngine(num_envs, config, version=version)
        self.num_envs = num_envs
        self.config = self.engine.config
        self.render_mode = None
        self.single_action_space = self.engine.options.action_space()
        self.single_observation_space = self.engine.observation_space()
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._needs_reset = np.zeros(num_envs, dtype=np.bool_)
        self._started = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        mask = np.ones(self.num_envs, dtype=np.bool_) if mask is None else np.asarray(mask, dtype=np.bool_)
        if mask.shape != (self.num_envs,):
            raise ValueError(f"reset_mask must have shape ({self.num_envs},), got {mask.shape}")
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"got {len(seeds)} seeds for {self.num_envs} envs")
        indices = np.flatnonzero(mask)
        # all masked copies start over, or (a refused seed or option) none of them
        self.engine.reset_many(indices, [seeds[i] for i in indices], options)
        self._needs_reset[mask] = False
        self._started = True
        return self.engine.present(self.engine.obs), self._with_masks(self.engine.infos(), mask)

    def step(self, actions: Any):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        resetting = self._needs_reset
        # NEXT_STEP autoreset: copies that ended last step start over; their action is ignored
        if resetting.any():
            obs, rewards, terminated, truncated = self.engine.step_all(actions, active=~resetting)
            for i in np.flatnonzero(resetting):
                obs[i], _ = self.engine.reset_one(int(i))
            if self.engine.options.privileged:
                obs = self.engine.present(obs)
        else:
            obs, rewards, terminated, truncated = self.engine.step_all(actions)
            if self.engine.options.privileged:
                obs = self.engine.present(obs)
        self._needs_reset = terminated | truncated
        mask = np.ones(self.num_envs, dtype=np.bool_)
        return obs, rewards, terminated, truncated, self._with_masks(self.engine.infos(), mask)

    @staticmethod
    def _with_masks(infos: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
        """Gymnasium's ``_key`` masks; one read-only mask array serves every key."""
        mask.flags.writeable = False
        for key in INFO_KEYS:
            infos["_" + key] = mask
        return infos

    def close_extras(self, **kwargs: Any) -> None:
        """Stop the engine's worker threads."""
        self.engine.close()


def _with_horizon(config: Any, max_episode_steps: int, version: int) -> dict[str, Any]:
    """``config`` with the episode length gym.make_vec asks for; a config that sets another
    one explicitly is refused."""
    from vibrobot_env.config import as_overrides

    overrides = dict(as_overrides(config, version))
    asked = overrides.get("max_episode_steps")
    if asked is not None and asked != max_episode_steps:
        raise ValueError(
            f"config key 'max_episode_steps' = {asked!r} disagrees with "
            f"max_episode_steps = {max_episode_steps!r} of gym.make_vec; give one"
        )
    overrides["max_episode_steps"] = max_episode_steps
    return overrides
