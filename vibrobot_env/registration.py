"""Gymnasium registration of ``vibrobot_env/VibroBot-v0`` (idempotent)."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "vibrobot_env/VibroBot-v0"


def register_envs() -> None:
    """Register VibroBot-v0 with its native vector entry point; a second call does nothing."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="vibrobot_env.envs.vibrobot:VibroBotEnv",
        vector_entry_point="vibrobot_env.envs.vector:VibroBotVectorEnv",
    )
