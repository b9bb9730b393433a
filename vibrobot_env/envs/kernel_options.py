"""Compiled parts of the env options of :mod:`vibrobot_env.envs.options` (issue 22): the
nominal inverse for the velocity action and the feedforward, the observation history, the
target age and the privileged components.  :func:`vibrobot_env.envs.kernel.step_copy` and
:func:`~vibrobot_env.envs.kernel.reset_copy` call them; each does nothing while its
parameter slot says the option is off.

An observation row is laid out as: the current observation (``m`` components: 8, or 9 with
the error integral), ``k`` history groups of ``m + a`` components (``a`` the action size),
the target age (one component, if on), then the privileged components.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vibrobot_env.dynamics import MODE1, MODE2, PHI1, PHI2, V1, V2, X1, X2
from vibrobot_env.envs.data_contract import (
    OBS_SIZE,
    P_ALPHA,
    P_BETA,
    P_DELTA,
    P_EPS,
    P_ERROR_INTEGRAL_LIMIT,
    P_HISTORY_LENGTH,
    P_PRIVILEGED,
    P_TARGET_AGE_LIMIT,
    P_VELOCITY_ACTIONS,
    PRIV_ALPHA,
    PRIV_BETA,
    PRIV_CONTACT_MODE_1,
    PRIV_CONTACT_MODE_2,
    PRIV_DEFLECTION,
    PRIV_DEFLECTION_RATE,
    PRIV_DELTA,
    PRIV_EPS,
    PRIV_FEEDFORWARD_DIRECTION,
    PRIV_FEEDFORWARD_PHASE,
    PRIV_PHASE_DIFFERENCE,
    PRIV_ROTOR_PHASE,
    PRIV_VELOCITY_1,
    PRIV_VELOCITY_2,
    R_PARAMS,
)
from vibrobot_env.envs.options import INV_PHASE, INV_SIGN, INV_SMOOTH, INV_VELOCITY

TWO_PI = 2.0 * math.pi


@nb.njit(cache=True)
def inverse_command(inverse, v):
    """``(phi0, detuning_sign)`` of the tabulated nominal inverse (options.inverse_table) at
    velocity ``v``: clamped to the table, linear within a cell on one branch, else the
    nearer node (the rule of the controllers' ``TabulatedInverse``)."""
    nodes = inverse[INV_VELOCITY]
    n = nodes.shape[0]
    q = min(max(v, nodes[0]), nodes[n - 1])
    j = min(max(np.searchsorted(nodes, q, side="right") - 1, 0), n - 2)
    w = (q - nodes[j]) / (nodes[j + 1] - nodes[j])
    if inverse[INV_SMOOTH, j] > 0.0:
        phase = inverse[INV_PHASE, j] + w * (inverse[INV_PHASE, j + 1] - inverse[INV_PHASE, j])
        return phase, inverse[INV_SIGN, j]
    near = j if w < 0.5 else j + 1
    return inverse[INV_PHASE, near], inverse[INV_SIGN, near]


@nb.njit(cache=True)
def velocity_actions(record):
    """Whether the copy's action is a velocity command (``action.mode`` velocity)."""
    return record[R_PARAMS + P_VELOCITY_ACTIONS] > 0.0


@nb.njit(cache=True)
def row_sizes(record):
    """``(m, a, k)``: current observation size, action size and history length."""
    m = OBS_SIZE + 1 if record[R_PARAMS + P_ERROR_INTEGRAL_LIMIT] > 0.0 else OBS_SIZE
    a = 1 if velocity_actions(record) else 2
    return m, a, int(record[R_PARAMS + P_HISTORY_LENGTH])


@nb.njit(cache=True)
def shift_history(record, obs, act0, act1):
    """Before a step writes its observation: the groups move one lag back (the oldest is
    dropped) and group 1 becomes the current observation (still the previous one) and the
    step's applied action ``(act0[, act1])``."""
    m, a, k = row_sizes(record)
    if k == 0:
        return
    g = m + a
    for j in range(k - 1, 0, -1):
        for c in range(g):
            obs[m + j * g + c] = obs[m + (j - 1) * g + c]
    for c in range(m):
        obs[m + c] = obs[c]
    obs[2 * m] = act0
    if a == 2:
        obs[2 * m + 1] = act1


@nb.njit(cache=True)
def fill_history(record, obs, act0, act1):
    """At reset: every group holds the reset observation and the reset command."""
    m, a, k = row_sizes(record)
    g = m + a
    for j in range(k):
        for c in range(m):
            obs[m + j * g + c] = obs[c]
        obs[m + j * g + m] = act0
        if a == 2:
            obs[m + j * g + m + 1] = act1


@nb.njit(cache=True)
def after_history(record):
    """Index of the first slot of the observation row after the current observation and its
    history groups."""
    m, a, k = row_sizes(record)
    return m + k * (m + a)


@nb.njit(cache=True)
def target_age_slot(record):
    """Index of the target age in the observation row (after the history), -1 if it is off."""
    if record[R_PARAMS + P_TARGET_AGE_LIMIT] <= 0.0:
        return -1
    return after_history(record)


@nb.njit(cache=True)
def write_target_age(record, obs, changed):
    """The target age after a step (``changed``: the coming interval's target differs from the
    last one's) or at reset (``changed`` True): 0 on a change, else one more, capped at the limit."""
    p = target_age_slot(record)
    if p < 0:
        return
    if changed:
        obs[p] = 0.0
    else:
        obs[p] = min(obs[p] + 1.0, record[R_PARAMS + P_TARGET_AGE_LIMIT])


@nb.njit(cache=True)
def write_privileged(record, obs, state, target, inverse):
    """The privileged components (after the history and the target age), if the option is on:
    the copy's true parameters, its plant ``state`` and the feedforward of the nominal inverse
    at ``target``."""
    if record[R_PARAMS + P_PRIVILEGED] <= 0.0:
        return
    p = after_history(record) + (0 if target_age_slot(record) < 0 else 1)
    obs[p + PRIV_EPS] = record[R_PARAMS + P_EPS]
    obs[p + PRIV_ALPHA] = record[R_PARAMS + P_ALPHA]
    obs[p + PRIV_BETA] = record[R_PARAMS + P_BETA]
    obs[p + PRIV_DELTA] = record[R_PARAMS + P_DELTA]
    obs[p + PRIV_DEFLECTION] = state[X2] - state[X1]
    obs[p + PRIV_DEFLECTION_RATE] = state[V2] - state[V1]
    obs[p + PRIV_VELOCITY_1] = state[V1]
    obs[p + PRIV_VELOCITY_2] = state[V2]
    obs[p + PRIV_ROTOR_PHASE] = state[PHI1] % TWO_PI
    obs[p + PRIV_PHASE_DIFFERENCE] = (state[PHI2] - state[PHI1]) % TWO_PI
    obs[p + PRIV_CONTACT_MODE_1] = state[MODE1]
    obs[p + PRIV_CONTACT_MODE_2] = state[MODE2]
    phase, sign = inverse_command(inverse, target)
    obs[p + PRIV_FEEDFORWARD_PHASE] = 2.0 * phase / math.pi - 1.0
    obs[p + PRIV_FEEDFORWARD_DIRECTION] = sign
