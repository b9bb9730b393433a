"""RL (Stable-Baselines3: PPO, SAC, ...) for VibroBot-v1.

* :mod:`~agents.rl.hyperparams` -- rl-baselines3-zoo hyperparameter files (``configs/ppo/``);
* :mod:`~agents.rl.model_files` -- the saved-model format (SB3 zip + vibrobot metadata), checks,
  the normalisation read from the metadata (no pickle);
* :mod:`~agents.rl.policy` -- :class:`SB3Policy`, a saved model
  behind ``predict``;
* :mod:`~agents.rl.residual` -- residual RL on the feedback controller: the training wrapper
  and the policy (imports SB3);
* :mod:`~agents.rl.training` -- :func:`train`, step by step;
* :mod:`~agents.rl.run_folder` -- the output folder: refusals, resume checks, carried-over history;
* :mod:`~agents.rl.callbacks` -- the SB3 callbacks of the training (imports SB3);
* :mod:`~agents.rl.sb3_vec_env` -- the SB3 ``VecEnv`` over the batched engine (imports SB3);
* :mod:`~agents.rl.plots` -- the learning curve.

Importing this package does not import torch or SB3 (they are imported when a model is built,
loaded or trained).
"""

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
    "Hyperparams",
    "SB3Policy",
    "TrainResult",
    "build_metadata",
    "check_compatible",
    "load_hyperparams",
    "load_model",
    "parse_hyperparams",
    "read_metadata",
    "save_model",
    "train",
    "vecnormalize_path",
]
