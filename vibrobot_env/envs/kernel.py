"""Compiled step of the VibroBot environment, shared by the single and the vector env.

One call turns an action into rotor-speed pieces, advances the exact plant
(:mod:`vibrobot_env.dynamics`) over one control interval, scores it and writes the
observation, so that the single env, the native vector env and the SB3 adapter run the very
same code and give bit-identical trajectories.  Every array is indexed through the slot
names of :mod:`vibrobot_env.envs.data_contract`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vibrobot_env.dynamics import (
    OUT_AMPLITUDE,
    OUT_ENVELOPE_EVENT,
    OUT_EVENT_TIME,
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
    fold_phase_shift,
    switch_budget,
)
from vibrobot_env.dynamics.events import resolve_start
from vibrobot_env.dynamics.segments import amplitude
from vibrobot_env.envs.data_contract import (
    ACTION_DIRECTION,
    ACTION_PHASE,
    M_DETUNING_SIGN,
    M_ERROR_INTEGRAL,
    M_MEAN_VELOCITY,
    M_PHASE_COMMAND,
    M_STEPS,
    M_TIME,
    NOISE_AMPLITUDE,
    NOISE_VELOCITY,
    O_AMPLITUDE,
    O_DEFLECTION,
    O_DETUNING_SIGN,
    O_DURATION,
    O_MEAN_VELOCITY,
    O_N_SWITCHES,
    O_PHASE_COMMAND,
    O_PHASE_SHIFT,
    O_REWARD,
    O_STATUS,
    O_STEPS,
    O_STUCK_FRACTION,
    O_TARGET,
    O_TERMINAL_EVENT,
    O_TIME,
    O_X,
    OBS_DETUNING_SIGN,
    OBS_ERROR_INTEGRAL,
    OBS_HIGH,
    OBS_LOW,
    OBS_MEAN_VELOCITY,
    OBS_PHASE_SHIFT,
    OBS_PREVIOUS_MEAN_VELOCITY,
    OBS_SIZE,
    OBS_SPRING_AMPLITUDE,
    OBS_STUCK_FRACTION,
    OBS_TARGET_VELOCITY,
    OBS_TRACKING_ERROR,
    P_ALPHA,
    P_AMPLITUDE_SCALE,
    P_BETA,
    P_CONTROL_CHANGE_WEIGHT,
    P_DEFLECTION_MAX,
    P_DEFLECTION_MIN,
    P_DELTA,
    P_EPS,
    P_ERROR_INTEGRAL_GAIN,
    P_ERROR_INTEGRAL_LIMIT,
    P_PERIODS_PER_STEP,
    P_PHASE_SLEW,
    P_STANDING_STILL_BASELINE,
    P_TERMINAL_PENALTY,
    P_VELOCITY_SCALE,
    R_MEMORY,
    R_NOISE,
    R_OUTPUTS,
    R_PARAMS,
    R_SCRATCH,
    R_STATE,
    TERMINAL_NONE,
)
from vibrobot_env.envs.kernel_options import (
    fill_history,
    inverse_command,
    shift_history,
    velocity_actions,
    write_privileged,
    write_target_age,
)
from vibrobot_env.params import SQRT2

TWO_PI = 2.0 * math.pi
#: Fraction of the no-lift-off headroom ``1/sqrt(alpha) - nu`` that rotor 2 may use to speed up.
LIFT_OFF_HEADROOM = 0.98
#: Status of a step refused because its action was not finite (nothing was changed).
STATUS_BAD_ACTION = -1


@nb.njit(cache=True)
def command_from_action(a0, a1):
    """Action -> (phase_shift in [0, pi], detuning_sign): a0 in [-1, 1] maps linearly, a1 >= 0 -> +1.

    Out-of-range a0 is clipped to [-1, 1] (compiled twin of ``data_contract.action_to_controls``).
    """
    if a0 < -1.0:
        a0 = -1.0
    elif a0 > 1.0:
        a0 = 1.0
    return 0.5 * (a0 + 1.0) * math.pi, 1.0 if a1 >= 0.0 else -1.0


@nb.njit(cache=True)
def phase_shift_of(state):
    """Current phase shift ``phi2 - phi1`` folded to [0, pi] (phi0 and 2 pi - phi0 are equivalent)."""
    return fold_phase_shift(state[PHI2] - state[PHI1])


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
def slew_to_phase(c, phase_target, rate_up, rate_down):
    """Rotor-2 speed offset and time that bring the phase difference ``c`` (in [0, 2 pi)) to
    ``phase_target`` or ``2 pi - phase_target`` fastest (identical bodies), rotor 2 running
    faster (``+rate_up``; not if ``rate_up <= 0``) or slower (``-rate_down``).  ``(0, 0)``
    when ``c`` is already there."""
    best_t = np.inf
    best_rate = 0.0
    for tgt in (phase_target, TWO_PI - phase_target):
        d_up = (tgt - c) % TWO_PI
        d_down = (c - tgt) % TWO_PI
        if d_up < 1e-13 or d_down < 1e-13:
            return 0.0, 0.0
        if rate_up > 0.0 and d_up / rate_up < best_t:
            best_t = d_up / rate_up
            best_rate = rate_up
        if d_down / rate_down < best_t:
            best_t = d_down / rate_down
            best_rate = -rate_down
    return best_rate, best_t


@nb.njit(cache=True)
def plan_slew(state, phase_target, nu, alpha, slew):
    """Rotor-2 speed offset and time that bring the phase shift of ``state`` to
    ``phase_target`` fastest, within the slew limits :func:`slew_rates` at rotor speed ``nu``
    (:func:`slew_to_phase`)."""
    c = (state[PHI2] - state[PHI1]) % TWO_PI
    up, down = slew_rates(alpha, nu, slew)
    return slew_to_phase(c, phase_target, up, down)


@nb.njit(cache=True)
def plan_slews(phase_difference, phase_target, nu, alpha, slew):
    """:func:`plan_slew` for arrays: unfolded phase differences ``phi2 - phi1``, phase targets
    and rotor speeds ``nu`` (1-D, one length; ``alpha`` and ``slew`` scalars).  Returns the
    arrays ``(rate, t_slew)``; the prediction model of the averaged MPC uses it."""
    n = phase_difference.shape[0]
    rate = np.empty(n)
    t_slew = np.empty(n)
    for i in range(n):
        up, down = slew_rates(alpha, nu[i], slew)
        rate[i], t_slew[i] = slew_to_phase(phase_difference[i] % TWO_PI, phase_target[i], up, down)
    return rate, t_slew


@nb.njit(cache=True)
def write_obs(obs, v_meas, target_n, amp_n, phase, sign, v_prev_n, stuck):
    """Fill the normalised observation (data_contract.OBS_COMPONENTS), clipped to its bounds."""
    obs[OBS_MEAN_VELOCITY] = v_meas
    obs[OBS_TARGET_VELOCITY] = target_n
    obs[OBS_TRACKING_ERROR] = target_n - v_meas
    obs[OBS_SPRING_AMPLITUDE] = amp_n
    obs[OBS_PHASE_SHIFT] = 2.0 * phase / math.pi - 1.0
    obs[OBS_DETUNING_SIGN] = sign
    obs[OBS_PREVIOUS_MEAN_VELOCITY] = v_prev_n
    obs[OBS_STUCK_FRACTION] = stuck
    for i in range(OBS_SIZE):
        lo = OBS_LOW[i]
        hi = OBS_HIGH[i]
        if obs[i] < lo:
            obs[i] = lo
        elif obs[i] > hi:
            obs[i] = hi


@nb.njit(cache=True)
def update_error_integral(record, obs):
    """The error-integral observation (config ``observation.error_integral``; off when its
    limit slot is 0): ``I = clip(I + gain * obs[tracking_error], -limit, limit)``, from the
    observed (noisy, normalised, float32) tracking error just written; kept in the memory
    slot and shown as component ``error_integral`` of an observation that has it.  ``record``:
    the copy's record (its parameter and memory fields)."""
    limit = record[R_PARAMS + P_ERROR_INTEGRAL_LIMIT]
    if limit > 0.0:
        integral = (
            record[R_MEMORY + M_ERROR_INTEGRAL]
            + record[R_PARAMS + P_ERROR_INTEGRAL_GAIN] * obs[OBS_TRACKING_ERROR]
        )
        if integral > limit:
            integral = limit
        elif integral < -limit:
            integral = -limit
        record[R_MEMORY + M_ERROR_INTEGRAL] = integral
        if obs.shape[0] > OBS_ERROR_INTEGRAL:
            obs[OBS_ERROR_INTEGRAL] = integral


