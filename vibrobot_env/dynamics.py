"""Exact stick-slip dynamics of the two-body vibration-driven robot, eqs. (6)-(8).

The model
---------
Two equal bodies on a rough plane, joined by a linear spring, each carrying an unbalance
rotor at angle ``phi_i`` turning at speed ``nu_i`` (dimensionless, eq. 5)::

    x1'' + x1 - x2 = eps beta nu1^2 cos(phi1) + r1                               (6)
    x2'' + x2 - x1 = eps beta nu2^2 cos(phi2) + r2
    f1 = eps beta nu1^2 cos(phi1) - x1 + x2,   f2 = eps beta nu2^2 cos(phi2) + x1 - x2    (8)
    n_i = 1 - alpha nu_i^2 sin(phi_i)                         (normal force, > 0 by eq. 9)

with the full Coulomb law (7): a sliding body (``v_i != 0``) feels ``r_i = -eps n_i sgn v_i``;
a body at rest stays at rest (``r_i = -f_i``) while ``|f_i| <= eps n_i``, and otherwise starts
to slide in the direction of ``f_i``.  Nothing is smoothed: there is no tanh/sgn
regularisation and no velocity dead band, stuck bodies have exactly zero velocity.

State layout
------------
A state is a float64 array of length :data:`STATE_SIZE` = 8::

    index  0    1    2    3    4     5     6      7
           x1   x2   v1   v2   phi1  phi2  mode1  mode2

``mode_i`` is the contact mode of body i: ``+1`` / ``-1`` sliding forwards / backwards,
``0`` stuck.  A sliding body may have ``v_i == 0`` exactly only at the instant it starts to
move (it then departs in the direction ``mode_i``).  The rotor angles are part of the state
and are integrated from the rotor speeds, so a caller can change the speeds (and with them
the phase shift ``phi2 - phi1`` or the detuning sign) between calls without any jump in the
rotor angles.  The forcing amplitude ``eps beta nu^2`` follows the speed.

Method: closed-form segments
----------------------------
Between two switches the contact modes are fixed and (6) is linear with harmonic forcing,
so every segment has a closed form.  With ``tau`` the time since the segment start,

* both sliding: ``X = (x1+x2)/2`` is a quadratic plus harmonics at ``nu1, nu2``, and the
  half-deflection ``y = (x2-x1)/2`` obeys ``y'' + 2 y = (F2 - F1)/2``: a harmonic oscillator of
  frequency sqrt(2) driven at ``nu1, nu2``;
* body j stuck, the other sliding: the free body is an oscillator of frequency 1 about the
  stuck one;
* both stuck: nothing moves.

Each coordinate is stored as ``p0 + p1 tau + p2 tau^2 + sum_k C_k cos(w_k tau) + S_k sin(w_k tau)``
with ``w = (nu1, nu2, natural frequency)``; evaluating positions, velocities and
accelerations costs at most three ``sin/cos`` pairs.  Exact resonance (a rotor speed equal
to 1 or sqrt(2)) is rejected by :class:`~vibrobot_env.params.VibroParams`.

Event location (switching instants)
-----------------------------------
Three kinds of switch are watched, each as a function ``g(tau) >= 0`` whose first zero is
the switch:

* a sliding body's velocity reaching zero: ``g = mode_i * v_i``;
* a stuck body starting to slide: ``g = eps n_i - f_i`` or ``g = eps n_i + f_i``
  (``|f_i|`` reaching the friction limit), both watched;
* slip turning into stick is decided *at* the velocity zero by the Coulomb law.

The root finder is safeguarded and cannot skip a root: the segment's closed form gives a
rigorous bound ``G2 >= |g''|`` (the sum of the harmonic amplitudes times frequency
squared/cubed), so ``g(tau + s) >= g + g' s - G2 s^2 / 2`` and the step to the smallest positive
root of that parabola never passes a zero of ``g``.  Near a simple root this step equals
Newton's step to second order, so the iteration converges quadratically from the safe side;
when ``g`` falls below ``1e-11`` with ``g' < 0`` a final Newton step lands on the root.  Switch
instants are located to about ``1e-14`` in time (see ``tests/``).  A body that has just
unstuck starts with ``g = g' = 0`` and ``g'' > 0``; its first step uses the third-order bound
``g(s) >= g' s + g'' s^2/2 - G3 s^3/6``; a zero of its velocity within ``1e-12`` of its start
is rounding noise of the closed form (``|v| ~ 1e-16``) and is not taken, so time always
advances (this matters at degenerate starts such as ``n_i = f_i = 0`` exactly).

Simultaneous switches of both bodies
------------------------------------
At an instant the contact decision of body i depends only on ``f_i`` and ``n_i``, which are
functions of the positions and rotor angles, not of the other body's acceleration.  The two
friction laws are therefore decoupled at any instant, and switches that fall at the same
time (within ``1e-9``) are resolved independently, body by body, before the next segment
is built.

Accumulation of switches
------------------------
A call may perform at most ``10_000 + 1_000 * duration`` switches (steady motion at the
prototype makes about one per time unit).  Exceeding the bound raises
:class:`SwitchAccumulationError` rather than hanging; the state is not modified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from vibrobot_env.params import SQRT2, VibroParams, check_detuning_sign, check_phase_shift

__all__ = [
    "STATE_SIZE",
    "BatchStepResult",
    "StepResult",
    "SwitchAccumulationError",
    "Trajectory",
    "advance",
    "advance_batch",
    "amplitude_of",
    "make_state",
    "rest_state",
    "simulate",
]

STATE_SIZE = 8
X1, X2, V1, V2, PHI1, PHI2, MODE1, MODE2 = range(STATE_SIZE)

#: |g| below which a decreasing switching function is taken as crossing (then Newton-corrected).
_G_TOL = 1e-11
#: Largest final Newton correction accepted for an event [time units].
_NEWTON_MAX = 1e-7
#: Events closer than this are treated as simultaneous [time units].
_SIMULTANEOUS = 1e-9
#: Tolerance for consistency checks of a departing body's acceleration.
_CONSISTENT = 1e-12
#: A body that left rest cannot switch again within this time [time units] (rounding guard).
_DEPART_GAP = 1e-12
#: Smallest forward step when no event is accepted (only binds at degenerate grazing contact).
_MIN_STEP = 1e-14
#: Largest number of root-finding iterations in one segment before it is declared degenerate.
_MAX_ITER = 200_000

STATUS_OK = 0
STATUS_TOO_MANY_SWITCHES = 1
STATUS_DEGENERATE = 2


class SwitchAccumulationError(RuntimeError):
    """Raised when switches accumulate (Zeno-like) beyond the per-call bound."""


# =============================================================================== numba kernel
@nb.njit(cache=True)
def _forcing(eps, alpha, beta, nu, phi, s):
    """Force on a sliding body, spring excluded, as ``c + P cos(nu tau) + Q sin(nu tau)``.

    ``eps beta nu^2 cos(phi + nu tau) - s eps (1 - alpha nu^2 sin(phi + nu tau))`` (eqs. 6-8).
    """
    amp_a = eps * beta * nu * nu
    amp_b = s * eps * alpha * nu * nu
    cp = math.cos(phi)
    sp = math.sin(phi)
    return -s * eps, amp_a * cp + amp_b * sp, amp_b * cp - amp_a * sp


@nb.njit(cache=True)
def _build_segment(state, nu1, nu2, eps, alpha, beta, coef, w):
    """Fill ``coef`` (2 bodies x [p0, p1, p2, C0, C1, C2, S0, S1, S2, x(0), v(0)]) and ``w``."""
    x1 = state[X1]
    x2 = state[X2]
    v1 = state[V1]
    v2 = state[V2]
    m1 = state[MODE1]
    m2 = state[MODE2]
    coef[:, :] = 0.0
    w[0] = nu1
    w[1] = nu2
    if m1 != 0.0 and m2 != 0.0:
        w[2] = SQRT2
        c1, p1, q1 = _forcing(eps, alpha, beta, nu1, state[PHI1], m1)
        c2, p2, q2 = _forcing(eps, alpha, beta, nu2, state[PHI2], m2)
        # centre X = (x1 + x2)/2:  X'' = (F1 + F2)/2
        cx0 = -0.5 * p1 / (nu1 * nu1)
        sx0 = -0.5 * q1 / (nu1 * nu1)
        cx1 = -0.5 * p2 / (nu2 * nu2)
        sx1 = -0.5 * q2 / (nu2 * nu2)
        xc = 0.5 * (x1 + x2)
        vc = 0.5 * (v1 + v2)
        px0 = xc - cx0 - cx1
        px1 = vc - sx0 * nu1 - sx1 * nu2
        px2 = 0.25 * (c1 + c2)
        # half deflection y = (x2 - x1)/2:  y'' + 2 y = (F2 - F1)/2
        d1 = 2.0 - nu1 * nu1
        d2 = 2.0 - nu2 * nu2
        yc = 0.25 * (c2 - c1)
        cy0 = -0.5 * p1 / d1
        sy0 = -0.5 * q1 / d1
        cy1 = 0.5 * p2 / d2
        sy1 = 0.5 * q2 / d2
        y0 = 0.5 * (x2 - x1)
        vy0 = 0.5 * (v2 - v1)
        cy2 = y0 - yc - cy0 - cy1
        sy2 = (vy0 - sy0 * nu1 - sy1 * nu2) / SQRT2
        # x1 = X - y, x2 = X + y
        for b in range(2):
            sg = -1.0 if b == 0 else 1.0
            coef[b, 0] = px0 + sg * yc
            coef[b, 1] = px1
            coef[b, 2] = px2
            coef[b, 3] = cx0 + sg * cy0
            coef[b, 4] = cx1 + sg * cy1
            coef[b, 5] = sg * cy2
            coef[b, 6] = sx0 + sg * sy0
            coef[b, 7] = sx1 + sg * sy1
            coef[b, 8] = sg * sy2
    elif m1 == 0.0 and m2 == 0.0:
        w[2] = 1.0
        coef[0, 0] = x1
        coef[1, 0] = x2
    else:
        # one body stuck at x_s, the other (index b) obeys x'' + x = x_s + F_b
        w[2] = 1.0
        if m1 == 0.0:
            b, s_idx, xs, xb, vb, nu, phi, mb = 1, 0, x1, x2, v2, nu2, state[PHI2], m2
        else:
            b, s_idx, xs, xb, vb, nu, phi, mb = 0, 1, x2, x1, v1, nu1, state[PHI1], m1
        cb, pb, qb = _forcing(eps, alpha, beta, nu, phi, mb)
        dn = 1.0 - nu * nu
        cpart = xs + cb
        cf = pb / dn
        sf = qb / dn
        coef[s_idx, 0] = xs
        coef[b, 0] = cpart
        coef[b, 3 + b] = cf
        coef[b, 6 + b] = sf
        coef[b, 5] = xb - cpart - cf
        coef[b, 8] = vb - sf * nu
    for b in range(2):
        coef[b, 9] = state[X1 + b]
        coef[b, 10] = state[V1 + b] if state[MODE1 + b] != 0.0 else 0.0


@nb.njit(cache=True)
def _bounds(coef, w, bnd):
    """Rigorous bounds per body: bnd[b, 0] >= |a|, bnd[b, 1] >= |a'|, bnd[b, 2] >= |a''|."""
    for b in range(2):
        acc = 2.0 * abs(coef[b, 2])
        jerk = 0.0
        snap = 0.0
        for k in range(3):
            amp = math.hypot(coef[b, 3 + k], coef[b, 6 + k])
            wk2 = w[k] * w[k]
            acc += wk2 * amp
            jerk += wk2 * w[k] * amp
            snap += wk2 * wk2 * amp
        bnd[b, 0] = acc
        bnd[b, 1] = jerk
        bnd[b, 2] = snap


