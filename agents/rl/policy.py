"""A saved PPO model behind the common ``predict`` interface: :class:`PPOPolicy`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from agents.controllers.base import OBS_SIZE, BasePolicy
from agents.rl.model_files import load_model, load_vecnormalize, vecnormalize_path, zip_path
from vibrobot_env.config import make_config

__all__ = ["PPOPolicy"]


class PPOPolicy(BasePolicy):
    """A saved PPO model behind the common ``predict`` interface, with its VecNormalize
    observation statistics applied (from ``<stem>_vecnormalize.pkl`` when it exists, else
    from the copy in the model's metadata).

    ``PPOPolicy.load(path, v_top=env.engine.scales.velocity)`` also checks the velocity
    normalisation.  Observations may be single (8,) or batched (N, 8).
    """

    name = "ppo"

    def __init__(self, model: Any, meta: dict[str, Any], obs_mean: np.ndarray | None = None,
                 obs_var: np.ndarray | None = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8, path: str = ""):
        self.model = model
        self.meta = meta
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.path = path

    @classmethod
    def load(cls, path: str | os.PathLike[str], v_top: float | None = None,
             device: str = "cpu") -> PPOPolicy:
        model, meta = load_model(path, device=device, v_top=v_top)
        zpath = zip_path(path) if not Path(path).exists() else Path(path)
        norm = meta.get("normalize")
        mean = var = None
        clip, eps = 10.0, 1e-8
        if norm is not None and norm.get("norm_obs", False):
            vpath = vecnormalize_path(zpath)
            if vpath.exists():
                from agents.rl.sb3_vec_env import VibroBotSB3VecEnv

                vn = load_vecnormalize(vpath, VibroBotSB3VecEnv(1, meta.get("env_config")
                                                                 if _config_ok(meta) else None))
                mean, var = vn.obs_rms.mean, vn.obs_rms.var
                clip, eps = vn.clip_obs, vn.epsilon
            else:
                mean, var = np.asarray(norm["obs_mean"]), np.asarray(norm["obs_var"])
                clip, eps = norm["clip_obs"], norm["epsilon"]
            if np.shape(mean) != (OBS_SIZE,):
                raise ValueError(f"normalization statistics of {str(zpath)!r} have shape "
                                 f"{np.shape(mean)}, not ({OBS_SIZE},)")
        return cls(model, meta, mean, var, clip, eps, path=str(zpath))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
                       -self.clip_obs, self.clip_obs)

    def _act(self, obs, state, deterministic):
        x = self.normalize(obs).astype(np.float32)
        actions, _ = self.model.predict(x, deterministic=deterministic)
        return np.clip(actions, -1.0, 1.0), None

    def __repr__(self) -> str:
        return f"PPOPolicy({self.path!r}, timesteps={self.meta.get('num_timesteps')})"


def _config_ok(meta: dict[str, Any]) -> bool:
    try:
        make_config(meta.get("env_config"))
    except (ValueError, TypeError):
        return False
    return True
