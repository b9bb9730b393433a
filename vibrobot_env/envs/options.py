"""The env's opt-in options for learners (issue 22): history, target age, privileged
information and the velocity action.  All are off by default; off, the env is what it was bit for bit.

Each is computed in the compiled step (:mod:`vibrobot_env.envs.kernel_options`), like the
error integral, so the single env, the native vector env and the SB3 adapter give
bit-identical results.  The names are in :mod:`vibrobot_env.envs.data_contract`.

**Observation history** (config ``observation: {history: {enabled: true, length: k}}``,
``k`` in [1, 64], default 4): the deployable observation is the current observation ``o_t``
(the 8 components, plus ``error_integral`` if that option is on: ``m`` components), then
``k`` groups, newest first: group ``j`` (1..k) is ``o_{t-j}`` (as observed: noisy, clipped,
float32) followed by the action ``a_{t-j}`` taken after it, as the env applied it (controls
mode: ``phase_command`` clipped to [-1, 1] and ``direction`` as the sign +-1; velocity mode:
``velocity_command`` clipped to [-1, 1]).  Names: ``<component>_lag<j>``
(:func:`~vibrobot_env.envs.data_contract.history_name`), e.g. ``mean_velocity_lag1``,
``direction_lag3``.  Before the first step every group holds the reset observation and the
reset command: controls mode ``(2 phi0/pi - 1, +1)`` for the reset phase shift ``phi0``
(``(-1, +1)`` at rest at the origin), the controls the control-change penalty compares the
first action with; velocity mode ``0``.  Bounds: those of the current components; actions
[-1, 1].  Observation size ``m + k (m + a)``, ``a`` the action size.

**Target age** (config ``observation: {target_age: {enabled: true, limit: L}}``, ``L`` an
integer in [1, 10000], default 32): one component ``target_age`` after the history (or after
the current observation without it): the number of intervals the shown target has stayed the
same, capped at ``L``.  It is 0 at reset and whenever the coming interval's target differs
from the last one's (any change: on a ramp or a sinusoid it stays 0), else the previous value
plus 1.  Deployable: the robot knows its own target schedule.  Bounds ``[0, L]``.  Why: a
planner that fixes a boost or brake plan when the target jumps acts on the time since the
jump, which the observation (and a short history) does not show (docs/rl_study.md).

**Privileged information** (config ``observation: {privileged: {enabled: true}}``): **not
deployable** -- no robot measures it; it is for asymmetric critics, privileged teachers and
labels.  The observation becomes ``Dict({"observation": Box, "privileged": Box})``: the
deployable observation (with the history if on) under ``observation``, unchanged, and
:data:`~vibrobot_env.envs.data_contract.PRIVILEGED_COMPONENTS` under ``privileged``: the
episode's true ``eps, alpha, beta, delta``, the full mechanical state after the step
(deflection ``x2 - x1``, its rate ``v2 - v1``, both body velocities, rotor 1's angle and the
phase difference ``phi2 - phi1`` mod 2 pi, both contact modes) and the nominal exact map's
feedforward for the coming target (the target the observation shows), as an action ``(2
phi0/pi - 1, sign)``.  Positions themselves are left out: the plant is translation
invariant.  Rotor 1's angle is close to 0 (or 2 pi) at every interval end, an interval being
whole periods of rotor 1, except at the envelope; the phase difference is what the spring's
forcing phase depends on.  Bounds are infinite where the model has none (plant parameters
above, velocities, deflection: Gymnasium's checker warns about them).  A Dict keeps the two
apart for learners that must not mix them (SB3's ``MultiInputPolicy`` and ``VecNormalize``
take it as it is; an asymmetric actor reads ``observation`` only), where an ``info`` entry
would reach neither a critic nor ``VecNormalize``.

**Velocity action** (config ``action: {mode: velocity}``; default ``controls``): the action
is ``Box(-1, 1, (1,), float32)``, one ``velocity_command`` ``c``: the policy asks for the
steady velocity ``clip(c, -1, 1) v_top`` (``v_top`` the nominal plant's top speed), and the
env turns it into ``phi0`` and the detuning sign by the nominal plant's exact steady-state
map (:meth:`~vibrobot_env.exact_map.VelocityMap.controls_for`, the exact-map controller's
inverse), tabulated on :data:`INVERSE_NODES` velocities in ``[v_min, v_max]`` and
interpolated linearly within a cell that does not change branch (else the nearer node).
The steady velocity of the controls it gives, on the nominal map, is the command within
1e-4 v_top (measured: at most 7.3e-5 v_top over 20 000 uniform commands, median 4e-9);
``phi0`` itself may differ from the exact inverse's by up to 0.006 rad where the map is flat
(near ``v_min`` and ``v_max``) and by a branch's jump within one cell (6.7e-4) of a change of
branch, where both reach the same speed.  Commands beyond ``[v_min, v_max]`` give the nearest end's
controls (at the prototype ``v_min = -0.77 v_top``).  On a randomised plant the same
command reaches another speed: the map is the nominal one.  The slew limits, the envelope
and the control-change penalty act on the resulting controls as in the controls mode.
NaN, inf, complex, text or a shape other than ``(1,)`` (``(n, 1)`` batched) are refused.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from vibrobot_env.config import config_option
from vibrobot_env.envs.data_contract import (
    CONTROL_ACTION_COMPONENTS,
    N_PRIVILEGED,
    OBS_KEY,
    OPTIONS_LAYOUT_VERSION,
    PRIVILEGED_KEY,
    PRIVILEGED_LAYOUT,
    TARGET_AGE,
    VELOCITY_ACTION_COMPONENTS,
    ObsLayout,
    history_name,
    privileged_space,
)
from vibrobot_env.params import VibroParams

__all__ = [
    "INVERSE_NODES",
    "NO_INVERSE",
    "EnvOptions",
    "env_options",
    "inverse_table",
    "observation_space",
    "options_layout",
    "present",
    "privileged_components",
]

#: Nodes of the tabulated nominal inverse (as the MPC oracle's and the feedback controller's).
INVERSE_NODES = 8193
#: Rows of an inverse table: velocity nodes, phi0, detuning sign, 1 where the cell to the
#: next node stays on one branch (no sign change, no phi0 jump > :data:`INVERSE_JUMP`).
INV_VELOCITY, INV_PHASE, INV_SIGN, INV_SMOOTH = range(4)
INVERSE_JUMP = 0.05
#: The table of an engine that needs none (the compiled step never reads it).
NO_INVERSE = np.zeros((4, 2))
NO_INVERSE.flags.writeable = False


@dataclass(frozen=True)
class EnvOptions:
    """The issue-22 options of an env config (module docstring)."""

    history_length: int  # 0: off
    privileged: bool
    velocity_actions: bool
    target_age_limit: int = 0  # 0: off

    @property
    def needs_inverse(self) -> bool:
        """Whether the compiled step reads the nominal inverse table."""
        return self.privileged or self.velocity_actions

    @property
    def action_components(self) -> tuple[str, ...]:
        return VELOCITY_ACTION_COMPONENTS if self.velocity_actions else CONTROL_ACTION_COMPONENTS

    def row_size(self, layout: ObsLayout) -> int:
        """Width of the engine's observation rows: the layout's plus the privileged part."""
        return layout.size + (N_PRIVILEGED if self.privileged else 0)

    def action_space(self) -> spaces.Box:
        """``Box(-1, 1, (2,))`` (controls) or ``Box(-1, 1, (1,))`` (velocity), float32."""
        return spaces.Box(-1.0, 1.0, (len(self.action_components),), np.float32)


def env_options(config: Any) -> EnvOptions:
    """The options of ``config`` (a merged config or what ``make_config`` takes)."""
    history = config_option(config, "history")
    target_age = config_option(config, "target_age")
    return EnvOptions(
        history_length=int(history["length"]) if history["enabled"] else 0,
        privileged=bool(config_option(config, "privileged")["enabled"]),
        velocity_actions=config_option(config, "action")["mode"] == "velocity",
        target_age_limit=int(target_age["limit"]) if target_age["enabled"] else 0,
    )


def options_layout(base: ObsLayout, options: EnvOptions) -> ObsLayout:
    """The layout ``base`` (version 1 or 2) with the history, target-age and privileged options."""
    if options.history_length == 0 and not options.privileged and options.target_age_limit == 0:
        return base
    names, low, high = list(base.components), [base.low], [base.high]
    actions = options.action_components
    for lag in range(1, options.history_length + 1):
        names += [history_name(n, lag) for n in (*base.components, *actions)]
        low += [base.low, np.full(len(actions), -1.0, np.float32)]
        high += [base.high, np.full(len(actions), 1.0, np.float32)]
    if options.target_age_limit:
        names.append(TARGET_AGE)
        low.append(np.zeros(1, np.float32))
        high.append(np.full(1, float(options.target_age_limit), np.float32))
    return ObsLayout(
        tuple(names),
        OPTIONS_LAYOUT_VERSION,
        np.concatenate(low).astype(np.float32),
        np.concatenate(high).astype(np.float32),
    )


def privileged_components(options: EnvOptions) -> tuple[str, ...]:
    """The privileged components of an env's rows (empty when the option is off)."""
    return PRIVILEGED_LAYOUT if options.privileged else ()


