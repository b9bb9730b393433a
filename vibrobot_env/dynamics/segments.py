"""Closed-form segments of eqs. (6)-(8): between two switches the contact modes are fixed.

Each coordinate of a segment is stored as
``p0 + p1 tau + p2 tau^2 + sum_k C_k cos(w_k tau) + S_k sin(w_k tau)`` with
``w = (nu1, nu2, natural frequency)`` and ``tau`` the time since the segment start; body
``b`` has the coefficients ``cbs[b] = (p0, p1, p2, C0, C1, C2, S0, S1, S2, x(0), v(0))``.

* both sliding: the centre ``X = (x1+x2)/2`` is a quadratic plus harmonics at ``nu1, nu2``,
  the half-deflection ``y = (x2-x1)/2`` obeys ``y'' + 2 y = (F2 - F1)/2`` (frequency sqrt 2);
* one body stuck: the other is an oscillator of frequency 1 about it;
* both stuck: nothing moves.

All functions here are compiled helpers of the integrator (public so that the modules of the
package can share them; they are not part of the user API).
"""

from __future__ import annotations

import math

import numba as nb

from vibrobot_env.dynamics.state_layout import MODE1, MODE2, PHI1, PHI2, V1, V2, X1, X2
from vibrobot_env.params import SQRT2


@nb.njit(cache=True)
def forcing(eps, alpha, beta, nu, phi, s):
    """Force on a sliding body, spring excluded, as ``c + P cos(nu tau) + Q sin(nu tau)``.

    ``eps beta nu^2 cos(phi + nu tau) - s eps (1 - alpha nu^2 sin(phi + nu tau))`` (eqs. 6-8).
    """
    amp_a = eps * beta * nu * nu
    amp_b = s * eps * alpha * nu * nu
    cp = math.cos(phi)
    sp = math.sin(phi)
    return -s * eps, amp_a * cp + amp_b * sp, amp_b * cp - amp_a * sp


@nb.njit(cache=True)
def build_segment(state, nu1, nu2, eps, alpha, beta):
    """The closed form of the segment starting at ``state``: ``(cbs, w)``, ``cbs`` the two
    bodies' coefficients ``(p0, p1, p2, C0, C1, C2, S0, S1, S2, x(0), v(0))`` and ``w`` the
    three frequencies (tuples: values, not arrays, so that no reference counting enters the
    integrator's loop)."""
    x1 = state[X1]
    x2 = state[X2]
    v1 = state[V1]
    v2 = state[V2]
    m1 = state[MODE1]
    m2 = state[MODE2]
    v1_0 = v1 if m1 != 0.0 else 0.0
    v2_0 = v2 if m2 != 0.0 else 0.0
    if m1 != 0.0 and m2 != 0.0:
        c1, p1, q1 = forcing(eps, alpha, beta, nu1, state[PHI1], m1)
        c2, p2, q2 = forcing(eps, alpha, beta, nu2, state[PHI2], m2)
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
        body1 = (px0 - yc, px1, px2, cx0 - cy0, cx1 - cy1, -cy2, sx0 - sy0, sx1 - sy1, -sy2, x1, v1_0)
        body2 = (px0 + yc, px1, px2, cx0 + cy0, cx1 + cy1, cy2, sx0 + sy0, sx1 + sy1, sy2, x2, v2_0)
        return (body1, body2), (nu1, nu2, SQRT2)
    if m1 == 0.0 and m2 == 0.0:
        body1 = (x1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x1, 0.0)
        body2 = (x2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x2, 0.0)
        return (body1, body2), (nu1, nu2, 1.0)
    # one body stuck at x_s, the other obeys x'' + x = x_s + F_b
    if m1 == 0.0:
        xs, xb, vb, nu, phi, mb = x1, x2, v2, nu2, state[PHI2], m2
    else:
        xs, xb, vb, nu, phi, mb = x2, x1, v1, nu1, state[PHI1], m1
    cb, pb, qb = forcing(eps, alpha, beta, nu, phi, mb)
    dn = 1.0 - nu * nu
    cpart = xs + cb
    cf = pb / dn
    sf = qb / dn
    c_nat = xb - cpart - cf
    s_nat = vb - sf * nu
    if m1 == 0.0:
        body1 = (xs, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x1, 0.0)
        body2 = (cpart, 0.0, 0.0, 0.0, cf, c_nat, 0.0, sf, s_nat, x2, v2_0)
    else:
        body1 = (cpart, 0.0, 0.0, cf, 0.0, c_nat, sf, 0.0, s_nat, x1, v1_0)
        body2 = (xs, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x2, 0.0)
    return (body1, body2), (nu1, nu2, 1.0)


@nb.njit(cache=True)
def harmonic_amplitude(c, s):
    """``hypot(c, s)``, exactly 0 without the call for an absent harmonic."""
    return 0.0 if c == 0.0 and s == 0.0 else math.hypot(c, s)


@nb.njit(cache=True)
def body_bounds(cb, w, amp0, amp1, amp2):
    """``(|a|, |a'|, |a''|)`` bounds of a body with coefficients ``cb``, from its harmonic
    amplitudes (``a`` the acceleration)."""
    acc = 2.0 * abs(cb[2])
    jerk = 0.0
    snap = 0.0
    for k, amp in ((0, amp0), (1, amp1), (2, amp2)):
        wk2 = w[k] * w[k]
        acc += wk2 * amp
        jerk += wk2 * w[k] * amp
        snap += wk2 * wk2 * amp
    return acc, jerk, snap