@nb.njit(cache=True)
def plan_pieces(record, state, phase_target, nu, alpha, slew, duration):
    """Write the interval's rotor-speed pieces into the record's scratch; returns
    ``(speeds, durations)`` views: a slew piece at ``(nu, nu + rate)`` while rotor 2 brings the
    phase shift to ``phase_target``, then the hold at ``(nu, nu)``; no slew piece when the
    phase shift is already there."""
    rate, t_slew = plan_slew(state, phase_target, nu, alpha, slew)
    if t_slew > duration:
        t_slew = duration
    n_pieces = 2 if t_slew > 0.0 else 1
    speeds = record[R_SCRATCH : R_SCRATCH + 2 * n_pieces].reshape((n_pieces, 2))
    durations = record[R_SCRATCH + 4 : R_SCRATCH + 4 + n_pieces]
    speeds[0, 0] = nu
    speeds[0, 1] = nu + rate
    durations[0] = t_slew
    speeds[n_pieces - 1, 0] = nu
    speeds[n_pieces - 1, 1] = nu
    durations[n_pieces - 1] = duration - t_slew
    return speeds, durations


@nb.njit(cache=True)
def interval_reward(record, v, target, event, phase_target, sign):
    """The reward of an interval (the env docstring): ``-|v - target| / v_top``, plus in v1
    the standing-still baseline ``|target| / v_top`` -- forfeited, and the terminal penalty
    lost, when the interval ended at the envelope -- minus the control-change term.  ``record``:
    the copy's record (its parameter and memory fields)."""
    v_scale = record[R_PARAMS + P_VELOCITY_SCALE]
    reward = -abs(v - target) / v_scale
    if event != TERMINAL_NONE:
        reward -= record[R_PARAMS + P_TERMINAL_PENALTY]
    elif record[R_PARAMS + P_STANDING_STILL_BASELINE] > 0.0:
        reward += abs(target) / v_scale
    weight = record[R_PARAMS + P_CONTROL_CHANGE_WEIGHT]
    if weight > 0.0:
        reward -= weight * (
            abs(phase_target - record[R_MEMORY + M_PHASE_COMMAND]) / math.pi
            + 0.5 * abs(sign - record[R_MEMORY + M_DETUNING_SIGN])
        )
    return reward