@nb.njit(cache=True)
def _cos_minus_one(c, s):
    """``cos(t) - 1`` from ``c = cos t``, ``s = sin t`` without cancellation near t = 0."""
    if c > 0.0:
        return -s * s / (1.0 + c)
    return c - 1.0


@nb.njit(cache=True)
def _trig(w, tau, same, cs, sn):
    """``cs[k] = cos(w_k tau)``, ``sn[k] = sin(w_k tau)``."""
    cs[0] = math.cos(w[0] * tau)
    sn[0] = math.sin(w[0] * tau)
    if same:
        cs[1] = cs[0]
        sn[1] = sn[0]
    else:
        cs[1] = math.cos(w[1] * tau)
        sn[1] = math.sin(w[1] * tau)
    cs[2] = math.cos(w[2] * tau)
    sn[2] = math.sin(w[2] * tau)


@nb.njit(cache=True)
def _eval_body(coef, w, b, tau, cs, sn):
    """Position, velocity, acceleration and jerk of body b at ``tau`` (for the event search)."""
    x = coef[b, 0] + tau * (coef[b, 1] + tau * coef[b, 2])
    v = coef[b, 1] + 2.0 * tau * coef[b, 2]
    a = 2.0 * coef[b, 2]
    j = 0.0
    for k in range(3):
        c = coef[b, 3 + k]
        s = coef[b, 6 + k]
        if c == 0.0 and s == 0.0:
            continue
        wk = w[k]
        tc = c * cs[k] + s * sn[k]
        ts = s * cs[k] - c * sn[k]
        x += tc
        v += wk * ts
        a -= wk * wk * tc
        j -= wk * wk * wk * ts
    return x, v, a, j


