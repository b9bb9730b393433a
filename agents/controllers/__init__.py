"""Controllers for VibroBot-v1, all behind Stable-Baselines3's ``predict`` interface.

Design notes and rationale: docs/agents_design.md, section ``agents/controllers/__init__.py``.
"""

from agents.controllers.base import OBS_LAYOUT, OBS_LAYOUT_VERSION, OBS_SIZE, BasePolicy, env_core
from agents.controllers.baselines import ConstantPolicy, RandomPolicy
from agents.controllers.feedback import TUNED_GAINS, FeedbackController, FeedbackGains
from agents.controllers.model_based import (
    AveragedModelController,
    CorrectedAveragedController,
    ExactMapController,
    InverseModelPolicy,
    TabulatedInverse,
)

__all__ = [
    "OBS_LAYOUT",
    "OBS_LAYOUT_VERSION",
    "OBS_SIZE",
    "TUNED_GAINS",
    "AveragedModelController",
    "BasePolicy",
    "ConstantPolicy",
    "CorrectedAveragedController",
    "ExactMapController",
    "FeedbackController",
    "FeedbackGains",
    "InverseModelPolicy",
    "RandomPolicy",
    "TabulatedInverse",
    "env_core",
]