@nb.njit(cache=True)
def segment_bounds(cbs, w):
    """Rigorous bounds per body: ``bounds[b] = (|a|, |a'|, |a''|)`` bounds over the segment.

    The harmonic amplitudes ``hypot(C_k, S_k)`` are computed once per distinct pair (a stuck
    body has none, and the spring mode's pair of body 2 mirrors body 1's when both slide).
    """
    c0, c1 = cbs
    a0 = harmonic_amplitude(c0[3], c0[6])
    a1 = harmonic_amplitude(c0[4], c0[7])
    a2 = harmonic_amplitude(c0[5], c0[8])
    b0 = harmonic_amplitude(c1[3], c1[6])
    b1 = harmonic_amplitude(c1[4], c1[7])
    if c1[5] == -c0[5] and c1[8] == -c0[8]:
        b2 = a2
    else:
        b2 = harmonic_amplitude(c1[5], c1[8])
    return body_bounds(c0, w, a0, a1, a2), body_bounds(c1, w, b0, b1, b2)


@nb.njit(cache=True)
def deflection_bound(cbs, w):
    """Rigorous bound ``>= |d''|`` of the spring deflection ``d = x2 - x1`` over the segment
    (its closed form is the difference of the bodies'; the X parts cancel)."""
    c0, c1 = cbs
    bound = 2.0 * abs(c1[2] - c0[2])
    for k in range(3):
        bound += w[k] * w[k] * math.hypot(c1[3 + k] - c0[3 + k], c1[6 + k] - c0[6 + k])
    return bound


@nb.njit(cache=True)
def trig_values(w, tau, same):
    """``(cos, sin)`` of ``w_k tau`` for k = 0, 1, 2 as six scalars (for the event search, which
    keeps them in registers: no stores in its loop).  Exact shortcut at ``tau = 0``."""
    if tau == 0.0:
        return 1.0, 0.0, 1.0, 0.0, 1.0, 0.0
    c0 = math.cos(w[0] * tau)
    s0 = math.sin(w[0] * tau)
    if same:
        c1 = c0
        s1 = s0
    else:
        c1 = math.cos(w[1] * tau)
        s1 = math.sin(w[1] * tau)
    return c0, s0, c1, s1, math.cos(w[2] * tau), math.sin(w[2] * tau)


@nb.njit(cache=True)
def add_harmonic(c, s, wk, ck, sk, x, v, a, j):
    """Add the harmonic ``C cos(w_k tau) + S sin(w_k tau)`` (``ck``, ``sk`` its cos/sin values)
    to position, velocity, acceleration and jerk."""
    if c == 0.0 and s == 0.0:
        return x, v, a, j
    tc = c * ck + s * sk
    ts = s * ck - c * sk
    return x + tc, v + wk * ts, a - wk * wk * tc, j - wk * wk * wk * ts


@nb.njit(cache=True)
def eval_body(cb, tau, w, trig):
    """Position, velocity, acceleration and jerk of a body at ``tau`` (for the event search);
    ``cb`` its coefficients (:func:`build_segment`), ``w`` the three frequencies and ``trig`` the
    values of :func:`trig_values` (tuples)."""
    x = cb[0] + tau * (cb[1] + tau * cb[2])
    v = cb[1] + 2.0 * tau * cb[2]
    a = 2.0 * cb[2]
    j = 0.0
    x, v, a, j = add_harmonic(cb[3], cb[6], w[0], trig[0], trig[1], x, v, a, j)
    x, v, a, j = add_harmonic(cb[4], cb[7], w[1], trig[2], trig[3], x, v, a, j)
    return add_harmonic(cb[5], cb[8], w[2], trig[4], trig[5], x, v, a, j)


@nb.njit(cache=True)
def position_velocity(cb, w, tau, trig, mode):
    """Position and velocity of a body for output (samples, segment ends): ``cb`` its
    coefficients (:func:`build_segment`), ``w`` the three frequencies and ``trig`` the values
    of :func:`trig_values` at ``tau`` (tuples).

    Evaluated as increments from the segment's initial values ``x(0), v(0)`` with
    ``cos - 1 = -sin^2 / (1 + cos)`` (no cancellation), so they are exact at ``tau = 0`` and
    accurate for tiny ``tau``; zero velocity when stuck, and no round-off velocity against the
    sliding direction (the safeguarded search guarantees no sign change before an event).
    """
    x = cb[9] + tau * (cb[1] + tau * cb[2])
    v = cb[10] + 2.0 * tau * cb[2]
    for k in range(3):
        c = cb[3 + k]
        s = cb[6 + k]
        if c == 0.0 and s == 0.0:
            continue
        ck = trig[2 * k]
        sk = trig[2 * k + 1]
        cm = -sk * sk / (1.0 + ck) if ck > 0.0 else ck - 1.0
        x += c * cm + s * sk
        v += w[k] * (s * cm - c * sk)
    if mode == 0.0 or mode * v < 0.0:
        v = 0.0
    return x, v


@nb.njit(cache=True)
def contact_force(b, x1, x2, eps, alpha, beta, nu, cphi, sphi):
    """``f_b`` (eq. 8) and the friction limit ``eps n_b`` at given positions and rotor angle."""
    spring = x2 - x1 if b == 0 else x1 - x2
    f = eps * beta * nu * nu * cphi + spring
    lim = eps * (1.0 - alpha * nu * nu * sphi)
    return f, lim


@nb.njit(cache=True)
def amplitude(state, nu):
    """Instantaneous amplitude of the half deflection ``y = (x2 - x1)/2`` at rotor speed nu."""
    y = 0.5 * (state[X2] - state[X1])
    vy = 0.5 * (state[V2] - state[V1])
    return math.sqrt(y * y + (vy / nu) ** 2)
