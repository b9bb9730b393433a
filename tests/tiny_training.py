"""The tiny PPO and SAC settings the training, resume-safety and sweep tests share (zoo format),
and a pickle that runs code when it is loaded."""

from __future__ import annotations

import copy
from pathlib import Path

#: Two envs, 128 timesteps, a 16-16 network, 16-step episodes: seconds, not minutes.
_TINY_PPO = {
    "n_envs": 2,
    "n_timesteps": 128,
    "policy": "MlpPolicy",
    "n_steps": 32,
    "batch_size": 32,
    "n_epochs": 1,
    "gamma": 0.9,
    "learning_rate": "lin_3e-4",
    "normalize": "dict(norm_obs=True, norm_reward=False)",
    "policy_kwargs": "dict(net_arch=[16, 16], activation_fn=nn.Tanh)",
    "env_kwargs": {"config": {"max_episode_steps": 16, "target": {"min_hold": 4, "max_hold": 8}}},
}


class Trap:
    """Unpickling this creates ``marker`` (a stand-in for any code a pickle can run)."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def tiny_ppo(**changes) -> dict:
    """A fresh (deep) copy of the tiny settings with ``changes``: each test module owns its
    copy, so nothing one module's code does to it reaches another's."""
    return {**copy.deepcopy(_TINY_PPO), **changes}


#: Tiny SAC: two envs, 192 timesteps, learning from step 64, one gradient step per call.
_TINY_SAC = {
    "n_envs": 2,
    "n_timesteps": 192,
    "policy": "MlpPolicy",
    "learning_rate": 1e-3,
    "buffer_size": 1000,
    "learning_starts": 64,
    "batch_size": 32,
    "gamma": 0.9,
    "train_freq": 1,
    "gradient_steps": 1,
    "normalize": "dict(norm_obs=True, norm_reward=False)",
    "policy_kwargs": "dict(net_arch=[16, 16])",
    "env_kwargs": {"config": {"max_episode_steps": 16, "target": {"min_hold": 4, "max_hold": 8}}},
}


def tiny_sac(**changes) -> dict:
    """A fresh (deep) copy of the tiny SAC settings with ``changes``."""
    return {**copy.deepcopy(_TINY_SAC), **changes}
