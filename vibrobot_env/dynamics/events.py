"""Event location: the first switching instant of a closed-form segment, found safely.

Each possible switch is a function ``g(tau) >= 0`` whose first zero is the switch (a sliding
body's velocity ``mode_i v_i``; a stuck body's friction margins ``eps n_i -/+ f_i``).  The
closed form gives rigorous bounds ``G >= |g''|`` (:func:`~vibrobot_env.dynamics.segments.segment_bounds`),
so ``g(tau + s) >= g + g' s - G s^2 / 2`` and :func:`safe_step` (the smallest positive root of
that parabola) never passes a zero; near a simple root it equals Newton's step to second
order, and :func:`crossing` finishes with one Newton step once ``g < G_TOL`` and decreasing.
A body that has just left rest has ``g = g' = 0``: its first step uses the third-order bound of
:func:`departure_step`.  The Coulomb decisions at an instant (eq. 7) are
:func:`resolve_start` (start of a piece) and :func:`apply_switches` (at an event); the two
bodies' decisions are decoupled at an instant, so simultaneous switches (within
``SIMULTANEOUS``) are resolved body by body.

The spring envelope (:mod:`~vibrobot_env.dynamics.envelope`) is searched separately, after the
segment's switch, by :func:`envelope_crossing` within the segment's extent (so the switch search,
and with it every result that does not hit the envelope, is bit-identical with or without it).

Compiled helpers of the integrator (public within the package, not part of the user API).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from vibrobot_env.dynamics.segments import (
    contact_force,
    deflection_bound,
    eval_body,
    trig_values,
)
from vibrobot_env.dynamics.state_layout import (
    ENVELOPE_COLLISION,
    ENVELOPE_NONE,
    ENVELOPE_OVER_STRETCH,
    MODE1,
    PHI1,
    STATUS_DEGENERATE,
    STATUS_OK,
    V1,
    X1,
    X2,
)

#: |g| below which a decreasing switching function is taken as crossing (then Newton-corrected).
G_TOL = 1e-11
#: Largest final Newton correction accepted for an event [time units].
NEWTON_MAX = 1e-7
#: Events closer than this are treated as simultaneous [time units].
SIMULTANEOUS = 1e-9
#: Tolerance for consistency checks of a departing body's acceleration.
CONSISTENT = 1e-12
#: A body that left rest cannot switch again within this time [time units] (rounding guard).
DEPART_GAP = 1e-12
#: Smallest forward step when no event is accepted (only binds at degenerate grazing contact).
MIN_STEP = 1e-14
#: Largest number of root-finding iterations in one segment before it is declared degenerate.
MAX_ITER = 200_000


@nb.njit(cache=True)
def crossing(g, g1, tau, departing):
    """Newton distance to the zero of a decreasing switching function that is within G_TOL of
    it (not before the segment start); ``inf`` if g is not at a crossing.

    For a body that left rest at the segment start, a zero within ``DEPART_GAP`` of the start
    is rounding noise of the closed form (|v| ~ 1e-16) and is not taken: this guarantees that
    time advances.  A real immediate reversal is then found, a little later, as a clear sign
    change of the velocity."""
    if g > G_TOL or g1 >= 0.0:
        return np.inf
    dlt = g / (-g1)
    if dlt > NEWTON_MAX:
        return np.inf
    if departing:
        return np.inf if tau + dlt < DEPART_GAP else dlt
    return max(dlt, -tau)


@nb.njit(cache=True)
def safe_step(g, g1, bound):
    """Largest s with ``g + g1 s - bound s^2/2 >= 0`` on [0, s] (bound >= |g''|), for g >= 0."""
    if g < 0.0:
        g = 0.0
    if bound <= 0.0:
        if g1 < 0.0:
            return g / (-g1)
        return np.inf
    disc = math.sqrt(g1 * g1 + 2.0 * bound * g)
    if g1 <= 0.0:
        den = disc - g1
        if den <= 0.0:
            return 0.0
        return 2.0 * g / den
    return (g1 + disc) / bound


@nb.njit(cache=True)
def departure_step(g1, g2, bound3):
    """Safe first step for a body leaving v = 0: ``g(s) >= g1 s + g2 s^2/2 - bound3 s^3/6``."""
    if g1 < 0.0:
        g1 = 0.0
    if bound3 <= 0.0:
        return np.inf
    h = 0.5 * g2
    disc = h * h + 2.0 * bound3 * g1 / 3.0
    return (h + math.sqrt(disc)) / (bound3 / 3.0)


@nb.njit(cache=True)
def resolve_start(state, nu1, nu2, eps, alpha, beta):
    """Make the modes consistent with the Coulomb law (7) at the start of a piece.

    A stuck body whose ``|f|`` exceeds the (possibly new) friction limit starts to slide; a
    body marked as departing from rest whose acceleration points the other way is re-decided.
    Returns the number of mode changes.
    """
    changes = 0
    for b in range(2):
        mi = MODE1 + b
        if state[V1 + b] != 0.0:
            continue
        nu = nu1 if b == 0 else nu2
        phi = state[PHI1 + b]
        f, lim = contact_force(b, state[X1], state[X2], eps, alpha, beta, nu, math.cos(phi), math.sin(phi))
        mode = state[mi]
        if mode == 0.0:
            if abs(f) > lim + CONSISTENT:
                state[mi] = 1.0 if f > 0.0 else -1.0
                changes += 1
        else:
            # departing: acceleration mode*(f - mode*lim) must not point backwards
            if mode * f - lim < -CONSISTENT:
                if abs(f) <= lim:
                    state[mi] = 0.0
                else:
                    state[mi] = 1.0 if f > 0.0 else -1.0
                changes += 1
    return changes


@nb.njit(cache=True)
def sliding_watch(mb, v, a, j, departing, tau, jerk_bound, snap_bound):
    """A sliding body's watch ``g = mode v`` at ``tau``: ``(candidate, step)``, the distance to
    its zero if it is at one (:func:`crossing`; ``inf`` otherwise) and the safe step.  A body
    that left rest at the segment start has ``g(0) = 0``: its first step skips that trivial
    root (:func:`departure_step`)."""
    if departing and tau == 0.0:
        return np.inf, departure_step(mb * a, mb * j, snap_bound)
    g = mb * v
    g1 = mb * a
    return crossing(g, g1, tau, departing), safe_step(g, g1, jerk_bound)


@nb.njit(cache=True)
def search_end(tau, step, cand0, cand1, remaining, at_rest_for_a_period):
    """The end of one event-search iteration: ``(done, result, tau)``.  ``result`` is
    :func:`next_event`'s return when ``done`` (a switch at hand, or the segment lasting to
    ``remaining``); otherwise ``tau`` has moved on by ``step`` (at least ``MIN_STEP``)."""
    d_best = min(cand0, cand1)
    if d_best < np.inf:
        t_event = tau + d_best
        if t_event > remaining:
            # the switch falls (numerically) after the piece ends: end the piece
            return True, (STATUS_OK, remaining, -1.0, False, False), tau
        return (
            True,
            (STATUS_OK, tau, t_event, cand0 <= d_best + SIMULTANEOUS, cand1 <= d_best + SIMULTANEOUS),
            tau,
        )
    if step >= remaining - tau or at_rest_for_a_period:
        return True, (STATUS_OK, remaining, -1.0, False, False), tau
    if step < MIN_STEP:
        step = MIN_STEP
    return False, (STATUS_OK, tau, -1.0, False, False), tau + step


@nb.njit(cache=True)
def next_event(
    cbs,
    wt,
    bounds,
    same,
    m0,
    m1,
    dep0,
    dep1,
    cphi0,
    sphi0,
    cphi1,
    sphi1,
    remaining,
    t_periodic,
    eps,
    alpha,
    beta,
):
    """First switch of the segment within ``remaining``: ``(status, tau, t_event, ev0, ev1)``
    (documented numerical kernel: the event search of the module docstring).

    Safeguarded steps from ``tau = 0`` until a switch is at hand.  ``t_event`` is its time
    (``-1`` if the segment lasts to ``remaining``, then ``tau == remaining``) and ``ev0``/``ev1``
    say which bodies switch (both within ``SIMULTANEOUS``).  ``cbs``, ``wt`` are the segment's
    closed form and ``bounds`` its derivative bounds
    (:func:`~vibrobot_env.dynamics.segments.build_segment`, ``segment_bounds``), ``m0, m1`` the
    modes, ``dep0, dep1`` whether a body is leaving rest, ``cphi*, sphi*`` cos/sin of the rotor
    angles at the segment start.  A sliding body watches ``g = mode v`` (velocity zero); a
    stuck body watches ``eps n -/+ f`` (the friction limit of eq. 7 reached).  With both bodies
    stuck the margins are periodic, so none reached within ``t_periodic`` (a rotor period)
    means none.  Everything in the loop is a scalar or a tuple (no array, so no reference
    counting and no stores: with arrays, the reference counts cost about 15 % of the env's
    step); a sliding body's watch (:func:`sliding_watch`) and the iteration's end
    (:func:`search_end`) are shared with :func:`next_event_sliding`.
    """
    m = (m0, m1)
    departing = (dep0, dep1)
    c_phi = (cphi0, cphi1)
    s_phi = (sphi0, sphi1)
    both_stuck = m0 == 0.0 and m1 == 0.0
    acc_bound = (bounds[0][0], bounds[1][0])
    jerk_bound = (bounds[0][1], bounds[1][1])
    snap_bound = (bounds[0][2], bounds[1][2])
    tau = 0.0
    it = 0
    max_iter = MAX_ITER + int(100.0 * remaining)
    while True:
        it += 1
        if it > max_iter:
            return STATUS_DEGENERATE, tau, -1.0, False, False
        trig = trig_values(wt, tau, same)
        step = remaining - tau
        cand0 = np.inf
        cand1 = np.inf
        for b in range(2):
            x, v, a, j = eval_body(cbs[b], tau, wt, trig)
            mb = m[b]
            if mb != 0.0:
                dlt, sb = sliding_watch(mb, v, a, j, departing[b], tau, jerk_bound[b], snap_bound[b])
                if b == 0:
                    cand0 = min(cand0, dlt)
                else:
                    cand1 = min(cand1, dlt)
            else:
                o = 1 - b
                if b == 0:
                    nu = wt[0]
                    ct = trig[0]
                    st = trig[1]
                else:
                    nu = wt[1]
                    ct = trig[2]
                    st = trig[3]
                cphi = c_phi[b] * ct - s_phi[b] * st
                sphi = s_phi[b] * ct + c_phi[b] * st
                xo, vo, _, _ = eval_body(cbs[o], tau, wt, trig)
                if b == 0:
                    f, lim = contact_force(0, x, xo, eps, alpha, beta, nu, cphi, sphi)
                else:
                    f, lim = contact_force(1, xo, x, eps, alpha, beta, nu, cphi, sphi)
                nu3 = nu * nu * nu
                df = -eps * beta * nu3 * sphi + vo
                dlim = -eps * alpha * nu3 * cphi
                gb = eps * nu3 * nu * (alpha + beta) + acc_bound[o]
                sb = np.inf
                for sg in (1.0, -1.0):
                    g = lim - sg * f
                    g1 = dlim - sg * df
                    dlt = crossing(g, g1, tau, False)
                    if b == 0:
                        cand0 = min(cand0, dlt)
                    else:
                        cand1 = min(cand1, dlt)
                    sb = min(sb, safe_step(g, g1, gb))
            step = min(step, sb)
        done, result, tau = search_end(tau, step, cand0, cand1, remaining, both_stuck and tau >= t_periodic)
        if done:
            return result


@nb.njit(cache=True)
def next_event_sliding(cbs, wt, bounds, same, m0, m1, dep0, dep1, remaining):
    """:func:`next_event` for a segment in which both bodies slide (the common case), with
    the same arithmetic step for step (so the same results bit for bit) and no stuck-body
    branch in the loop."""
    c0, c1 = cbs
    jerk0, snap0 = bounds[0][1], bounds[0][2]
    jerk1, snap1 = bounds[1][1], bounds[1][2]
    tau = 0.0
    it = 0
    max_iter = MAX_ITER + int(100.0 * remaining)
    while True:
        it += 1
        if it > max_iter:
            return STATUS_DEGENERATE, tau, -1.0, False, False
        trig = trig_values(wt, tau, same)
        step = remaining - tau
        cand0 = np.inf
        cand1 = np.inf
        _, v, a, j = eval_body(c0, tau, wt, trig)
        dlt, sb = sliding_watch(m0, v, a, j, dep0, tau, jerk0, snap0)
        cand0 = min(cand0, dlt)
        step = min(step, sb)
        _, v, a, j = eval_body(c1, tau, wt, trig)
        dlt, sb = sliding_watch(m1, v, a, j, dep1, tau, jerk1, snap1)
        cand1 = min(cand1, dlt)
        step = min(step, sb)
        done, result, tau = search_end(tau, step, cand0, cand1, remaining, False)
        if done:
            return result


@nb.njit(cache=True)
def deflection_clear(cbs, t_end, d_min, d_max, exact):
    """True if the deflection ``d = x2 - x1`` of the segment provably stays inside
    ``(d_min, d_max)`` on ``[0, t_end]``: its constant part plus or minus a bound on the rest
    (harmonic amplitudes, ``|C| + |S|`` or with ``exact`` the sharper ``hypot(C, S)``; the
    bodies' quadratic parts are equal when both slide and absent otherwise) clears both limits
    with a margin for rounding."""
    c0, c1 = cbs
    reach = abs(c1[1] - c0[1]) * t_end + abs(c1[2] - c0[2]) * t_end * t_end
    for k in range(3):
        dc = c1[3 + k] - c0[3 + k]
        ds = c1[6 + k] - c0[6 + k]
        reach += math.hypot(dc, ds) if exact else abs(dc) + abs(ds)
    d0 = c1[0] - c0[0]
    margin = 1e-9 + 1e-14 * (abs(c0[0]) + abs(c1[0]))
    return d0 - reach - margin > d_min and d0 + reach + margin < d_max


@nb.njit(cache=True)
def envelope_crossing(cbs, wt, same, t_end, d_min, d_max):
    """First ``tau`` in ``[0, t_end]`` at which the deflection ``d = x2 - x1`` reaches ``d_min``
    or ``d_max``: ``(tau, ENVELOPE_COLLISION | ENVELOPE_OVER_STRETCH)``, or ``(-1, ENVELOPE_NONE)``
    if it stays inside, or ``(-2, ENVELOPE_NONE)`` if the search degenerates.

    The same safeguarded search as for a switch: ``g = d - d_min`` and ``g = d_max - d`` with the
    rigorous bound ``>= |d''|`` of :func:`~vibrobot_env.dynamics.segments.deflection_bound` give
    safe steps that cannot pass a zero, and :func:`crossing` finishes with a Newton step.  A
    segment that :func:`deflection_clear` proves inside is skipped (the common case).
    """
    if deflection_clear(cbs, t_end, d_min, d_max, False):
        return -1.0, ENVELOPE_NONE
    if deflection_clear(cbs, t_end, d_min, d_max, True):
        return -1.0, ENVELOPE_NONE
    d_bound = deflection_bound(cbs, wt)
    ca, cb = cbs
    tau = 0.0
    max_iter = MAX_ITER + int(100.0 * t_end)
    for _ in range(max_iter):
        trig = trig_values(wt, tau, same)
        xa, va, _, _ = eval_body(ca, tau, wt, trig)
        xb, vb, _, _ = eval_body(cb, tau, wt, trig)
        g_low = xb - xa - d_min
        g_high = d_max - (xb - xa)
        rate = vb - va
        c_low = crossing(g_low, rate, tau, False)
        c_high = crossing(g_high, -rate, tau, False)
        if c_low < np.inf or c_high < np.inf:
            if tau + min(c_low, c_high) > t_end:
                return -1.0, ENVELOPE_NONE
            if c_low <= c_high:
                return tau + c_low, ENVELOPE_COLLISION
            return tau + c_high, ENVELOPE_OVER_STRETCH
        step = min(safe_step(g_low, rate, d_bound), safe_step(g_high, -rate, d_bound))
        if step >= t_end - tau:
            return -1.0, ENVELOPE_NONE
        tau += max(step, MIN_STEP)
    return -2.0, ENVELOPE_NONE