@nb.njit(cache=True)
def _position_velocity(coef, w, b, tau, cs, sn, mode):
    """Position and velocity of body b for output (samples, segment ends).

    Evaluated as increments from the segment's initial values ``coef[b, 9:11]`` with
    ``cos - 1 = -sin^2 / (1 + cos)`` (no cancellation), so they are exact at ``tau = 0`` and
    accurate for tiny ``tau``; zero velocity when stuck, and no round-off velocity against the
    sliding direction (the safeguarded search guarantees no sign change before an event).
    """
    x = coef[b, 9] + tau * (coef[b, 1] + tau * coef[b, 2])
    v = coef[b, 10] + 2.0 * tau * coef[b, 2]
    for k in range(3):
        c = coef[b, 3 + k]
        s = coef[b, 6 + k]
        if c == 0.0 and s == 0.0:
            continue
        cm = -sn[k] * sn[k] / (1.0 + cs[k]) if cs[k] > 0.0 else cs[k] - 1.0
        x += c * cm + s * sn[k]
        v += w[k] * (s * cm - c * sn[k])
    if mode == 0.0 or mode * v < 0.0:
        v = 0.0
    return x, v


@nb.njit(cache=True)
def _crossing(g, g1, tau, departing):
    """Newton distance to the zero of a decreasing switching function that is within _G_TOL of
    it (not before the segment start); ``inf`` if g is not at a crossing.

    For a body that left rest at the segment start, a zero within ``_DEPART_GAP`` of the start
    is rounding noise of the closed form (|v| ~ 1e-16) and is not taken: this guarantees that
    time advances.  A real immediate reversal is then found, a little later, as a clear sign
    change of the velocity."""
    if g > _G_TOL or g1 >= 0.0:
        return np.inf
    dlt = g / (-g1)
    if dlt > _NEWTON_MAX:
        return np.inf
    if departing:
        return np.inf if tau + dlt < _DEPART_GAP else dlt
    return max(dlt, -tau)


