"""Baselines: uniformly random actions, and one constant action (full speed forwards)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from agents.controllers.base import BasePolicy
from vibrobot_env.envs.vibrobot import controls_to_action

__all__ = ["ConstantPolicy", "RandomPolicy"]


class RandomPolicy(BasePolicy):
    """Uniformly random actions in [-1, 1]^2, from its own seeded generator (reproducible)."""

    name = "random"

    def __init__(self, seed: int | None = 0):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def _act(self, obs, state, deterministic):
        return self.rng.uniform(-1.0, 1.0, (obs.shape[0], 2)), None

    def __repr__(self) -> str:
        return f"RandomPolicy(seed={self.seed!r})"


class ConstantPolicy(BasePolicy):
    """Always the same action; by default full speed forwards (phi0 = pi, detuning +1).

    Give either ``action`` (the env's 2-vector) or ``phi0`` [rad] and ``detuning_sign``.
    """

    name = "constant"

    def __init__(self, action: ArrayLike | None = None, *, phi0: float | None = None, detuning_sign: int = 1):
        if action is not None and phi0 is not None:
            raise ValueError("give either action or phi0/detuning_sign, not both")
        if action is None:
            action = controls_to_action(math.pi if phi0 is None else phi0, detuning_sign)
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        self.action = a

    def _act(self, obs, state, deterministic):
        return np.tile(self.action, (obs.shape[0], 1)), None

    def __repr__(self) -> str:
        return f"ConstantPolicy(action={self.action.tolist()!r})"
