"""vibrobot_env: exact physics, averaged theory and a Gymnasium environment for the two-body
vibration-driven robot (Bolotnik, Zeidis, Zimmermann et al., "Dynamics and control of a
two-degree-of-freedom vibration-driven system").

Layers, each importing only the ones before it::

    params -> dynamics (exact stick-slip core) -> controls -> averaged (the paper's theory)
           -> exact_map (measured steady states) -> paper (section 4 reproduced, exact map
           vs averaged theory) -> envs (Gymnasium)

Importing this package registers ``vibrobot_env/VibroBot-v1`` (and the first build's
``vibrobot_env/VibroBot-v0``) with Gymnasium.  It never imports torch or stable-baselines3,
nor ``vibrobot_env.paper`` (imported where it is used).
"""

from vibrobot_env.averaged import (
    AveragedTrajectory,
    SteadyState,
    approximate_steady_state,
    controls_for_velocity,
    integrate_averaged,
    max_velocity,
    steady_state,
    steady_states,
    steady_velocity,
)
from vibrobot_env.averaged_corrected import (
    corrected_controls_for_velocity,
    corrected_rhs,
    corrected_steady_state,
)
from vibrobot_env.controls import Controls
from vibrobot_env.dynamics import (
    STATE_SIZE,
    SpringEnvelope,
    StepResult,
    SwitchAccumulationError,
    Trajectory,
    advance,
    advance_batch,
    make_state,
    rest_state,
    simulate,
)
from vibrobot_env.errors import UserInputError
from vibrobot_env.exact_map import VelocityMap, exact_velocity_map
from vibrobot_env.params import VibroParams

__all__ = [
    "STATE_SIZE",
    "AveragedTrajectory",
    "Controls",
    "SpringEnvelope",
    "SteadyState",
    "StepResult",
    "SwitchAccumulationError",
    "Trajectory",
    "UserInputError",
    "VelocityMap",
    "VibroParams",
    "advance",
    "advance_batch",
    "approximate_steady_state",
    "controls_for_velocity",
    "corrected_controls_for_velocity",
    "corrected_rhs",
    "corrected_steady_state",
    "exact_velocity_map",
    "integrate_averaged",
    "make_state",
    "max_velocity",
    "rest_state",
    "simulate",
    "steady_state",
    "steady_states",
    "steady_velocity",
]
__version__ = "0.1.0"

from vibrobot_env.registration import ENV_ID, register_envs

register_envs()
__all__ += ["ENV_ID", "register_envs"]
