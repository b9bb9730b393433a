"""Residual RL: the agent learns a correction to the feedback controller's command.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/residual.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper, unwrap_vec_wrapper

from agents.controllers.base import BasePolicy
from agents.controllers.feedback import FeedbackController, FeedbackGains
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.data_contract import ACTION_DIRECTION, ACTION_PHASE

__all__ = [
    "RESIDUAL_BASES",
    "ResidualPolicy",
    "ResidualVecEnv",
    "combine_actions",
    "find_residual",
    "residual_base",
]

#: The base controllers a residual can correct.
RESIDUAL_BASES = ("feedback",)


def check_scale(scale: Any) -> float:
    """The residual's scale as a float in (0, 2]; ``ValueError`` naming the value otherwise."""
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise ValueError(f"residual scale must be a number in (0, 2], got {scale!r}") from None
    if not 0.0 < value <= 2.0:
        raise ValueError(f"residual scale must be in (0, 2] (a phase command spans 2), got {scale!r}")
    return value


def combine_actions(base: np.ndarray, residual: np.ndarray, scale: float) -> np.ndarray:
    """The env action (N, 2) from the base's actions and the agent's residuals (N, 2):
    ``(clip(base_phase + scale * residual_phase, -1, 1), base_direction)``."""
    base = np.asarray(base, dtype=np.float64)
    residual = np.asarray(residual, dtype=np.float64).reshape(base.shape)
    if not np.isfinite(residual).all():
        raise ValueError(f"residual actions must be finite, got {residual.tolist()}")
    out = base.copy()
    out[..., ACTION_PHASE] = np.clip(
        base[..., ACTION_PHASE] + scale * np.clip(residual[..., ACTION_PHASE], -1.0, 1.0), -1.0, 1.0
    )
    out[..., ACTION_DIRECTION] = base[..., ACTION_DIRECTION]
    return out.astype(np.float32)


def residual_base(
    engine: Any, base: str = "feedback", gains: dict[str, Any] | None = None
) -> FeedbackController:
    """The base controller for an env engine (its nominal plant and velocity normaliser);
    ``gains`` (a :meth:`FeedbackGains.to_dict`) default to the tuned ones."""
    if base not in RESIDUAL_BASES:
        raise ValueError(f"residual base must be one of {list(RESIDUAL_BASES)}, got {base!r}")
    tuned = None if gains is None else FeedbackGains.from_dict(gains)
    return FeedbackController.from_env(engine, gains=tuned)


class ResidualVecEnv(VecEnvWrapper):
    """An SB3 VecEnv whose actions are residuals on the feedback controller (docs/agents_design.md).

    Wraps any VecEnv of VibroBot copies (the project's SB3 adapter, or rl-zoo's DummyVecEnv of
    ``gym.make`` envs): the base is built from copy 0's engine.  Observations, rewards and
    infos pass through unchanged; the base sees the raw observations, so the wrapper goes
    inside VecNormalize (as rl-zoo's ``vec_env_wrapper`` does).
    """

    def __init__(self, venv: Any, scale: float = 0.5, base: str = "feedback"):
        super().__init__(venv)
        self.scale = check_scale(scale)
        self.base_name = base
        engine = venv.get_attr("engine", indices=[0])[0]
        self.base = residual_base(engine, base)
        self.base_action: np.ndarray | None = None
        self.base_state: Any = None

    def spec(self) -> dict[str, Any]:
        """What a model trained through this wrapper records (metadata ``residual``)."""
        return {"base": self.base_name, "scale": self.scale, "gains": self.base.gains.to_dict()}

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        starts = np.ones(self.num_envs, dtype=bool)
        self.base_action, self.base_state = self.base.predict(obs, None, episode_start=starts)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        if self.base_action is None:
            raise RuntimeError("reset() must be called before step_async()")
        self.venv.step_async(combine_actions(self.base_action, actions, self.scale))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        # rows whose episode ended restart the base on their new episode's first observation
        self.base_action, self.base_state = self.base.predict(obs, self.base_state, episode_start=dones)
        return obs, rewards, dones, infos


def find_residual(venv: Any) -> dict[str, Any] | None:
    """The :meth:`ResidualVecEnv.spec` of the residual wrapper in a VecEnv chain, or None."""
    wrapper = unwrap_vec_wrapper(venv, ResidualVecEnv)
    return None if wrapper is None else wrapper.spec()


class ResidualPolicy(BasePolicy):
    """A trained residual model behind the common ``predict`` interface.

    ``learned`` is the agent (an :class:`agents.rl.SB3Policy`, or any policy with the same
    ``predict``), ``base`` the feedback controller it corrects.  The state is the base's
    (5 values, SB3 recurrent style) followed by the agent's (a recurrent agent's LSTM state,
    none for a feed-forward one): :attr:`state_size` is their sum; the observation layout and
    :attr:`env_overrides` are the agent's.  :attr:`name` is ``<algorithm>_residual``.
    """

    def __init__(self, learned: Any, base: FeedbackController, scale: float):
        self.learned = learned
        self.base = base
        self.scale = check_scale(scale)
        self.state_size = base.state_size + int(getattr(learned, "state_size", 0))
        self.obs_sizes = tuple(learned.obs_sizes)
        self.name = f"{getattr(learned, 'name', 'policy')}_residual"

    @classmethod
    def from_metadata(cls, learned: Any, meta: dict[str, Any]) -> ResidualPolicy:
        """Rebuild from a model's metadata ``residual`` (base, scale, gains) and its training
        env config (the base's nominal plant and velocity normaliser)."""

        spec = meta.get("residual")
        if not isinstance(spec, dict) or "scale" not in spec:
            raise ValueError(
                f"metadata 'residual' must be a mapping with base, scale and gains, got {spec!r}"
            )
        engine = VibroBotEngine(1, meta.get("env_config") or None)
        try:
            base = residual_base(engine, spec.get("base", "feedback"), spec.get("gains"))
        finally:
            engine.close()
        return cls(learned, base, spec["scale"])

    @property
    def env_overrides(self) -> dict[str, Any]:
        return self.learned.env_overrides

    @property
    def meta(self) -> dict[str, Any]:
        """The agent's model metadata (with ``residual``)."""
        return self.learned.meta

    @property
    def path(self) -> str:
        """The agent's model file."""
        return self.learned.path

    def restart(self) -> None:
        self.base.restart()
        self.learned.restart()

    def initial_state(self, n: int) -> np.ndarray:
        if self.state_size == self.base.state_size:
            return self.base.initial_state(n)
        return np.concatenate([self.base.initial_state(n), self.learned.initial_state(n)], axis=1)

    def _act(self, obs, state, deterministic):
        # the outer predict has already restarted the rows that begin an episode
        split = self.base.state_size
        base_action, base_state = self.base.predict(obs, state[:, :split], deterministic=deterministic)
        if self.state_size == split:  # a feed-forward agent
            residual, _ = self.learned.predict(obs, deterministic=deterministic)
            return combine_actions(base_action, residual, self.scale), base_state
        residual, learned_state = self.learned.predict(obs, state[:, split:], deterministic=deterministic)
        new_state = np.concatenate([np.asarray(base_state), np.asarray(learned_state)], axis=1)
        return combine_actions(base_action, residual, self.scale), new_state

    def __repr__(self) -> str:
        return f"ResidualPolicy({self.learned!r}, base=feedback, scale={self.scale})"
