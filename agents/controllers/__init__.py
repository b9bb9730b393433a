"""Controllers for VibroBot-v1, all behind Stable-Baselines3's ``predict`` interface.

* :mod:`~agents.controllers.base` -- the ``predict`` plumbing (:class:`BasePolicy`) and the
  observation layout the controllers read (:data:`OBS_LAYOUT`, :data:`OBS_LAYOUT_VERSION`);
* :mod:`~agents.controllers.baselines` -- :class:`RandomPolicy`, :class:`ConstantPolicy`;
* :mod:`~agents.controllers.model_based` -- open loop through an inverse steady-state model:
  :class:`AveragedModelController`, :class:`ExactMapController`, :class:`TabulatedInverse`;
* :mod:`~agents.controllers.feedback` -- :class:`FeedbackController` and its
  :class:`FeedbackGains` (defaults: the tuned gains);
* :mod:`~agents.controllers.tuning` -- the gain search (``python -m agents.controllers.tuning``).

Importing this package needs numpy and vibrobot_env only (no torch).
"""

from agents.controllers.base import OBS_LAYOUT, OBS_LAYOUT_VERSION, OBS_SIZE, BasePolicy, env_core
from agents.controllers.baselines import ConstantPolicy, RandomPolicy
from agents.controllers.feedback import TUNED_GAINS, FeedbackController, FeedbackGains
from agents.controllers.model_based import (
    AveragedModelController,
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
    "ExactMapController",
    "FeedbackController",
    "FeedbackGains",
    "InverseModelPolicy",
    "RandomPolicy",
    "TabulatedInverse",
    "env_core",
]