@nb.njit(cache=True)
def _safe_step(g, g1, bound):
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
def _departure_step(g1, g2, bound3):
    """Safe first step for a body leaving v = 0: ``g(s) >= g1 s + g2 s^2/2 - bound3 s^3/6``."""
    if g1 < 0.0:
        g1 = 0.0
    if bound3 <= 0.0:
        return np.inf
    h = 0.5 * g2
    disc = h * h + 2.0 * bound3 * g1 / 3.0
    return (h + math.sqrt(disc)) / (bound3 / 3.0)


@nb.njit(cache=True)
def _contact_force(b, x1, x2, eps, alpha, beta, nu, cphi, sphi):
    """``f_b`` (eq. 8) and the friction limit ``eps n_b`` at given positions and rotor angle."""
    spring = x2 - x1 if b == 0 else x1 - x2
    f = eps * beta * nu * nu * cphi + spring
    lim = eps * (1.0 - alpha * nu * nu * sphi)
    return f, lim


@nb.njit(cache=True)
def _resolve_start(state, nu1, nu2, eps, alpha, beta):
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
        f, lim = _contact_force(b, state[X1], state[X2], eps, alpha, beta, nu,
                                math.cos(phi), math.sin(phi))
        mode = state[mi]
        if mode == 0.0:
            if abs(f) > lim + _CONSISTENT:
                state[mi] = 1.0 if f > 0.0 else -1.0
                changes += 1
        else:
            # departing: acceleration mode*(f - mode*lim) must not point backwards
            if mode * f - lim < -_CONSISTENT:
                if abs(f) <= lim:
                    state[mi] = 0.0
                else:
                    state[mi] = 1.0 if f > 0.0 else -1.0
                changes += 1
    return changes


