"""The VibroBot Gymnasium environment and what it offers to agents.

* :class:`VibroBotEnv` (single copy) and :class:`VibroBotVectorEnv` (native vector env);
* :class:`VibroBotEngine`: the batched engine behind both and behind the SB3 adapter in
  ``agents`` (N copies stepped by one compiled call), with :func:`plant_scales`;
* the data contract of :mod:`vibrobot_env.envs.data_contract`: observation layouts and versions
  (:func:`observation_layout`), the spaces, the action mapping both ways, the ``info``
  table and the episode end.
"""

from vibrobot_env.envs.data_contract import (
    ERROR_INTEGRAL_LAYOUT_VERSION,
    INFO_KEYS,
    OBS_COMPONENTS,
    OBS_HIGH,
    OBS_LAYOUT,
    OBS_LAYOUT_VERSION,
    OBS_LOW,
    OBS_SIZE,
    ObsLayout,
    action_space,
    action_to_controls,
    check_action,
    controls_to_action,
    observation_layout,
    observation_space,
)
from vibrobot_env.envs.engine import EngineObservation, PlantScales, VibroBotEngine, plant_scales
from vibrobot_env.envs.vector import VibroBotVectorEnv
from vibrobot_env.envs.vibrobot import VibroBotEnv

__all__ = [
    "ERROR_INTEGRAL_LAYOUT_VERSION",
    "INFO_KEYS",
    "OBS_COMPONENTS",
    "OBS_HIGH",
    "OBS_LAYOUT",
    "OBS_LAYOUT_VERSION",
    "OBS_LOW",
    "OBS_SIZE",
    "EngineObservation",
    "ObsLayout",
    "PlantScales",
    "VibroBotEngine",
    "VibroBotEnv",
    "VibroBotVectorEnv",
    "action_space",
    "action_to_controls",
    "check_action",
    "controls_to_action",
    "observation_layout",
    "observation_space",
    "plant_scales",
]
