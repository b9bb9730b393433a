"""The VibroBot-v0 Gymnasium environment (single copy)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vibrobot_env.envs import kernel
from vibrobot_env.envs.core import VibroBotCore, check_action
from vibrobot_env.envs.render import Renderer


def action_to_controls(action: Any) -> tuple[float, int]:
    """``action`` (2,) -> ``(phase_shift [rad] in [0, pi], detuning_sign in {-1, +1})``.

    Component 0 is clipped to [-1, 1] and mapped linearly to [0, pi]; component 1 >= 0 gives +1.
    """
    a = check_action(action)
    phase, sign = kernel.action_to_controls(float(a[0]), float(a[1]))
    return float(phase), int(sign)


def controls_to_action(phase_shift: Any, detuning_sign: Any) -> np.ndarray:
    """Inverse of :func:`action_to_controls`: ``phase_shift`` in [0, pi] (arrays allowed)."""
    phase = np.asarray(phase_shift, dtype=np.float64)
    sign = np.asarray(detuning_sign, dtype=np.float64)
    if not (np.isfinite(phase).all() and np.isfinite(sign).all()):
        raise ValueError(f"phase_shift and detuning_sign must be finite, got {phase_shift!r}, "
                         f"{detuning_sign!r}")
    if np.any(phase < 0.0) or np.any(phase > math.pi):
        raise ValueError(f"phase_shift must lie in [0, pi], got {phase_shift!r}")
    if not np.isin(sign, (-1.0, 1.0)).all():
        raise ValueError(f"detuning_sign must be +1 or -1, got {detuning_sign!r}")
    a0 = 2.0 * phase / math.pi - 1.0
    return np.stack(np.broadcast_arrays(a0, sign), axis=-1).astype(np.float32)


class VibroBotEnv(gym.Env):
    r"""Track a target average velocity with the two-body vibration-driven robot.

    ## Description

    Two equal bodies joined by a linear spring slide on a rough plane with Coulomb friction.
    Each carries an unbalance rotor; the rotors turn at ``nu = sqrt(2) + s eps Delta``, close
    to the spring's natural frequency sqrt(2) (eq. 11 of the paper).  The average velocity of
    the robot's centre ``X = (x1 + x2)/2`` is set by the phase shift ``phi0`` between the
    rotors (speed) and the sign ``s`` of the detuning (direction).  The plant is the *exact*
    nonsmooth ODE (6)-(8) with stick phases, integrated by :mod:`vibrobot_env.dynamics`.

    A step is one control interval of ``periods_per_step`` whole excitation periods
    ``2 pi / nu`` (default 5, i.e. ``T ~ 21.4`` time units).  From rest the robot needs about 300
    time units (~70 periods) to come within 2 % of its steady speed, and the averaged model's
    slow variables evolve on the time scale ``1/eps ~ 20``; an interval of ~21 time units is
    short enough to act about fifteen times per settling time and long enough that the
    interval's mean velocity is a clean, ripple-free measurement (the per-period mean
    velocity ripples by < 1e-3 of its value in steady motion).

    A change of phase shift is carried out by rotor 2 running faster or slower than rotor 1
    by at most ``phase_slew`` (default 0.1, i.e. 7 % of the rotor speed; 2.5 rad/s at the
    prototype's time scale of 25 1/s, so a change of pi takes ~31 time units = 1.3 s).  Speeding
    up is also limited to 98 % of the headroom left by the no-lift-off condition (9); the
    faster of the four routes (up or down, to ``phi0`` or to the equivalent ``2 pi - phi0``) is
    taken.  A change of the detuning sign changes both rotor speeds at the interval boundary.
    Rotor angles are continuous across steps.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``

    | Num | Action         | Meaning                                                      |
    |-----|----------------|--------------------------------------------------------------|
    | 0   | phase command  | ``phi0 = (a0 + 1) pi / 2`` in [0, pi]; clipped to [-1, 1]     |
    | 1   | direction      | ``a1 >= 0``: detuning ``+Delta``; ``a1 < 0``: ``-Delta``         |

    NaN or inf raise ``ValueError``; a wrong shape raises ``ValueError``.  Helpers:
    :func:`action_to_controls` and :func:`controls_to_action`.

    ## Observation Space

    ``Box(low, high, (8,), float32)``; ``v_top`` is the plant's top steady speed (from the
    exact steady-state map), ``a_scale = beta / (sqrt(2) Delta)``.  Everything is measurable on
    the robot (odometry, a spring-deflection sensor, the rotor encoders).

    | Num | Observation                                   | Normalisation        | Bounds    |
    |-----|-----------------------------------------------|----------------------|-----------|
    | 0   | mean velocity of X over the last interval     | / v_top              | [-10, 10] |
    | 1   | target velocity for the coming interval       | / v_top              | [-10, 10] |
    | 2   | tracking error, obs[1] - obs[0]               | / v_top              | [-20, 20] |
    | 3   | spring-deflection amplitude at interval end   | / a_scale            | [0, 10]   |
    | 4   | current phase shift phi0 (folded to [0, pi])  | 2 phi0 / pi - 1      | [-1, 1]   |
    | 5   | current detuning sign                         | +-1                  | [-1, 1]   |
    | 6   | mean velocity of the interval before the last | / v_top              | [-10, 10] |
    | 7   | fraction of the last interval spent stuck     | mean of both bodies  | [0, 1]    |

    Component 6 gives a memoryless policy the velocity trend (the plant's slow dynamics in
    ``(V, a)`` are second order); component 7 flags stick-dominated motion.  Optional Gaussian
    noise (``observation_noise``) is added to components 0, 2 and 3.

    ## Rewards

    ``r = -|v - v_target| / v_top - w (|dphi0| / pi + |ds| / 2)``, with ``v`` the interval's
    mean velocity, ``v_target`` its target and ``w = reward.control_change_weight`` (default
    0).  The reward is a Python ``float``.

    ## Starting State

    Rest at the origin (``x1 = x2 = v1 = v2 = 0``), ``phi1 = phi2 = 0`` (phase shift 0),
    detuning sign +1; contact modes by the Coulomb law.  ``reset(options={"state": ...})``
    accepts 6 values ``(x1, x2, v1, v2, phi1, phi2)`` or a full 8-value state.

    ## Episode End

    No termination.  Truncation after ``max_episode_steps`` intervals (default 200, about
    4300 time units, enough for three settled target changes).

    ## Arguments

    ``gym.make("vibrobot_env/VibroBot-v0", config={...}, render_mode=None)``; ``config``
    overrides :func:`vibrobot_env.config.default_config` (validated; unknown keys raise).
    ``reset(seed=..., options={"state": ..., "target_schedule": ..., "params": ...})``:
    ``target_schedule`` is a number, per-step targets, or ``[(start_step, value), ...]``;
    ``params`` a :class:`~vibrobot_env.VibroParams` or a dict of its fields for this episode.

    ``info`` holds ``time, X, mean_velocity, target, phase_shift, detuning_sign,
    stuck_fraction, amplitude, n_switches`` in the paper's dimensionless units.

    ## Vectorized environment

    ``gym.make_vec("vibrobot_env/VibroBot-v0", num_envs=N, vectorization_mode="vector_entry_point")``
    returns :class:`~vibrobot_env.envs.vector.VibroBotVectorEnv`, which steps all copies in
    one parallel compiled call (NEXT_STEP autoreset).  Copy ``i`` seeded with ``seed`` uses
    ``seed + i`` and reproduces the single env with that seed exactly.

    ## Version History

    * v0: initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, config: dict[str, Any] | None = None, render_mode: str | None = None):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or "
                             f"None, got {render_mode!r}")
        self.core = VibroBotCore(1, config)
        self.config = self.core.config
        self.params = self.core.params
        self.render_mode = render_mode
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.observation_space = spaces.Box(kernel.OBS_LOW, kernel.OBS_HIGH, dtype=np.float32)
        self._renderer: Renderer | None = None
        if render_mode == "rgb_array":
            self._renderer = Renderer(self.config["render"], self.core.scales.velocity)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        obs, info = self.core.reset_one(0, seed=seed, options=options)
        if self._renderer is not None:
            self._renderer.clear()
        return obs, info

    def step(self, action: Any):
        a = check_action(action)
        obs, reward, truncated = self.core.step_one(0, a)
        info = self.core.info(0)
        if self._renderer is not None:
            self._renderer.record(info)
        return obs, reward, False, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        assert self._renderer is not None
        return self._renderer.draw(self.core.states[0], self.core.info(0) if self.core.steps[0]
                                   else None)

    def close(self):
        self._renderer = None