@nb.njit(cache=True)
def _integrate(state, speeds, durations, eps, alpha, beta, t_samples, samples, max_switches,
               events):
    """Advance ``state`` in place through consecutive constant-speed pieces.

    ``samples[i] = (x1, x2, v1, v2, mode1, mode2)`` at ``t_samples[i]`` (time since the call
    start, increasing, within the total duration).  The first ``events.shape[0]`` switches are
    logged as ``events[k] = (time, body, new mode)``.  Returns ``(status, dX, stuck1, stuck2,
    n_switches)``.
    """
    n_log = events.shape[0]
    coef = np.zeros((2, 11))
    w = np.zeros(3)
    bnd = np.zeros((2, 3))
    cs = np.zeros(3)
    sn = np.zeros(3)
    x_start = 0.5 * (state[X1] + state[X2])
    stuck = np.zeros(2)
    n_sw = 0
    i_sample = 0
    n_samples = t_samples.shape[0]
    t_piece = 0.0
    last_piece = durations.shape[0] - 1
    for piece in range(durations.shape[0]):
        nu1 = speeds[piece, 0]
        nu2 = speeds[piece, 1]
        duration = durations[piece]
        same = nu1 == nu2
        m_before = (state[MODE1], state[MODE2])
        _resolve_start(state, nu1, nu2, eps, alpha, beta)
        for b in range(2):
            if state[MODE1 + b] != m_before[b]:
                if n_sw < n_log:
                    events[n_sw, 0] = t_piece
                    events[n_sw, 1] = b
                    events[n_sw, 2] = state[MODE1 + b]
                n_sw += 1
        t_seg = 0.0  # time of the current segment start within the piece
        while True:
            _build_segment(state, nu1, nu2, eps, alpha, beta, coef, w)
            _bounds(coef, w, bnd)
            m = (state[MODE1], state[MODE2])
            c_phi = (math.cos(state[PHI1]), math.cos(state[PHI2]))
            s_phi = (math.sin(state[PHI1]), math.sin(state[PHI2]))
            departing = (m[0] != 0.0 and state[V1] == 0.0, m[1] != 0.0 and state[V2] == 0.0)
            remaining = duration - t_seg
            # both stuck: eps n_i -/+ f_i are periodic in time (period 2 pi / nu_i), so no
            # departure within one period of each rotor means none at all in this piece
            both_stuck = m[0] == 0.0 and m[1] == 0.0
            t_periodic = 2.0 * math.pi / min(nu1, nu2)
            tau = 0.0
            t_event = -1.0
            ev0 = False
            ev1 = False
            it = 0
            max_iter = _MAX_ITER + int(100.0 * remaining)
            while True:
                it += 1
                if it > max_iter:
                    return STATUS_DEGENERATE, 0.0, 0.0, 0.0, n_sw
                _trig(w, tau, same, cs, sn)
                step = remaining - tau
                cand0 = np.inf
                cand1 = np.inf
                for b in range(2):
                    x, v, a, j = _eval_body(coef, w, b, tau, cs, sn)
                    mb = m[b]
                    if mb != 0.0:
                        if departing[b] and tau == 0.0:
                            # a body leaving rest: skip the trivial root g(0) = 0
                            sb = _departure_step(mb * a, mb * j, bnd[b, 2])
                        else:
                            g = mb * v
                            g1 = mb * a
                            dlt = _crossing(g, g1, tau, departing[b])
                            if b == 0:
                                cand0 = min(cand0, dlt)
                            else:
                                cand1 = min(cand1, dlt)
                            sb = _safe_step(g, g1, bnd[b, 1])
                    else:
                        # stuck body: watch eps n -/+ f (friction limit reached)
                        o = 1 - b
                        nu = w[b]
                        cphi = c_phi[b] * cs[b] - s_phi[b] * sn[b]
                        sphi = s_phi[b] * cs[b] + c_phi[b] * sn[b]
                        xo, vo, _, _ = _eval_body(coef, w, o, tau, cs, sn)
                        if b == 0:
                            f, lim = _contact_force(0, x, xo, eps, alpha, beta, nu, cphi, sphi)
                        else:
                            f, lim = _contact_force(1, xo, x, eps, alpha, beta, nu, cphi, sphi)
                        nu3 = nu * nu * nu
                        df = -eps * beta * nu3 * sphi + vo
                        dlim = -eps * alpha * nu3 * cphi
                        gb = eps * nu3 * nu * (alpha + beta) + bnd[o, 0]
                        sb = np.inf
                        for sg in (1.0, -1.0):
                            g = lim - sg * f
                            g1 = dlim - sg * df
                            dlt = _crossing(g, g1, tau, False)
                            if b == 0:
                                cand0 = min(cand0, dlt)
                            else:
                                cand1 = min(cand1, dlt)
                            sb = min(sb, _safe_step(g, g1, gb))
                    step = min(step, sb)
                d_best = min(cand0, cand1)
                if d_best < np.inf:
                    t_event = tau + d_best
                    ev0 = cand0 <= d_best + _SIMULTANEOUS
                    ev1 = cand1 <= d_best + _SIMULTANEOUS
                    if t_event > remaining:
                        # the switch falls (numerically) after the piece ends: end the piece
                        t_event = -1.0
                        tau = remaining
                    break
                if step >= remaining - tau or (both_stuck and tau >= t_periodic):
                    tau = remaining
                    break
                if step < _MIN_STEP:
                    step = _MIN_STEP
                tau += step
            seg_end = t_event if t_event >= 0.0 else tau
            # samples inside this segment
            t_abs0 = t_piece + t_seg
            final = t_event < 0.0 and piece == last_piece  # takes every remaining sample
            while i_sample < n_samples and (final or t_samples[i_sample] <= t_abs0 + seg_end):
                ts = t_samples[i_sample] - t_abs0
                if ts < 0.0:
                    ts = 0.0
                _trig(w, ts, same, cs, sn)
                for b in range(2):
                    xb, vb = _position_velocity(coef, w, b, ts, cs, sn, m[b])
                    samples[i_sample, b] = xb
                    samples[i_sample, 2 + b] = vb
                    samples[i_sample, 4 + b] = m[b]
                i_sample += 1
            # state at the segment end
            _trig(w, seg_end, same, cs, sn)
            for b in range(2):
                xb, vb = _position_velocity(coef, w, b, seg_end, cs, sn, m[b])
                state[X1 + b] = xb
                state[V1 + b] = vb
                if m[b] == 0.0:
                    stuck[b] += seg_end
            state[PHI1] += nu1 * seg_end
            state[PHI2] += nu2 * seg_end
            t_seg += seg_end
            if t_event < 0.0:
                break
            # resolve the switch(es) at the event instant; bodies are decoupled at an instant
            for b in range(2):
                if (b == 0 and not ev0) or (b == 1 and not ev1):
                    continue
                nu = nu1 if b == 0 else nu2
                phi = state[PHI1 + b]
                f, lim = _contact_force(b, state[X1], state[X2], eps, alpha, beta, nu,
                                        math.cos(phi), math.sin(phi))
                if m[b] != 0.0:
                    # velocity zero: stick if the friction limit can hold the body (eq. 7)
                    state[V1 + b] = 0.0
                    if abs(f) <= lim:
                        state[MODE1 + b] = 0.0
                    else:
                        state[MODE1 + b] = 1.0 if f > 0.0 else -1.0
                else:
                    state[MODE1 + b] = 1.0 if f > 0.0 else -1.0
                if n_sw < n_log:
                    events[n_sw, 0] = t_piece + t_seg
                    events[n_sw, 1] = b
                    events[n_sw, 2] = state[MODE1 + b]
                n_sw += 1
            if n_sw > max_switches:
                return STATUS_TOO_MANY_SWITCHES, 0.0, 0.0, 0.0, n_sw
        t_piece += duration
        # keep angles bounded (the phase shift phi2 - phi1 is preserved modulo 2 pi)
        state[PHI1] = np.fmod(state[PHI1], 2.0 * math.pi)
        state[PHI2] = np.fmod(state[PHI2], 2.0 * math.pi)
    dx = 0.5 * (state[X1] + state[X2]) - x_start
    return STATUS_OK, dx, stuck[0], stuck[1], n_sw


