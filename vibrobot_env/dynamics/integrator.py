"""The compiled integrator: consecutive constant-speed pieces, segment by segment.

:func:`integrate` walks each piece through closed-form segments
(:mod:`~vibrobot_env.dynamics.segments`): it finds the segment's first switch
(:func:`~vibrobot_env.dynamics.events.next_event`), writes the samples that fall inside the
segment, moves the state to the segment end and applies the switch (eq. 7).
:func:`advance_in_place` is the entry used by the environment and by
:func:`~vibrobot_env.dynamics.advance`; :func:`advance_many` runs it in parallel.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vibrobot_env.dynamics.events import envelope_crossing, next_event, next_event_sliding, resolve_start
from vibrobot_env.dynamics.segments import (
    amplitude,
    build_segment,
    contact_force,
    position_velocity,
    segment_bounds,
    trig_values,
)
from vibrobot_env.dynamics.state_layout import (
    ENVELOPE_COLLISION,
    ENVELOPE_NONE,
    ENVELOPE_OVER_STRETCH,
    MODE1,
    MODE2,
    OUT_AMPLITUDE,
    OUT_ENVELOPE_EVENT,
    OUT_EVENT_TIME,
    OUT_MEAN_VELOCITY,
    OUT_N_SWITCHES,
    OUT_STATUS,
    OUT_STUCK1,
    OUT_STUCK2,
    PHI1,
    PHI2,
    STATUS_DEGENERATE,
    STATUS_OK,
    STATUS_TOO_MANY_SWITCHES,
    V1,
    V2,
    X1,
    X2,
)


@nb.njit(cache=True)
def log_switch(events, n_logged, time, body, mode):
    """Write ``events[n_logged] = (time, body, mode)`` and return the log: ``events`` itself,
    or, when it is full, a copy twice as long (at least 16 rows) holding its rows and the new one.
    Doubling makes the cost of growing the log proportional to its final length."""
    if n_logged >= events.shape[0]:
        grown = np.empty((max(2 * events.shape[0], 16), 3))
        grown[:n_logged] = events[:n_logged]
        events = grown
    events[n_logged, 0] = time
    events[n_logged, 1] = body
    events[n_logged, 2] = mode
    return events


@nb.njit(cache=True)
def integrate(
    state,
    speeds,
    durations,
    eps,
    alpha,
    beta,
    t_samples,
    samples,
    max_switches,
    events,
    log_switches,
    d_min,
    d_max,
):
    """Advance ``state`` in place through consecutive constant-speed pieces (documented kernel).

    ``samples[i] = (x1, x2, v1, v2, mode1, mode2)`` at ``t_samples[i]`` (time since the call
    start, increasing, within the total duration).  With ``log_switches`` every switch is
    logged as ``events[k] = (time, body, new mode)``; ``events`` (float64, (n, 3), n >= 0) is the
    log's first buffer, replaced by one twice as long whenever it is full
    (:func:`log_switch`), so the log takes memory in proportion to the switches made, not to
    ``max_switches``.  Returns ``(status, dX, stuck1, stuck2, n_switches, envelope_event, t_end,
    n_samples_written, last_piece, events)``: the log's rows ``[:n_switches]`` are the switches
    (all of them with ``log_switches``; otherwise ``events`` is returned as given).

    Spring envelope: unless ``d_min = -inf`` and ``d_max = +inf`` (off), the integration stops
    at the first instant the deflection ``x2 - x1`` reaches ``d_min`` (``ENVELOPE_COLLISION``) or
    ``d_max`` (``ENVELOPE_OVER_STRETCH``), located like a switch; ``state`` is then the state at
    that instant, ``t_end`` its time since the call start, ``last_piece`` the piece it fell in
    and only the samples up to it are written.  A start outside ``(d_min, d_max)`` is an event
    at ``t_end = 0``.  Without an event ``t_end`` is the total duration.

    Per segment: build the closed form, find its first switch (:func:`next_event`) and, with
    an envelope, an earlier crossing of it (:func:`envelope_crossing`), write the samples
    inside the segment, move the state to its end, apply the switch(es) by the Coulomb law (7).
    The sample, segment-end and switch steps stay inline on purpose: as separate compiled
    functions they cost about 14 % of the speed even with ``inline="always"`` (measured).
    """
    x_start = 0.5 * (state[X1] + state[X2])
    stuck1 = 0.0  # time each body spent stuck
    stuck2 = 0.0
    n_sw = 0
    i_sample = 0
    n_samples = t_samples.shape[0]
    t_piece = 0.0
    last_piece = durations.shape[0] - 1
    envelope = d_min > -np.inf or d_max < np.inf
    if envelope:
        if state[X2] - state[X1] <= d_min:
            return STATUS_OK, 0.0, 0.0, 0.0, 0, ENVELOPE_COLLISION, 0.0, 0, 0, events
        if state[X2] - state[X1] >= d_max:
            return STATUS_OK, 0.0, 0.0, 0.0, 0, ENVELOPE_OVER_STRETCH, 0.0, 0, 0, events
    for piece in range(durations.shape[0]):
        nu1 = speeds[piece, 0]
        nu2 = speeds[piece, 1]
        duration = durations[piece]
        same = nu1 == nu2
        m_before = (state[MODE1], state[MODE2])
        resolve_start(state, nu1, nu2, eps, alpha, beta)
        for b in range(2):
            if state[MODE1 + b] != m_before[b]:
                if log_switches:
                    events = log_switch(events, n_sw, t_piece, b, state[MODE1 + b])
                n_sw += 1
        t_periodic = 2.0 * math.pi / min(nu1, nu2)
        t_seg = 0.0  # time of the current segment start within the piece
        while True:
            cbs, wt = build_segment(state, nu1, nu2, eps, alpha, beta)
            bounds = segment_bounds(cbs, wt)
            m = (state[MODE1], state[MODE2])
            # a sliding body at v = 0 is leaving rest (the search skips its trivial root)
            dep0 = m[0] != 0.0 and state[V1] == 0.0
            dep1 = m[1] != 0.0 and state[V2] == 0.0
            if m[0] != 0.0 and m[1] != 0.0:
                status, tau, t_event, ev0, ev1 = next_event_sliding(
                    cbs, wt, bounds, same, m[0], m[1], dep0, dep1, duration - t_seg
                )
            else:
                # rotor angles enter the search only through a stuck body's friction margins
                cphi0 = sphi0 = cphi1 = sphi1 = 0.0
                if m[0] == 0.0:
                    cphi0 = math.cos(state[PHI1])
                    sphi0 = math.sin(state[PHI1])
                if m[1] == 0.0:
                    cphi1 = math.cos(state[PHI2])
                    sphi1 = math.sin(state[PHI2])
                status, tau, t_event, ev0, ev1 = next_event(
                    cbs,
                    wt,
                    bounds,
                    same,
                    m[0],
                    m[1],
                    dep0,
                    dep1,
                    cphi0,
                    sphi0,
                    cphi1,
                    sphi1,
                    duration - t_seg,
                    t_periodic,
                    eps,
                    alpha,
                    beta,
                )
            if status != STATUS_OK:
                return (status, 0.0, 0.0, 0.0, n_sw, ENVELOPE_NONE, 0.0, i_sample, piece, events)
            seg_end = t_event if t_event >= 0.0 else tau
            hit = ENVELOPE_NONE
            if envelope and not (m[0] == 0.0 and m[1] == 0.0):
                # the deflection's crossing of the envelope within this segment, if any
                t_hit, hit = envelope_crossing(cbs, wt, same, seg_end, d_min, d_max)
                if t_hit == -2.0:
                    return (STATUS_DEGENERATE, 0.0, 0.0, 0.0, n_sw, hit, 0.0, i_sample, piece, events)
                if hit != ENVELOPE_NONE:
                    seg_end = t_hit
                    t_event = t_hit
            # samples inside this segment
            t_abs0 = t_piece + t_seg
            final = t_event < 0.0 and piece == last_piece  # takes every remaining sample
            while i_sample < n_samples and (final or t_samples[i_sample] <= t_abs0 + seg_end):
                ts = t_samples[i_sample] - t_abs0
                if ts < 0.0:
                    ts = 0.0
                trig = trig_values(wt, ts, same)
                for b in range(2):
                    xb, vb = position_velocity(cbs[b], wt, ts, trig, m[b])
                    samples[i_sample, b] = xb
                    samples[i_sample, 2 + b] = vb
                    samples[i_sample, 4 + b] = m[b]
                i_sample += 1
            # state at the segment end
            trig = trig_values(wt, seg_end, same)
            for b in range(2):
                xb, vb = position_velocity(cbs[b], wt, seg_end, trig, m[b])
                state[X1 + b] = xb
                state[V1 + b] = vb
            if m[0] == 0.0:
                stuck1 += seg_end
            if m[1] == 0.0:
                stuck2 += seg_end
            state[PHI1] += nu1 * seg_end
            state[PHI2] += nu2 * seg_end
            t_seg += seg_end
            if t_event < 0.0:
                break
            if hit != ENVELOPE_NONE:
                state[PHI1] = np.fmod(state[PHI1], 2.0 * math.pi)
                state[PHI2] = np.fmod(state[PHI2], 2.0 * math.pi)
                dx = 0.5 * (state[X1] + state[X2]) - x_start
                return (
                    STATUS_OK,
                    dx,
                    stuck1,
                    stuck2,
                    n_sw,
                    hit,
                    t_piece + t_seg,
                    i_sample,
                    piece,
                    events,
                )
            # the switch(es) at the event instant; bodies are decoupled at an instant
            for b in range(2):
                if (b == 0 and not ev0) or (b == 1 and not ev1):
                    continue
                nu = nu1 if b == 0 else nu2
                phi = state[PHI1 + b]
                f, lim = contact_force(
                    b, state[X1], state[X2], eps, alpha, beta, nu, math.cos(phi), math.sin(phi)
                )
                if m[b] != 0.0:
                    # velocity zero: stick if the friction limit can hold the body (eq. 7)
                    state[V1 + b] = 0.0
                    if abs(f) <= lim:
                        state[MODE1 + b] = 0.0
                    else:
                        state[MODE1 + b] = 1.0 if f > 0.0 else -1.0
                else:
                    # a stuck body at its friction limit departs in the direction of f
                    state[MODE1 + b] = 1.0 if f > 0.0 else -1.0
                if log_switches:
                    events = log_switch(events, n_sw, t_piece + t_seg, b, state[MODE1 + b])
                n_sw += 1
            if n_sw > max_switches:
                return (
                    STATUS_TOO_MANY_SWITCHES,
                    0.0,
                    0.0,
                    0.0,
                    n_sw,
                    ENVELOPE_NONE,
                    0.0,
                    i_sample,
                    piece,
                    events,
                )
        t_piece += duration
        # keep angles bounded (the phase shift phi2 - phi1 is preserved modulo 2 pi)
        state[PHI1] = np.fmod(state[PHI1], 2.0 * math.pi)
        state[PHI2] = np.fmod(state[PHI2], 2.0 * math.pi)
    dx = 0.5 * (state[X1] + state[X2]) - x_start
    return (STATUS_OK, dx, stuck1, stuck2, n_sw, ENVELOPE_NONE, t_piece, i_sample, last_piece, events)


@nb.njit(cache=True)
def advance_in_place(state, speeds, durations, eps, alpha, beta, max_switches, d_min, d_max, out):
    """Advance one state through K constant-speed pieces, in place (the env's compiled entry).

    ``speeds`` (K, 2) are the rotor speeds ``(nu1, nu2)`` of each piece, ``durations`` (K,)
    their lengths, ``max_switches`` the switch budget (:func:`switch_budget`), ``d_min < d_max``
    the spring envelope of the deflection ``x2 - x1`` (``-inf, +inf``: off, bit-identical to no
    envelope).  Writes ``out[OUT_STATUS]`` (``STATUS_*``) and ``out[OUT_N_SWITCHES]``; on
    success also ``out[OUT_MEAN_VELOCITY]`` (``(X(T) - X(0)) / T``), ``out[OUT_AMPLITUDE]`` (the
    half deflection's amplitude at the end, at the mean rotor speed of the last piece run),
    ``out[OUT_STUCK1]``, ``out[OUT_STUCK2]`` (fractions of T each body spent stuck),
    ``out[OUT_ENVELOPE_EVENT]`` (``ENVELOPE_*``) and ``out[OUT_EVENT_TIME]``.  If the envelope
    is hit, the state is the state at contact, T is the time of the event
    (``out[OUT_EVENT_TIME]``) and every output refers to ``[0, T]`` (mean velocity 0 for an
    event at T = 0).  On failure ``state`` is left unchanged.
    """
    # a working copy, so that a failure (a status, or an exception) leaves ``state`` as it was;
    # zero-length views of it stand for the unused samples and switch log (no more buffers)
    work = state.copy()
    status, dx, st1, st2, n_sw, hit, t_end, _, last, _ = integrate(
        work,
        speeds,
        durations,
        eps,
        alpha,
        beta,
        work[:0],
        work[:0].reshape((0, 6)),
        max_switches,
        work[:0].reshape((0, 3)),
        False,
        d_min,
        d_max,
    )
    total = 0.0
    if hit == ENVELOPE_NONE:
        for k in range(durations.shape[0]):
            total += durations[k]
    else:
        total = t_end
    out[OUT_STATUS] = status
    out[OUT_N_SWITCHES] = n_sw
    out[OUT_ENVELOPE_EVENT] = hit
    out[OUT_EVENT_TIME] = t_end if hit != ENVELOPE_NONE else 0.0
    if status != STATUS_OK:
        return
    state[:] = work
    nu_last = 0.5 * (speeds[last, 0] + speeds[last, 1])
    out[OUT_MEAN_VELOCITY] = dx / total if total > 0.0 else 0.0
    out[OUT_AMPLITUDE] = amplitude(state, nu_last)
    out[OUT_STUCK1] = st1 / total if total > 0.0 else 0.0
    out[OUT_STUCK2] = st2 / total if total > 0.0 else 0.0


@nb.njit(cache=True, parallel=True)
def advance_many(states, speeds, durations, eps, alpha, beta, max_switches, d_min, d_max, out):
    """:func:`advance_in_place` for N systems (rows of every argument) in parallel."""
    for i in nb.prange(states.shape[0]):
        advance_in_place(
            states[i],
            speeds[i],
            durations[i],
            eps[i],
            alpha[i],
            beta[i],
            max_switches[i],
            d_min[i],
            d_max[i],
            out[i],
        )
