"""The VibroBot env's data contract, by name: parameter, output and memory slots, the
observation layout and its version, the spaces, the action mapping and the ``info`` table.

The compiled step (:mod:`vibrobot_env.envs.kernel`) and the batch engine
(:mod:`vibrobot_env.envs.engine`) index their float arrays only through the slot names
defined here, and agents read the observation layout from here.  The slot numbers are an
implementation detail; the names are the contract.

Per-copy arrays of the engine (float64 unless noted):

* ``params`` (:data:`PARAM_SLOTS`): the plant and env settings of the copy's episode.
* ``outputs`` (:data:`OUTPUT_SLOTS`): what the last step measured and decided.
* ``memory`` (:data:`MEMORY_SLOTS`): what the next step needs to remember.
* ``noise``: the measurement noise of the coming step (velocity, amplitude).
* ``obs`` (float32, :data:`OBS_COMPONENTS`): the observation; with the options of
  :mod:`vibrobot_env.envs.options` a row is the current observation, its history
  (:func:`history_name`) and the privileged components (:data:`PRIVILEGED_COMPONENTS`).

The float64 arrays of one copy are consecutive fields of one record, a row of the engine's
``records`` array (:data:`RECORD_FIELDS`), so that the compiled step takes one argument for
all of them and allocates nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from gymnasium import spaces

from vibrobot_env.dynamics import (
    ENVELOPE_COLLISION,
    ENVELOPE_NONE,
    ENVELOPE_OVER_STRETCH,
    OUT_SIZE,
    STATE_SIZE,
)

# ----------------------------------------------------------------------------- parameters
#: Names of the per-copy parameter slots, in slot order.
PARAM_SLOTS = (
    "eps",  # eq. (5): friction-to-spring force ratio
    "alpha",  # eq. (5): rotor-mass ratio
    "beta",  # eq. (5): unbalance forcing
    "delta",  # detuning |Delta| of eq. (11)
    "periods_per_step",  # excitation periods 2 pi / nu per control interval
    "phase_slew",  # largest rotor-2 speed offset while the phase shift changes
    "velocity_scale",  # v_top: velocity normaliser of observation and reward
    "amplitude_scale",  # a_scale: spring-amplitude normaliser of the observation
    "control_change_weight",  # reward weight on control changes
    "deflection_min",  # collision: the deflection x2 - x1 reaches this (-inf: no envelope)
    "deflection_max",  # over-stretch: the deflection reaches this (+inf: no envelope)
    "standing_still_baseline",  # 1: the reward is the improvement over standing still (v1)
    "terminal_penalty",  # lost on the step that ends the episode at the envelope (v1)
    "error_integral_gain",  # gain of the error-integral observation (0: the option is off)
    "error_integral_limit",  # its anti-windup clip: |error_integral| <= limit
    "history_length",  # observations and actions of the history option (0: off)
    "privileged",  # 1: the observation row ends with the privileged components
    "velocity_actions",  # 1: the action is a velocity command (action.mode "velocity")
    "target_age_limit",  # cap of the target-age observation (0: the option is off)
)
(
    P_EPS,
    P_ALPHA,
    P_BETA,
    P_DELTA,
    P_PERIODS_PER_STEP,
    P_PHASE_SLEW,
    P_VELOCITY_SCALE,
    P_AMPLITUDE_SCALE,
    P_CONTROL_CHANGE_WEIGHT,
    P_DEFLECTION_MIN,
    P_DEFLECTION_MAX,
    P_STANDING_STILL_BASELINE,
    P_TERMINAL_PENALTY,
    P_ERROR_INTEGRAL_GAIN,
    P_ERROR_INTEGRAL_LIMIT,
    P_HISTORY_LENGTH,
    P_PRIVILEGED,
    P_VELOCITY_ACTIONS,
    P_TARGET_AGE_LIMIT,
) = range(len(PARAM_SLOTS))
N_PARAM = len(PARAM_SLOTS)

# ----------------------------------------------------------------------------- step outputs
#: Names of the per-copy output slots written by every step (and by reset), in slot order.
OUTPUT_SLOTS = (
    "status",  # plant integration status (dynamics.STATUS_OK on success)
    "mean_velocity",  # mean velocity of X = (x1 + x2) / 2 over the interval
    "amplitude",  # spring-deflection amplitude at the interval's end
    "stuck_fraction",  # fraction of the interval spent stuck, mean of both bodies
    "n_switches",  # contact-mode switches during the interval
    "duration",  # length of the interval [time units]
    "phase_shift",  # actual phase shift at the interval's end, folded to [0, pi]
    "detuning_sign",  # detuning sign used during the interval
    "X",  # position of the centre at the interval's end
    "reward",  # reward of the interval
    "phase_command",  # commanded phase shift [rad] in [0, pi]
    "target",  # target velocity the interval was scored against
    "time",  # time since reset at the interval's end
    "terminal_event",  # why the episode ended early (TERMINAL_NONE: it did not)
    "deflection",  # spring deflection x2 - x1 at the interval's end (at contact if it ended)
    "steps",  # control steps since reset, this one included
)
(
    O_STATUS,
    O_MEAN_VELOCITY,
    O_AMPLITUDE,
    O_STUCK_FRACTION,
    O_N_SWITCHES,
    O_DURATION,
    O_PHASE_SHIFT,
    O_DETUNING_SIGN,
    O_X,
    O_REWARD,
    O_PHASE_COMMAND,
    O_TARGET,
    O_TIME,
    O_TERMINAL_EVENT,
    O_DEFLECTION,
    O_STEPS,
) = range(len(OUTPUT_SLOTS))
#: ``outputs[O_TERMINAL_EVENT]``: the episode goes on, the bodies collided, the spring left
#: its linear range (the codes of the exact core's envelope events).
TERMINAL_NONE, TERMINAL_COLLISION, TERMINAL_OVER_STRETCH = (
    ENVELOPE_NONE,
    ENVELOPE_COLLISION,
    ENVELOPE_OVER_STRETCH,
)
TERMINAL_EVENTS = {
    TERMINAL_NONE: None,
    TERMINAL_COLLISION: "collision",
    TERMINAL_OVER_STRETCH: "over_stretch",
}
N_OUTPUT = len(OUTPUT_SLOTS)

# ----------------------------------------------------------------------------- memory
#: Names of the per-copy memory slots carried from one step to the next, in slot order.
MEMORY_SLOTS = (
    "phase_command",  # last commanded phase shift (the control-change penalty's reference)
    "detuning_sign",  # last detuning sign
    "mean_velocity",  # last interval's mean velocity (observation "previous_mean_velocity")
    "time",  # time since reset
    "steps",  # control steps since reset
    "error_integral",  # the error-integral observation (0 when the option is off)
)
M_PHASE_COMMAND, M_DETUNING_SIGN, M_MEAN_VELOCITY, M_TIME, M_STEPS, M_ERROR_INTEGRAL = range(
    len(MEMORY_SLOTS)
)
N_MEMORY = len(MEMORY_SLOTS)


# ----------------------------------------------------------------------------- noise
#: Slots of the per-copy noise field: the measurement noise of the coming step (normalised).
NOISE_VELOCITY, NOISE_AMPLITUDE = 0, 1

# ----------------------------------------------------------------------------- records
#: Per-copy record: ``(field, length)`` in order; each field is a slice of the record.
#: ``scratch`` is working space of the compiled step (rotor-speed pieces and core outputs).
RECORD_FIELDS = (
    ("state", STATE_SIZE),  # the plant state (vibrobot_env.dynamics)
    ("params", N_PARAM),
    ("memory", N_MEMORY),
    ("noise", 2),
    ("outputs", N_OUTPUT),
    ("scratch", 6 + OUT_SIZE),  # rotor speeds (2 x 2), durations (2), the core's out
)
R_STATE = 0
R_PARAMS = R_STATE + STATE_SIZE
R_MEMORY = R_PARAMS + N_PARAM
R_NOISE = R_MEMORY + N_MEMORY
R_OUTPUTS = R_NOISE + 2
R_SCRATCH = R_OUTPUTS + N_OUTPUT
RECORD_SIZE = R_SCRATCH + 6 + OUT_SIZE


def record_field(records: np.ndarray, name: str) -> np.ndarray:
    """The view of field ``name`` in ``records`` (one record (RECORD_SIZE,) or (N, RECORD_SIZE))."""
    start = 0
    for field, length in RECORD_FIELDS:
        if field == name:
            return records[..., start : start + length]
        start += length
    raise KeyError(f"no record field {name!r}; fields: {[f for f, _ in RECORD_FIELDS]}")


# ----------------------------------------------------------------------------- observation
@dataclass(frozen=True)
class ObsComponent:
    """One observation component: its name, meaning, normalisation and bounds."""

    name: str
    meaning: str
    normalisation: str
    low: float
    high: float


#: The observation, component by component (see the env docstring for the physics).
OBS_COMPONENTS = (
    ObsComponent("mean_velocity", "mean velocity of X over the last interval", "/ v_top", -10.0, 10.0),
    ObsComponent("target_velocity", "target velocity for the coming interval", "/ v_top", -10.0, 10.0),
    ObsComponent("tracking_error", "target_velocity - mean_velocity", "/ v_top", -20.0, 20.0),
    ObsComponent(
        "spring_amplitude", "spring-deflection amplitude at the interval's end", "/ a_scale", 0.0, 10.0
    ),
    ObsComponent("phase_shift", "current phase shift phi0, folded to [0, pi]", "2 phi0 / pi - 1", -1.0, 1.0),
    ObsComponent("detuning_sign", "current detuning sign", "+-1", -1.0, 1.0),
    ObsComponent(
        "previous_mean_velocity", "mean velocity of the interval before the last", "/ v_top", -10.0, 10.0
    ),
    ObsComponent(
        "stuck_fraction", "fraction of the last interval spent stuck", "mean of both bodies", 0.0, 1.0
    ),
)
#: Component names in observation order (the default layout, version 1).
OBS_LAYOUT = tuple(c.name for c in OBS_COMPONENTS)
#: Bumped whenever the meaning, order or normalisation of the observation changes; stored
#: with trained models so that a model trained on another layout is refused when loaded.
#: This is the version of the default layout (:data:`OBS_COMPONENTS`); an env with the
#: config option ``observation.error_integral`` uses :data:`ERROR_INTEGRAL_LAYOUT_VERSION`
#: (:func:`observation_layout` says which layout a config gives).
OBS_LAYOUT_VERSION = 1
OBS_SIZE = len(OBS_COMPONENTS)
(
    OBS_MEAN_VELOCITY,
    OBS_TARGET_VELOCITY,
    OBS_TRACKING_ERROR,
    OBS_SPRING_AMPLITUDE,
    OBS_PHASE_SHIFT,
    OBS_DETUNING_SIGN,
    OBS_PREVIOUS_MEAN_VELOCITY,
    OBS_STUCK_FRACTION,
) = range(OBS_SIZE)
OBS_LOW = np.array([c.low for c in OBS_COMPONENTS], dtype=np.float32)
OBS_HIGH = np.array([c.high for c in OBS_COMPONENTS], dtype=np.float32)

#: Layout version 2: version 1's components, then ``error_integral`` (index
#: :data:`OBS_ERROR_INTEGRAL` = 8, so the first 8 keep their meaning).  Its bounds are
#: ``[-limit, limit]`` of the config; ``gain`` and ``limit`` are config values, not part of
#: the version (a trained model must record them with its env config).
ERROR_INTEGRAL_LAYOUT_VERSION = 2
OBS_ERROR_INTEGRAL = OBS_SIZE


def error_integral_component(limit: float) -> ObsComponent:
    """The ``error_integral`` component with the anti-windup clip ``limit``."""
    return ObsComponent(
        "error_integral",
        "I_k = clip(I_{k-1} + gain * tracking_error_k, -limit, limit), I = 0 at reset",
        "gain * sum of tracking_error",
        -float(limit),
        float(limit),
    )


#: Component names of each layout version.
OBS_LAYOUTS = {
    OBS_LAYOUT_VERSION: OBS_LAYOUT,
    ERROR_INTEGRAL_LAYOUT_VERSION: (*OBS_LAYOUT, "error_integral"),
}


# ----------------------------------------------------------------------------- options
# (issue 22; built and documented in vibrobot_env.envs.options)
#: Layout version of an observation with the history, target-age or privileged option (the
#: component names say which, and the history's length).
OPTIONS_LAYOUT_VERSION = 3
#: Action components of the two action modes (config ``action.mode``), as the history shows them.
CONTROL_ACTION_COMPONENTS = ("phase_command", "direction")
VELOCITY_ACTION_COMPONENTS = ("velocity_command",)
TWO_PI_32 = float(np.float32(2.0 * math.pi))  # the bound of an angle in [0, 2 pi) as float32


#: The target-age component (config ``observation.target_age``), after the history.
TARGET_AGE = "target_age"


def history_name(name: str, lag: int) -> str:
    """The history component of ``name`` (an observation or action component) ``lag`` steps back."""
    return f"{name}_lag{lag}"


#: The privileged components (config ``observation.privileged``; not deployable): the
#: episode's true plant, its full mechanical state (``vibrobot_env.dynamics`` state slots)
#: and the nominal exact map's feedforward for the coming target, in paper units.
PRIVILEGED_COMPONENTS = (
    ObsComponent("plant_eps", "the episode's true eps (eq. 5)", "none", 0.0, math.inf),
    ObsComponent("plant_alpha", "the episode's true alpha (eq. 5)", "none", 0.0, math.inf),
    ObsComponent("plant_beta", "the episode's true beta (eq. 5)", "none", 0.0, math.inf),
    ObsComponent("plant_delta", "the episode's true |Delta| (eq. 11)", "none", 0.0, math.inf),
    ObsComponent("deflection", "spring deflection x2 - x1", "units of l", -math.inf, math.inf),
    ObsComponent("deflection_rate", "v2 - v1", "dimensionless", -math.inf, math.inf),
    ObsComponent("velocity_1", "velocity of body 1", "dimensionless", -math.inf, math.inf),
    ObsComponent("velocity_2", "velocity of body 2", "dimensionless", -math.inf, math.inf),
    ObsComponent("rotor_phase", "rotor 1 angle phi1 mod 2 pi", "rad", 0.0, TWO_PI_32),
    ObsComponent("phase_difference", "phi2 - phi1 mod 2 pi (not folded)", "rad", 0.0, TWO_PI_32),
    ObsComponent("contact_mode_1", "body 1: +1/-1 sliding forwards/backwards, 0 stuck", "mode", -1.0, 1.0),
    ObsComponent("contact_mode_2", "body 2: +1/-1 sliding forwards/backwards, 0 stuck", "mode", -1.0, 1.0),
    ObsComponent(
        "feedforward_phase_command",
        "nominal exact-map phi0 for the coming target",
        "2 phi0/pi - 1",
        -1.0,
        1.0,
    ),
    ObsComponent("feedforward_direction", "its detuning sign", "+-1", -1.0, 1.0),
)
PRIVILEGED_LAYOUT = tuple(c.name for c in PRIVILEGED_COMPONENTS)
N_PRIVILEGED = len(PRIVILEGED_COMPONENTS)
(
    PRIV_EPS,
    PRIV_ALPHA,
    PRIV_BETA,
    PRIV_DELTA,
    PRIV_DEFLECTION,
    PRIV_DEFLECTION_RATE,
    PRIV_VELOCITY_1,
    PRIV_VELOCITY_2,
    PRIV_ROTOR_PHASE,
    PRIV_PHASE_DIFFERENCE,
    PRIV_CONTACT_MODE_1,
    PRIV_CONTACT_MODE_2,
    PRIV_FEEDFORWARD_PHASE,
    PRIV_FEEDFORWARD_DIRECTION,
) = range(N_PRIVILEGED)
#: The keys of the Dict observation of an env with the privileged option.
OBS_KEY, PRIVILEGED_KEY = "observation", "privileged"


def privileged_space() -> spaces.Box:
    """The space of the Dict observation's ``privileged`` key (:data:`PRIVILEGED_COMPONENTS`)."""
    low = np.array([c.low for c in PRIVILEGED_COMPONENTS], dtype=np.float32)
    high = np.array([c.high for c in PRIVILEGED_COMPONENTS], dtype=np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class ObsLayout(NamedTuple):
    """The observation layout of an env: component names, layout version and bounds (of the
    deployable observation; with the privileged option the engine's rows end with
    :data:`PRIVILEGED_LAYOUT`, shown under the Dict key ``privileged``)."""

    components: tuple[str, ...]
    version: int
    low: np.ndarray
    high: np.ndarray

    @property
    def size(self) -> int:
        return len(self.components)

    @property
    def current_size(self) -> int:
        """How many leading components describe the current step: all of them, or with the
        observation history (which starts with the first component's lag 1,
        :func:`history_name`) those before it."""
        first_lag = history_name(self.components[0], 1)
        return self.components.index(first_lag) if first_lag in self.components else self.size

    def space(self) -> spaces.Box:
        """``Box(low, high, (size,), float32)``."""
        return spaces.Box(self.low.copy(), self.high.copy(), dtype=np.float32)


def observation_layout(config: Any = None) -> ObsLayout:
    """``(components, version, low, high)`` of the observation an env config gives.

    ``config``: an env config (merged, a mapping of overrides, a YAML path or a packaged
    name) or a bool (the error-integral option on with its defaults / off).  Without the
    option ``observation.error_integral.enabled`` this is layout version 1
    (:data:`OBS_COMPONENTS`, 8 components); with it, version 2 (9 components, the last
    ``error_integral`` in ``[-limit, limit]``).  With ``observation.history`` or
    ``observation.privileged`` (:mod:`vibrobot_env.envs.options`), version 3: that layout
    with the history appended and the privileged components in ``privileged``.
    """
    from vibrobot_env.config import error_integral_option
    from vibrobot_env.envs.options import env_options, options_layout

    option = error_integral_option(config)
    if option is None:
        base = ObsLayout(OBS_LAYOUT, OBS_LAYOUT_VERSION, OBS_LOW.copy(), OBS_HIGH.copy())
    else:
        comp = error_integral_component(option["limit"])
        base = ObsLayout(
            OBS_LAYOUTS[ERROR_INTEGRAL_LAYOUT_VERSION],
            ERROR_INTEGRAL_LAYOUT_VERSION,
            np.append(OBS_LOW, np.float32(comp.low)),
            np.append(OBS_HIGH, np.float32(comp.high)),
        )
    if isinstance(config, bool):
        return base
    return options_layout(base, env_options(config))


# ----------------------------------------------------------------------------- info
#: ``info`` keys, each read from the named output slot and converted with the given type.
INFO_FIELDS = (
    ("time", O_TIME, float),
    ("X", O_X, float),
    ("mean_velocity", O_MEAN_VELOCITY, float),
    ("target", O_TARGET, float),
    ("phase_shift", O_PHASE_SHIFT, float),
    ("detuning_sign", O_DETUNING_SIGN, int),
    ("stuck_fraction", O_STUCK_FRACTION, float),
    ("amplitude", O_AMPLITUDE, float),
    ("n_switches", O_N_SWITCHES, int),
    ("deflection", O_DEFLECTION, float),
    ("terminal_event", O_TERMINAL_EVENT, int),
)
INFO_KEYS = tuple(name for name, _, _ in INFO_FIELDS)


_INFO_SLOTS = np.array([slot for _, slot, _ in INFO_FIELDS])


def infos_from_outputs(outputs: np.ndarray) -> dict[str, np.ndarray]:
    """The ``info`` dict of N copies from their output rows (arrays of length N)."""
    columns = outputs[:, _INFO_SLOTS].T.copy()
    return {
        name: columns[j].astype(np.int64) if kind is int else columns[j]
        for j, (name, _, kind) in enumerate(INFO_FIELDS)
    }


# ----------------------------------------------------------------------------- spaces
def action_space() -> spaces.Box:
    """``Box(-1, 1, (2,), float32)``: phase command and direction (see :func:`action_to_controls`)."""
    return spaces.Box(-1.0, 1.0, (2,), np.float32)


def observation_space(config: Any = None) -> spaces.Box | spaces.Dict:
    """The observation space of an env config (:func:`observation_layout`; a Dict with the
    privileged option); without one ``Box(OBS_LOW, OBS_HIGH, (OBS_SIZE,), float32)``."""
    if config is None:
        return spaces.Box(OBS_LOW, OBS_HIGH, dtype=np.float32)
    if isinstance(config, bool):
        return observation_layout(config).space()
    from vibrobot_env.envs import options

    return options.observation_space(observation_layout(config), options.env_options(config))


# ----------------------------------------------------------------------------- actions
#: Action component 0 is the phase command, component 1 the direction.
ACTION_PHASE, ACTION_DIRECTION = 0, 1


#: Kinds of action dtypes taken as they are (bool, int, uint, float); complex, text and the
#: like are refused (a complex action would lose its imaginary part with only a warning).
REAL_DTYPE_KINDS = "biuf"


def check_action(action: Any, n: int | None = None, size: int = 2) -> np.ndarray:
    """Validate an action (shape (size,), or (n, size) for n copies; size 2, or 1 for the
    velocity action) as float64; NaN/inf raise, so do complex values and text.

    Out-of-range values are allowed: component 0 is clipped to [-1, 1], component 1 only
    matters by its sign.
    """
    arr = np.asarray(action)
    if arr.dtype.kind not in REAL_DTYPE_KINDS:
        if arr.dtype.kind != "O":
            raise ValueError(f"action must be real numbers, got {action!r} (dtype {arr.dtype})")
        try:  # a sequence of numbers of mixed types
            arr = arr.astype(np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be real numbers (not complex), got {action!r}") from None
    arr = arr.astype(np.float64, copy=False)
    shape = (size,) if n is None else (n, size)
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"action must be finite, got {arr.tolist()}")
    return arr


def action_to_controls(action: Any) -> tuple[float, int]:
    """``action`` (2,) -> ``(phase_shift [rad] in [0, pi], detuning_sign in {-1, +1})``.

    Component 0 is clipped to [-1, 1] and mapped linearly, ``phi0 = (a0 + 1) pi / 2``;
    component 1 >= 0 gives detuning sign +1, < 0 gives -1.
    """
    a = check_action(action)
    a0 = min(max(float(a[ACTION_PHASE]), -1.0), 1.0)
    return 0.5 * (a0 + 1.0) * math.pi, 1 if a[ACTION_DIRECTION] >= 0.0 else -1


def controls_to_action(phase_shift: Any, detuning_sign: Any) -> np.ndarray:
    """Inverse of :func:`action_to_controls`: ``phase_shift`` in [0, pi] (arrays allowed)."""
    phase = np.asarray(phase_shift, dtype=np.float64)
    sign = np.asarray(detuning_sign, dtype=np.float64)
    if not (np.isfinite(phase).all() and np.isfinite(sign).all()):
        raise ValueError(
            f"phase_shift and detuning_sign must be finite, got {phase_shift!r}, {detuning_sign!r}"
        )
    if np.any(phase < 0.0) or np.any(phase > math.pi):
        raise ValueError(f"phase_shift must lie in [0, pi], got {phase_shift!r}")
    if not np.isin(sign, (-1.0, 1.0)).all():
        raise ValueError(f"detuning_sign must be +1 or -1, got {detuning_sign!r}")
    a0 = 2.0 * phase / math.pi - 1.0
    return np.stack(np.broadcast_arrays(a0, sign), axis=-1).astype(np.float32)


# ----------------------------------------------------------------------------- episode end
def episode_end(terminal_event: Any, steps: Any, max_steps: int) -> tuple[Any, Any]:
    """``(terminated, truncated)`` from the output slot ``terminal_event`` and the steps taken
    since reset (scalars or arrays over copies).

    An episode terminates when its last step reported a terminal event (VibroBot-v0 has
    none) and is truncated after ``max_steps`` control intervals.  The single env, the
    native vector env and the SB3 adapter all decide the episode end here.
    """
    return terminal_event != TERMINAL_NONE, steps >= max_steps


# ----------------------------------------------------------------------------- fast paths
def info_from_row(row: list[float]) -> dict[str, Any]:
    """The ``info`` dict of one copy from its output row as a list (``outputs.tolist()``):
    :data:`INFO_FIELDS` written out as one dict display, the single env's per-step fast path
    (``tests/test_env_contract.py`` checks it against the table)."""
    return {
        "time": row[O_TIME],
        "X": row[O_X],
        "mean_velocity": row[O_MEAN_VELOCITY],
        "target": row[O_TARGET],
        "phase_shift": row[O_PHASE_SHIFT],
        "detuning_sign": int(row[O_DETUNING_SIGN]),
        "stuck_fraction": row[O_STUCK_FRACTION],
        "amplitude": row[O_AMPLITUDE],
        "n_switches": int(row[O_N_SWITCHES]),
        "deflection": row[O_DEFLECTION],
        "terminal_event": int(row[O_TERMINAL_EVENT]),
    }


def info_from_outputs(outputs: np.ndarray) -> dict[str, Any]:
    """The ``info`` dict of one copy from its output row (Python scalars)."""
    return info_from_row(outputs.tolist())


def step_result(outputs: np.ndarray, max_steps: float) -> tuple[float, bool, bool, dict[str, Any]]:
    """``(reward, terminated, truncated, info)`` of one copy from its output row after a step,
    with Python scalars; the episode end is :func:`episode_end`'s (one conversion of the row
    for all four: the single env's fast path)."""
    row = outputs.tolist()
    terminated, truncated = episode_end(row[O_TERMINAL_EVENT], row[O_STEPS], max_steps)
    return row[O_REWARD], terminated, truncated, info_from_row(row)
