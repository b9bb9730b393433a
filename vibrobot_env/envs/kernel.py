"""Compiled step of the VibroBot environment, shared by the single and the vector env.

One call turns an action into rotor-speed pieces, advances the exact plant
(:mod:`vibrobot_env.dynamics`) over one control interval and writes the observation, so
that the single env, the native vector env and the SB3 adapter run the very same code and
give bit-identical trajectories.

Parameter vector ``p`` (float64, :data:`N_PARAM`)::

    0 eps   1 alpha   2 beta   3 delta   4 periods_per_step   5 phase_slew
    6 velocity_scale   7 amplitude_scale   8 control_change_weight

Auxiliary output ``aux`` (float64, :data:`N_AUX`)::

    0 status  1 mean_velocity  2 amplitude  3 stuck_fraction  4 n_switches  5 duration
    6 phase_shift (folded to [0, pi])  7 detuning_sign  8 X  9 reward  10 commanded phase

Per-copy memory ``mem`` (float64, :data:`N_MEM`): last phase command, last detuning sign,
last mean velocity, time since reset, steps since reset.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vibrobot_env.dynamics import (
    OUT_AMPLITUDE,
    OUT_MEAN_VELOCITY,
    OUT_N_SWITCHES,
    OUT_SIZE,
    OUT_STATUS,
    OUT_STUCK1,
    OUT_STUCK2,
    PHI1,
    PHI2,
    STATUS_OK,
    X1,
    X2,
    advance_in_place,
    switch_budget,
)
from vibrobot_env.params import SQRT2

N_PARAM = 9
N_AUX = 11
OBS_SIZE = 8
TWO_PI = 2.0 * math.pi
#: Fraction of the no-lift-off headroom ``1/sqrt(alpha) - nu`` that rotor 2 may use to speed up.
LIFT_OFF_HEADROOM = 0.98

OBS_LOW = np.array([-10.0, -10.0, -20.0, 0.0, -1.0, -1.0, -10.0, 0.0], dtype=np.float32)
OBS_HIGH = np.array([10.0, 10.0, 20.0, 10.0, 1.0, 1.0, 10.0, 1.0], dtype=np.float32)


@nb.njit(cache=True)
def action_to_controls(a0, a1):
    """Action -> (phase_shift in [0, pi], detuning_sign): a0 in [-1, 1] maps linearly, a1 >= 0 -> +1.

    Out-of-range a0 is clipped to [-1, 1].
    """
    if a0 < -1.0:
        a0 = -1.0
    elif a0 > 1.0:
        a0 = 1.0
    return 0.5 * (a0 + 1.0) * math.pi, 1.0 if a1 >= 0.0 else -1.0


@nb.njit(cache=True)
def phase_shift_of(state):
    """Current phase shift ``phi2 - phi1`` folded to [0, pi] (phi0 and 2 pi - phi0 are equivalent)."""
    c = (state[PHI2] - state[PHI1]) % TWO_PI
    return c if c <= math.pi else TWO_PI - c


@nb.njit(cache=True)
def slew_rates(alpha, nu, slew):
    """(rate_up, rate_down): rotor 2 may slow down by ``slew``; it may speed up by ``slew`` at most
    and by no more than LIFT_OFF_HEADROOM of the no-lift-off headroom of eq. (9)."""
    headroom = 1.0 / math.sqrt(alpha) - nu
    up = min(slew, LIFT_OFF_HEADROOM * headroom)
    if up < 0.0:
        up = 0.0
    return up, slew


@nb.njit(cache=True)
def plan_slew(state, phase_target, nu, alpha, slew):
    """Rotor-2 speed offset and time that bring the phase shift to ``phase_target`` fastest.

    Either ``phase_target`` or ``2 pi - phase_target`` is acceptable (identical bodies), and
    rotor 2 may run faster (``+rate_up``) or slower (``-rate_down``).
    """
    c = (state[PHI2] - state[PHI1]) % TWO_PI
    up, down = slew_rates(alpha, nu, slew)
    best_t = np.inf
    best_rate = 0.0
    for tgt in (phase_target, TWO_PI - phase_target):
        d_up = (tgt - c) % TWO_PI
        d_down = (c - tgt) % TWO_PI
        if d_up < 1e-13 or d_down < 1e-13:
            return 0.0, 0.0
        if up > 0.0 and d_up / up < best_t:
            best_t = d_up / up
            best_rate = up
        if d_down / down < best_t:
            best_t = d_down / down
            best_rate = -down
    return best_rate, best_t


#: Per-copy memory ``mem``: last phase command, last sign, last mean velocity, time, steps.
MEM_PHASE, MEM_SIGN, MEM_V, MEM_TIME, MEM_STEPS = range(5)
N_MEM = 5


@nb.njit(cache=True)
def env_step(state, a0, a1, p, target, next_target, mem, noise_v, noise_a, obs, aux):
    """Advance one env by one control interval; returns False if the plant integration failed.

    ``state`` and ``mem`` are updated in place, ``obs`` (float32, OBS_SIZE) and ``aux`` are
    written.  ``target`` is the interval's target (reward), ``next_target`` the one shown in
    the observation for the coming interval.
    """
    eps, alpha, beta, delta = p[0], p[1], p[2], p[3]
    phase_target, sign = action_to_controls(a0, a1)
    nu = SQRT2 + sign * eps * delta
    duration = p[4] * TWO_PI / nu
    rate, t_slew = plan_slew(state, phase_target, nu, alpha, p[5])
    if t_slew > duration:
        t_slew = duration
    speeds = np.empty((2, 2))
    durations = np.empty(2)
    speeds[0, 0] = nu
    speeds[0, 1] = nu + rate
    speeds[1, 0] = nu
    speeds[1, 1] = nu
    durations[0] = t_slew
    durations[1] = duration - t_slew
    out = np.zeros(OUT_SIZE)
    advance_in_place(state, speeds, durations, eps, alpha, beta, switch_budget(duration),
                     -np.inf, np.inf, out)
    aux[0] = out[OUT_STATUS]
    if out[OUT_STATUS] != STATUS_OK:
        return False
    v = out[OUT_MEAN_VELOCITY]
    amp = out[OUT_AMPLITUDE]
    stuck = 0.5 * (out[OUT_STUCK1] + out[OUT_STUCK2])
    reward = -abs(v - target) / p[6]
    if p[8] > 0.0:
        reward -= p[8] * (abs(phase_target - mem[MEM_PHASE]) / math.pi
                          + 0.5 * abs(sign - mem[MEM_SIGN]))
    aux[1] = v
    aux[2] = amp
    aux[3] = stuck
    aux[4] = out[OUT_N_SWITCHES]
    aux[5] = duration
    aux[6] = phase_shift_of(state)
    aux[7] = sign
    aux[8] = 0.5 * (state[X1] + state[X2])
    aux[9] = reward
    aux[10] = phase_target
    write_obs(obs, v / p[6] + noise_v, next_target / p[6], amp / p[7] + noise_a, aux[6], sign,
              mem[MEM_V] / p[6], stuck)
    mem[MEM_PHASE] = phase_target
    mem[MEM_SIGN] = sign
    mem[MEM_V] = v
    mem[MEM_TIME] += duration
    mem[MEM_STEPS] += 1.0
    return True


@nb.njit(cache=True)
def write_obs(obs, v_meas, target_n, amp_n, phase, sign, v_prev_n, stuck):
    """Fill the normalised observation (see the env docstring), clipped to its bounds."""
    obs[0] = v_meas
    obs[1] = target_n
    obs[2] = target_n - v_meas
    obs[3] = amp_n
    obs[4] = 2.0 * phase / math.pi - 1.0
    obs[5] = sign
    obs[6] = v_prev_n
    obs[7] = stuck
    for i in range(OBS_SIZE):
        lo = OBS_LOW[i]
        hi = OBS_HIGH[i]
        if obs[i] < lo:
            obs[i] = lo
        elif obs[i] > hi:
            obs[i] = hi


@nb.njit(cache=True, parallel=True)
def env_step_many(states, actions, p, targets, next_targets, mem, noise, obs, aux, ok, active):
    """``env_step`` for the N envs with ``active[i]`` in parallel (one compiled call)."""
    for i in nb.prange(states.shape[0]):
        if not active[i]:
            ok[i] = True
            continue
        ok[i] = env_step(states[i], actions[i, 0], actions[i, 1], p[i], targets[i],
                         next_targets[i], mem[i], noise[i, 0], noise[i, 1], obs[i], aux[i])


__all__ = [
    "MEM_PHASE",
    "MEM_SIGN",
    "MEM_STEPS",
    "MEM_TIME",
    "MEM_V",
    "N_AUX",
    "N_MEM",
    "N_PARAM",
    "OBS_HIGH",
    "OBS_LOW",
    "OBS_SIZE",
    "action_to_controls",
    "env_step",
    "env_step_many",
    "phase_shift_of",
    "plan_slew",
    "slew_rates",
    "write_obs",
]
