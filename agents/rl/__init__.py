"""RL (Stable-Baselines3: PPO, SAC, ...) for VibroBot-v1.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/__init__.py``.
"""

from agents.rl.ensemble import EnsemblePolicy, load_trained_policy
from agents.rl.hyperparams import Hyperparams, load_hyperparams, parse_hyperparams
from agents.rl.model_files import (
    META_NAME,
    MODEL_FORMAT_VERSION,
    build_metadata,
    check_compatible,
    load_model,
    read_metadata,
    save_model,
    vecnormalize_path,
)
from agents.rl.policy import SB3Policy
from agents.rl.training import TrainResult, train

__all__ = [
    "META_NAME",
    "MODEL_FORMAT_VERSION",
    "EnsemblePolicy",
    "Hyperparams",
    "SB3Policy",
    "TrainResult",
    "build_metadata",
    "check_compatible",
    "load_hyperparams",
    "load_model",
    "load_trained_policy",
    "parse_hyperparams",
    "read_metadata",
    "save_model",
    "train",
    "vecnormalize_path",
]