@nb.njit(cache=True)
def _amplitude(state, nu):
    """Instantaneous amplitude of the half deflection ``y = (x2 - x1)/2`` at rotor speed nu."""
    y = 0.5 * (state[X2] - state[X1])
    vy = 0.5 * (state[V2] - state[V1])
    return math.sqrt(y * y + (vy / nu) ** 2)


@nb.njit(cache=True)
def _advance_one(state, speeds, durations, eps, alpha, beta, max_switches, out):
    """``out = (status, mean_velocity, amplitude, stuck1, stuck2, n_switches)``; state in place."""
    empty_t = np.zeros(0)
    empty_s = np.zeros((0, 6))
    empty_e = np.zeros((0, 3))
    work = state.copy()
    status, dx, st1, st2, n_sw = _integrate(work, speeds, durations, eps, alpha, beta,
                                            empty_t, empty_s, max_switches, empty_e)
    total = 0.0
    for k in range(durations.shape[0]):
        total += durations[k]
    out[0] = status
    out[5] = n_sw
    if status != STATUS_OK:
        return
    state[:] = work
    nu_last = 0.5 * (speeds[-1, 0] + speeds[-1, 1])
    out[1] = dx / total if total > 0.0 else 0.0
    out[2] = _amplitude(state, nu_last)
    out[3] = st1 / total if total > 0.0 else 0.0
    out[4] = st2 / total if total > 0.0 else 0.0


@nb.njit(cache=True, parallel=True)
def _advance_many(states, speeds, durations, eps, alpha, beta, max_switches, out):
    for i in nb.prange(states.shape[0]):
        _advance_one(states[i], speeds[i], durations[i], eps[i], alpha[i], beta[i],
                     max_switches[i], out[i])


# =============================================================================== Python API
def _max_switches(total_duration: float) -> int:
    return int(10_000 + 1_000 * math.ceil(total_duration))


def _status_error(status: int, n_switches: int, where: str = "") -> Exception:
    if status == STATUS_TOO_MANY_SWITCHES:
        return SwitchAccumulationError(
            f"more than {n_switches - 1} stick/slip switches in one call{where}: switches "
            "accumulate (Zeno-like); shorten the interval or check the parameters"
        )
    return SwitchAccumulationError(
        f"degenerate contact{where}: the event search made {_MAX_ITER} iterations in one segment"
    )


def make_state(
    params: VibroParams,
    x1: float = 0.0,
    x2: float = 0.0,
    v1: float = 0.0,
    v2: float = 0.0,
    phi1: float = 0.0,
    phi2: float = 0.0,
    rotor_speeds: tuple[float, float] | None = None,
) -> np.ndarray:
    """Build a state array, deciding the contact mode of a body at rest by the Coulomb law (7).

    ``rotor_speeds`` (nu1, nu2) set the forcing amplitude used for that decision; the
    default is the nominal speed ``sqrt(2) + eps delta``.
    """
    if rotor_speeds is None:
        nu = params.rotor_speed(+1)
        rotor_speeds = (nu, nu)
    state = np.array([x1, x2, v1, v2, phi1, phi2, 0.0, 0.0], dtype=np.float64)
    if not np.all(np.isfinite(state)):
        raise ValueError(f"state must be finite, got {state[:6].tolist()}")
    for b in range(2):
        state[MODE1 + b] = np.sign(state[V1 + b])
    _resolve_start(state, float(rotor_speeds[0]), float(rotor_speeds[1]),
                   params.eps, params.alpha, params.beta)
    return state


def rest_state(params: VibroParams, phi0: float = 0.0, detuning_sign: int = 1) -> np.ndarray:
    """Rest at the origin with ``phi1 = 0`` and ``phi2 = phi0``, as in eq. (6)."""
    phi0 = check_phase_shift(phi0)
    nu = params.rotor_speed(detuning_sign)
    return make_state(params, phi1=0.0, phi2=phi0, rotor_speeds=(nu, nu))


def check_state(state: object, name: str = "state") -> np.ndarray:
    """Validate a single state (shape (8,), finite, consistent modes); return a float64 copy."""
    arr = np.array(state, dtype=np.float64)
    if arr.shape != (STATE_SIZE,):
        raise ValueError(f"{name} must have shape ({STATE_SIZE},), got {arr.shape}")
    _check_states(arr[None, :], name)
    return arr


