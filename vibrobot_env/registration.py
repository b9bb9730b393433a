"""Gymnasium registration of ``vibrobot_env/VibroBot-v0`` and ``-v1`` (idempotent)."""

from __future__ import annotations

import gymnasium as gym

#: The current version: the physical envelope (collisions and over-stretch end the episode).
ENV_ID = "vibrobot_env/VibroBot-v1"
#: The first build, kept so that its published numbers can be reproduced bit for bit.
ENV_ID_V0 = "vibrobot_env/VibroBot-v0"
#: Control intervals per episode of VibroBot-v1 (``spec.max_episode_steps``; gym.make's
#: ``max_episode_steps=N`` gives N-step episodes).
MAX_EPISODE_STEPS = 200


def register_envs() -> None:
    """Register VibroBot-v0 and -v1 with their native vector entry points; a second call does
    nothing."""
    if ENV_ID_V0 not in gym.registry:
        gym.register(
            id=ENV_ID_V0,
            entry_point="vibrobot_env.envs.vibrobot:VibroBotEnv",
            vector_entry_point="vibrobot_env.envs.vector:VibroBotVectorEnv",
            kwargs={"version": 0},
        )
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="vibrobot_env.envs.vibrobot:VibroBotEnv",
            vector_entry_point="vibrobot_env.envs.vector:VibroBotVectorEnv",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs={"version": 1},
        )