def observation_space(layout: ObsLayout, options: EnvOptions) -> spaces.Box | spaces.Dict:
    """The layout's Box, or with the privileged option ``Dict({"observation": that Box,
    "privileged": data_contract.privileged_space()})``."""
    if not options.privileged:
        return layout.space()
    return spaces.Dict({OBS_KEY: layout.space(), PRIVILEGED_KEY: privileged_space()})


def present(layout: ObsLayout, options: EnvOptions, rows: np.ndarray) -> Any:
    """What a front end returns for engine observation rows (``(width,)`` or ``(n, width)``):
    a copy, or with the privileged option the Dict of copies of the two parts."""
    if not options.privileged:
        return rows.copy()
    return {OBS_KEY: rows[..., : layout.size].copy(), PRIVILEGED_KEY: rows[..., layout.size :].copy()}


@functools.lru_cache(maxsize=8)
def _cached_table(params: VibroParams) -> np.ndarray:
    from vibrobot_env.exact_map import exact_velocity_map

    vmap = exact_velocity_map(params)
    v = np.linspace(float(vmap.v_min), float(vmap.v_max), INVERSE_NODES)
    controls = vmap.controls_for(v)
    phi = np.asarray(controls.phi0, dtype=np.float64)
    sign = np.asarray(controls.detuning_sign, dtype=np.float64)
    smooth = np.zeros(INVERSE_NODES)
    smooth[:-1] = (np.abs(np.diff(phi)) <= INVERSE_JUMP) & (np.diff(sign) == 0)
    table = np.stack([v, phi, sign, smooth])
    table.flags.writeable = False
    return table


def inverse_table(params: VibroParams) -> np.ndarray:
    """The nominal exact map's inverse of plant ``params``, tabulated (rows ``INV_*``;
    read-only, computed once per plant in a process: about a second)."""
    return _cached_table(params)