def _check_states(states: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(states).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be finite; row {i} is {states[i].tolist()}")
    modes = states[:, MODE1:]
    if not np.isin(modes, (-1.0, 0.0, 1.0)).all():
        i = int(np.flatnonzero(~np.isin(modes, (-1.0, 0.0, 1.0)).all(axis=1))[0])
        raise ValueError(f"{name} modes must be -1, 0 or +1; row {i} has {modes[i].tolist()}")
    vel = states[:, V1:V2 + 1]
    inconsistent = (vel != 0.0) & (np.sign(vel) != modes)
    if inconsistent.any():
        i = int(np.flatnonzero(inconsistent.any(axis=1))[0])
        raise ValueError(
            f"{name} row {i}: a moving body's mode must be sgn(v); got v = {vel[i].tolist()}, "
            f"mode = {modes[i].tolist()} (use make_state to derive modes)"
        )


def _check_pieces(params: VibroParams, speeds: object, durations: object):
    sp = np.array(speeds, dtype=np.float64)
    du = np.array(durations, dtype=np.float64)
    if sp.ndim == 1:
        sp = sp[None, :]
    du = np.atleast_1d(du)
    if sp.ndim != 2 or sp.shape[1] != 2:
        raise ValueError(f"speeds must have shape (K, 2) of (nu1, nu2), got {sp.shape}")
    if du.shape != (sp.shape[0],):
        raise ValueError(f"durations must have shape ({sp.shape[0]},), got {du.shape}")
    if not np.all(np.isfinite(du)) or np.any(du < 0.0):
        raise ValueError(f"durations must be finite and >= 0, got {du.tolist()}")
    for nu in np.unique(sp):
        params.check_rotor_speed(nu, "rotor speed")
    return np.ascontiguousarray(sp), np.ascontiguousarray(du)


@dataclass(frozen=True)
class StepResult:
    """Result of :func:`advance` over one control interval.

    Attributes
    ----------
    state: state at the end of the interval (layout in the module docstring).
    mean_velocity: ``(X(T) - X(0)) / T``, the interval's average velocity of the centre X.
    amplitude: amplitude of the half spring deflection ``y = (x2 - x1)/2`` at the end of the
        interval, ``sqrt(y^2 + (y'/nu)^2)`` with nu the mean rotor speed of the last piece
        (the variable ``a`` of eq. 12 for a steady oscillation at the rotor frequency).
    stuck_fraction: fraction of the interval each body spent stuck, shape (2,).
    n_switches: number of contact-mode switches in the interval.
    """

    state: np.ndarray
    mean_velocity: float
    amplitude: float
    stuck_fraction: np.ndarray
    n_switches: int


@dataclass(frozen=True)
class BatchStepResult:
    """Result of :func:`advance_batch`: the fields of :class:`StepResult` stacked over N."""

    states: np.ndarray
    mean_velocity: np.ndarray
    amplitude: np.ndarray
    stuck_fraction: np.ndarray
    n_switches: np.ndarray


def advance(
    params: VibroParams, state: object, speeds: object, durations: object
) -> StepResult:
    """Advance one system through K consecutive pieces of constant rotor speeds.

    Parameters
    ----------
    params: plant parameters.
    state: initial state, shape (8,) (see the module docstring); it is not modified.
    speeds: rotor speeds ``(nu1, nu2)`` of each piece, shape (K, 2) or (2,).
    durations: duration of each piece [dimensionless time], shape (K,) or scalar, >= 0.
    """
    st = check_state(state)
    sp, du = _check_pieces(params, speeds, durations)
    out = np.zeros(6)
    _advance_one(st, sp, du, params.eps, params.alpha, params.beta,
                 _max_switches(float(du.sum())), out)
    if out[0] != STATUS_OK:
        raise _status_error(int(out[0]), int(out[5]))
    return StepResult(st, float(out[1]), float(out[2]), out[3:5].copy(), int(out[5]))


def advance_batch(
    params: VibroParams | list[VibroParams],
    states: object,
    speeds: object,
    durations: object,
) -> BatchStepResult:
    """Advance N independent systems in one compiled call, in parallel over the cores.

    ``states`` is (N, 8); ``speeds`` is (N, K, 2) and ``durations`` (N, K), or (K, 2) and (K,)
    shared by all.  ``params`` is one :class:`VibroParams` or a sequence of N of them (domain
    randomisation).  The input states are not modified.
    """
    st = np.array(states, dtype=np.float64)
    if st.ndim != 2 or st.shape[1] != STATE_SIZE:
        raise ValueError(f"states must have shape (N, {STATE_SIZE}), got {st.shape}")
    n = st.shape[0]
    _check_states(st, "states")
    plist = [params] * n if isinstance(params, VibroParams) else list(params)
    if len(plist) != n:
        raise ValueError(f"got {len(plist)} parameter sets for {n} states")
    sp = np.array(speeds, dtype=np.float64)
    du = np.array(durations, dtype=np.float64)
    if sp.ndim == 2:
        sp = np.broadcast_to(sp, (n, *sp.shape))
        du = np.broadcast_to(du, (n, du.shape[0]))
    if sp.ndim != 3 or sp.shape[0] != n or sp.shape[2] != 2 or du.shape != sp.shape[:2]:
        raise ValueError(
            f"speeds must be (N, K, 2) and durations (N, K) with N = {n}; "
            f"got {sp.shape} and {du.shape}"
        )
    if not np.all(np.isfinite(du)) or np.any(du < 0.0):
        raise ValueError("durations must be finite and >= 0")
    uniq = {id(p): p for p in plist}
    for p in uniq.values():
        for nu in np.unique(sp):
            p.check_rotor_speed(nu, "rotor speed")
    eps = np.array([p.eps for p in plist])
    alpha = np.array([p.alpha for p in plist])
    beta = np.array([p.beta for p in plist])
    maxsw = np.array([_max_switches(t) for t in du.sum(axis=1)], dtype=np.int64)
    out = np.zeros((n, 6))
    _advance_many(st, np.ascontiguousarray(sp), np.ascontiguousarray(du), eps, alpha, beta,
                  maxsw, out)
    failed = np.flatnonzero(out[:, 0] != STATUS_OK)
    if failed.size:
        i = int(failed[0])
        raise _status_error(int(out[i, 0]), int(out[i, 5]), f" (system {i})")
    return BatchStepResult(st, out[:, 1].copy(), out[:, 2].copy(), out[:, 3:5].copy(),
                           out[:, 5].astype(np.int64))


def amplitude_of(state: np.ndarray, rotor_speed: float) -> float:
    """Amplitude of the half deflection ``(x2 - x1)/2`` in a state, at the given rotor speed."""
    return float(_amplitude(np.asarray(state, dtype=np.float64), float(rotor_speed)))


@dataclass(frozen=True)
class Trajectory:
    """Sampled solution of eqs. (6)-(8), as returned by :func:`simulate`.

    Arrays have the length of ``t``.  ``X = (x1 + x2)/2`` is the centre of the robot;
    ``mode1``/``mode2`` are the contact modes (+1/-1 sliding, 0 stuck); ``phi1``/``phi2`` the
    rotor angles.  ``final_state`` is the state at ``t[-1]`` and ``n_switches`` the number of
    contact-mode switches in ``[0, t[-1]]``.  Every switch is logged: ``switch_times`` (when),
    ``switch_bodies`` (0 or 1) and ``switch_modes`` (the body's new mode: +1/-1 sliding, 0 stuck).
    """

    t: np.ndarray
    x1: np.ndarray
    x2: np.ndarray
    v1: np.ndarray
    v2: np.ndarray
    X: np.ndarray
    mode1: np.ndarray
    mode2: np.ndarray
    phi1: np.ndarray
    phi2: np.ndarray
    final_state: np.ndarray
    n_switches: int
    switch_times: np.ndarray
    switch_bodies: np.ndarray
    switch_modes: np.ndarray

    def mean_velocity(self, t_start: float, t_end: float | None = None) -> float:
        """Average velocity ``(X(t_end) - X(t_start)) / (t_end - t_start)`` (nearest samples)."""
        i0 = int(np.searchsorted(self.t, t_start))
        i1 = len(self.t) - 1 if t_end is None else int(np.searchsorted(self.t, t_end))
        i1 = min(i1, len(self.t) - 1)
        if i1 <= i0:
            raise ValueError(f"empty averaging window [{t_start}, {t_end}]")
        return float((self.X[i1] - self.X[i0]) / (self.t[i1] - self.t[i0]))


def simulate(
    params: VibroParams,
    phi0: float,
    detuning_sign: int,
    t_eval: object,
    state0: object | None = None,
) -> Trajectory:
    """Integrate eqs. (6)-(8) exactly and sample the solution at ``t_eval``.

    Parameters
    ----------
    params: plant parameters.
    phi0: phase shift phi0 between the rotors [rad] (sets ``phi2(0) = phi0`` for the default
        start; ignored for the angles when ``state0`` is given).
    detuning_sign: +1 or -1; both rotors turn at ``nu = sqrt(2) + detuning_sign eps delta``.
    t_eval: increasing sample times >= 0 [dimensionless]; the state is given at t = 0.
    state0: initial state (8,), default: rest at the origin with ``phi1 = 0``, ``phi2 = phi0``.
    """
    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    t = np.array(t_eval, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t_eval must be a non-empty 1-d array, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t_eval must be finite")
    if t[0] < 0.0:
        raise ValueError(f"t_eval must start at t >= 0, got t_eval[0] = {t[0]!r}")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        i = int(np.flatnonzero(np.diff(t) <= 0.0)[0])
        raise ValueError(
            f"t_eval must be strictly increasing; t_eval[{i}] = {t[i]!r} >= t_eval[{i + 1}] = "
            f"{t[i + 1]!r}"
        )
    nu = params.rotor_speed(sign)
    st = rest_state(params, phi0, sign) if state0 is None else check_state(state0, "state0")
    phi_init = st[PHI1:PHI2 + 1].copy()
    samples = np.zeros((t.size, 6))
    speeds = np.array([[nu, nu]])
    durations = np.array([t[-1]])
    max_sw = _max_switches(t[-1])
    events = np.zeros((max_sw + 2, 3))
    status, _, _, _, n_sw = _integrate(st, speeds, durations, params.eps, params.alpha,
                                       params.beta, t, samples, max_sw, events)
    if status != STATUS_OK:
        raise _status_error(status, n_sw)
    events = events[:n_sw]
    x1, x2 = samples[:, 0], samples[:, 1]
    return Trajectory(
        t=t, x1=x1.copy(), x2=x2.copy(), v1=samples[:, 2].copy(), v2=samples[:, 3].copy(),
        X=0.5 * (x1 + x2), mode1=samples[:, 4].astype(np.int8), mode2=samples[:, 5].astype(np.int8),
        phi1=phi_init[0] + nu * t, phi2=phi_init[1] + nu * t, final_state=st, n_switches=n_sw,
        switch_times=events[:, 0].copy(), switch_bodies=events[:, 1].astype(np.int8),
        switch_modes=events[:, 2].astype(np.int8),
    )