@nb.njit(cache=True)
def step_copy(record, action, targets, obs, inverse):
    """Advance one env copy by one control interval; returns the status (STATUS_OK on success).

    ``record`` is the copy's record (data_contract.RECORD_FIELDS: state, params, memory, noise,
    outputs, scratch), updated in place, and ``obs`` (float32) is written.  The interval is
    scored against ``targets[k]`` and the observation shows ``targets[k + 1]`` (the target of
    the coming interval), ``k`` being the steps since reset (both capped at the last entry).
    The noise field holds the measurement noise of the velocity and the amplitude
    (normalised units).  On failure nothing but the output ``status`` changes.  At the
    envelope (v1) the integration stops at the contact instant: the interval ends there, its
    measurements cover the time up to it and the state is the state at contact.

    The options of :mod:`vibrobot_env.envs.options` (parameter slots ``history_length``,
    ``privileged``, ``velocity_actions``): ``inverse`` is the nominal inverse table the
    velocity action and the privileged feedforward read (unread when both are off).
    """
    state = record[R_STATE:R_PARAMS]  # the only field passed on as an array (to the core)
    by_velocity = velocity_actions(record)
    a0 = action[ACTION_PHASE]
    a1 = 0.0 if by_velocity else action[ACTION_DIRECTION]  # a velocity action has one component
    if not (math.isfinite(a0) and math.isfinite(a1)):
        record[R_OUTPUTS + O_STATUS] = STATUS_BAD_ACTION
        return STATUS_BAD_ACTION
    last = targets.shape[0] - 1
    k = min(int(record[R_MEMORY + M_STEPS]), last)
    target = targets[k]
    next_target = targets[min(k + 1, last)]
    eps, alpha, beta = record[R_PARAMS + P_EPS], record[R_PARAMS + P_ALPHA], record[R_PARAMS + P_BETA]
    v_scale = record[R_PARAMS + P_VELOCITY_SCALE]
    if by_velocity:
        a0 = min(max(a0, -1.0), 1.0)
        phase_target, sign = inverse_command(inverse, a0 * v_scale)
    else:
        phase_target, sign = command_from_action(a0, a1)
    nu = SQRT2 + sign * eps * record[R_PARAMS + P_DELTA]
    duration = record[R_PARAMS + P_PERIODS_PER_STEP] * TWO_PI / nu
    speeds, durations = plan_pieces(
        record, state, phase_target, nu, alpha, record[R_PARAMS + P_PHASE_SLEW], duration
    )
    out = record[R_SCRATCH + 6 : R_SCRATCH + 6 + OUT_SIZE]
    out[:] = 0.0
    advance_in_place(
        state,
        speeds,
        durations,
        eps,
        alpha,
        beta,
        switch_budget(duration),
        record[R_PARAMS + P_DEFLECTION_MIN],
        record[R_PARAMS + P_DEFLECTION_MAX],
        out,
    )
    status = int(out[OUT_STATUS])
    record[R_OUTPUTS + O_STATUS] = status
    if status != STATUS_OK:
        return status
    event = int(out[OUT_ENVELOPE_EVENT])
    if event != TERMINAL_NONE:
        duration = out[OUT_EVENT_TIME]
    v = out[OUT_MEAN_VELOCITY]
    amp = out[OUT_AMPLITUDE]
    stuck = 0.5 * (out[OUT_STUCK1] + out[OUT_STUCK2])
    reward = interval_reward(record, v, target, event, phase_target, sign)
    phase = phase_shift_of(state)
    shift_history(record, obs, min(max(a0, -1.0), 1.0), sign)
    write_obs(
        obs,
        v / v_scale + record[R_NOISE + NOISE_VELOCITY],
        next_target / v_scale,
        amp / record[R_PARAMS + P_AMPLITUDE_SCALE] + record[R_NOISE + NOISE_AMPLITUDE],
        phase,
        sign,
        record[R_MEMORY + M_MEAN_VELOCITY] / v_scale,
        stuck,
    )
    update_error_integral(record, obs)
    write_target_age(record, obs, next_target != target)
    write_privileged(record, obs, state, next_target, inverse)
    record[R_MEMORY + M_PHASE_COMMAND] = phase_target
    record[R_MEMORY + M_DETUNING_SIGN] = sign
    record[R_MEMORY + M_MEAN_VELOCITY] = v
    record[R_MEMORY + M_TIME] += duration
    record[R_MEMORY + M_STEPS] += 1.0
    record[R_OUTPUTS + O_MEAN_VELOCITY] = v
    record[R_OUTPUTS + O_AMPLITUDE] = amp
    record[R_OUTPUTS + O_STUCK_FRACTION] = stuck
    record[R_OUTPUTS + O_N_SWITCHES] = out[OUT_N_SWITCHES]
    record[R_OUTPUTS + O_DURATION] = duration
    record[R_OUTPUTS + O_PHASE_SHIFT] = phase
    record[R_OUTPUTS + O_DETUNING_SIGN] = sign
    record[R_OUTPUTS + O_X] = 0.5 * (state[X1] + state[X2])
    record[R_OUTPUTS + O_DEFLECTION] = state[X2] - state[X1]
    record[R_OUTPUTS + O_REWARD] = reward
    record[R_OUTPUTS + O_PHASE_COMMAND] = phase_target
    record[R_OUTPUTS + O_TARGET] = target
    record[R_OUTPUTS + O_TIME] = record[R_MEMORY + M_TIME]
    record[R_OUTPUTS + O_TERMINAL_EVENT] = event
    record[R_OUTPUTS + O_STEPS] = record[R_MEMORY + M_STEPS]
    return STATUS_OK


@nb.njit(cache=True)
def reset_copy(record, obs, first_target, at_rest, inverse):
    """Start an episode in one env copy whose parameter field is set: memory, observation and
    outputs as after zero steps, at the detuning sign +1 and the rotor speed ``nu`` of eq. (11).

    With ``at_rest`` the state becomes rest at the origin with both rotor angles 0, its contact
    modes decided by the Coulomb law (7) (as :func:`vibrobot_env.dynamics.make_state` builds
    it); otherwise the state field is taken as it is.  The observation shows
    ``first_target``, the target of the first interval; the options' history holds the
    reset observation and the reset command, their privileged part the reset state.
    """
    state = record[R_STATE:R_PARAMS]
    params = record[R_PARAMS:R_MEMORY]
    memory = record[R_MEMORY:R_NOISE]
    outputs = record[R_OUTPUTS:R_SCRATCH]
    eps, alpha, beta = params[P_EPS], params[P_ALPHA], params[P_BETA]
    nu = SQRT2 + eps * params[P_DELTA]
    if at_rest:
        state[:] = 0.0
        resolve_start(state, nu, nu, eps, alpha, beta)
    phase = phase_shift_of(state)
    memory[:] = 0.0
    memory[M_PHASE_COMMAND] = phase
    memory[M_DETUNING_SIGN] = 1.0
    amp = amplitude(state, nu)
    write_obs(
        obs,
        0.0,
        first_target / params[P_VELOCITY_SCALE],
        amp / params[P_AMPLITUDE_SCALE],
        phase,
        1.0,
        0.0,
        0.0,
    )
    if params[P_ERROR_INTEGRAL_LIMIT] > 0.0:
        obs[OBS_ERROR_INTEGRAL] = 0.0  # the memory's integral is zero
    if velocity_actions(record):
        fill_history(record, obs, 0.0, 0.0)
    else:
        fill_history(record, obs, 2.0 * phase / math.pi - 1.0, 1.0)
    write_target_age(record, obs, True)
    write_privileged(record, obs, state, first_target, inverse)
    outputs[:] = 0.0
    outputs[O_AMPLITUDE] = amp
    outputs[O_PHASE_SHIFT] = phase
    outputs[O_DETUNING_SIGN] = 1.0
    outputs[O_X] = 0.5 * (state[X1] + state[X2])
    outputs[O_DEFLECTION] = state[X2] - state[X1]
    outputs[O_PHASE_COMMAND] = phase
    outputs[O_TARGET] = first_target


@nb.njit(cache=True, nogil=True)
def step_copies(records, actions, targets, obs, active, start, stop, inverse):
    """:func:`step_copy` for the copies ``start <= i < stop`` with ``active[i]``, serially
    (``inverse``: the engine's nominal inverse table, as :func:`step_copy` takes it).

    Statuses are in the records' output ``status`` (inactive copies: STATUS_OK, nothing else
    changes).  The GIL is released, so threads stepping disjoint ranges run in parallel; no
    threading layer (OpenMP, TBB) is involved, so no process-wide thread setting changes.
    """
    for i in range(start, stop):
        if not active[i]:
            records[i, R_OUTPUTS + O_STATUS] = STATUS_OK
            continue
        step_copy(records[i], actions[i], targets[i], obs[i], inverse)


__all__ = [
    "LIFT_OFF_HEADROOM",
    "STATUS_BAD_ACTION",
    "command_from_action",
    "interval_reward",
    "phase_shift_of",
    "plan_pieces",
    "plan_slew",
    "plan_slews",
    "reset_copy",
    "slew_rates",
    "slew_to_phase",
    "step_copies",
    "step_copy",
    "update_error_integral",
    "write_obs",
]
