"""Independent reference integrator for the two-body stick-slip model, eqs. (6)-(8).

This module is deliberately *independent* of ``vibrobot_env.dynamics``: it shares no code and
uses a completely different method (adaptive high-order Runge-Kutta with event location instead
of closed-form segment solutions), so that the fast core can be checked against it.

Model (dimensionless)::

    x1'' + x1 - x2 = eps*beta*nu1^2*cos(phi1) + r1
    x2'' + x2 - x1 = eps*beta*nu2^2*cos(phi2) + r2
    phi_i(t) = phi_i(0) + nu_i t
    f1 = eps*beta*nu1^2*cos(phi1) - x1 + x2,   f2 = eps*beta*nu2^2*cos(phi2) + x1 - x2
    n_i = 1 - alpha*nu_i^2*sin(phi_i)

with the full Coulomb law (7)::

    v_i != 0                      : r_i = -eps n_i sgn(v_i)         (sliding)
    v_i == 0 and |f_i| <= eps n_i : r_i = -f_i                      (stuck, stays at rest)
    v_i == 0 and |f_i| >  eps n_i : r_i = -eps n_i sgn(f_i)         (departs in direction sgn f_i)

Method
------
The motion is a sequence of *segments* of constant contact mode ``(m1, m2)``, ``m_i`` in
``{-1, 0, +1}`` (0 = stuck).  In each segment ``scipy.integrate.solve_ivp`` (DOP853) integrates
the mode's smooth ODE on ``y = (x1, x2, v1, v2)``:

* sliding body i (m_i = +-1): ``x_i' = v_i``, ``v_i' = f_i - eps n_i m_i``;
* stuck body i (m_i = 0): ``x_i' = v_i' = 0`` (so ``v_i`` stays exactly 0).

Terminal events end the segment:

* sliding body i: ``g = m_i v_i`` decreasing through 0 (the velocity reaches zero);
* stuck body i: ``eps n_i - f_i`` or ``eps n_i + f_i`` decreasing through 0 (``|f_i|`` reaches
  the friction limit ``eps n_i``).

Every event function is given the crossing *direction* -1, so a function that is exactly
zero at the start of a segment and grows cannot re-trigger.  The velocity of a body that
departs from rest at the segment start t0 is zero there; if it came back to zero within the
first step, brentq would return the bracket end t0 itself, so for such a body the event
function is ``m_i v_i / (t - t0)`` (equal to the initial acceleration ``|f_i| - eps n_i >= 0`` at
t0, same zeros as ``v_i`` later).  At an event the modes are resolved by the Coulomb law: at a
velocity zero, ``v_i`` is set to exactly 0 and the body sticks if ``|f_i| <= eps n_i`` or
slides in direction ``sgn f_i`` otherwise; at a stick -> slip event the body slides in direction
``sgn f_i``.  After each event all other bodies are re-checked for consistency (handles
simultaneous events, e.g. the symmetric case ``phi0 = 0``).  If a departing body's velocity
returns to zero with no progress in time (force and friction limit both at round-off level,
e.g. zero normal force when ``alpha nu^2 = 1``), the law is re-evaluated 1e-9 later (counted in
``n_degenerate``).  The number of events is bounded (:class:`ReferenceSolverError`).

``solve_ivp`` only detects sign changes of an event function between step end points, so an
event function that dips below zero and back within one step would be missed.  To guard
against this, each segment's dense output is additionally sampled on a fine grid; a violation
found there is located by ``brentq`` and treated as an event (counted in ``n_grid_events``).

Spring envelope (optional ``deflection_limits=(d_min, d_max)``): two more terminal events,
``(x2 - x1) - d_min`` and ``d_max - (x2 - x1)`` decreasing through 0 (collision and
over-stretch), also guarded by the grid check.  At such an event the integration stops; the
result says which limit was hit and when (``envelope_event``, ``envelope_time``), ``final`` is
the state at contact and the samples after it are NaN (``n_valid`` samples are valid).

The public entry points are :func:`reference_simulate` (constant rotor speeds) and
:func:`reference_advance` (piecewise-constant rotor speeds with continuous angles).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = [
    "ReferenceSolverError",
    "body_forces",
    "reference_advance",
    "reference_simulate",
]

#: Kinds of events recorded in ``result["events"]``.
EVENT_KINDS = ("start", "stick", "reverse", "pass", "depart")

# A grid sample counts as a missed event only if the violation exceeds this (absolute) margin.
_GRID_MARGIN = 1e-13
# A velocity zero this soon (relative to max(1, t)) after a departure means the departure
# direction was decided by round-off; the law is then re-evaluated _NUDGE later.
_ZERO_PROGRESS = 1e-12
_NUDGE = 1e-9


class ReferenceSolverError(RuntimeError):
    """The reference integration failed (integrator failure or too many events)."""


def _sgn(x: float) -> int:
    x = float(x)
    return int(x > 0.0) - int(x < 0.0)


def body_forces(
    eps: float,
    alpha: float,
    beta: float,
    nu: Sequence[float],
    phi_0: Sequence[float],
    t: float | np.ndarray,
    x1: float | np.ndarray,
    x2: float | np.ndarray,
) -> tuple:
    """``(f1, f2, eps*n1, eps*n2)`` of eq. (8) at time ``t`` for angles ``phi_i(0) + nu_i t``.

    Works elementwise on arrays.  Exposed so tests can evaluate the friction limits.
    """
    nu1, nu2 = nu
    p1 = phi_0[0] + nu1 * t
    p2 = phi_0[1] + nu2 * t
    f1 = eps * beta * nu1 * nu1 * np.cos(p1) - x1 + x2
    f2 = eps * beta * nu2 * nu2 * np.cos(p2) + x1 - x2
    en1 = eps * (1.0 - alpha * nu1 * nu1 * np.sin(p1))
    en2 = eps * (1.0 - alpha * nu2 * nu2 * np.sin(p2))
    return f1, f2, en1, en2


class _Model:
    """Forces, mode ODEs and event functions for constant rotor speeds."""

    def __init__(self, eps, alpha, beta, nu1, nu2, phi1_0, phi2_0):
        self.eps = float(eps)
        self.alpha = float(alpha)
        self.beta = float(beta)
        self.nu = (float(nu1), float(nu2))
        self.phi_0 = (float(phi1_0), float(phi2_0))
        # forcing amplitudes eps*beta*nu_i^2 and normal-force modulation alpha*nu_i^2
        self._amp = tuple(self.eps * self.beta * w * w for w in self.nu)
        self._mod = tuple(self.alpha * w * w for w in self.nu)
        self._rhs_cache: dict = {}

    # -- forces --------------------------------------------------------------------------
    def force(self, i: int, t: float, y) -> tuple[float, float]:
        """``(f_i, eps*n_i)`` for body ``i`` (0 or 1) at time t and state y."""
        phase = self.phi_0[i] + self.nu[i] * t
        spring = y[1] - y[0] if i == 0 else y[0] - y[1]
        f = self._amp[i] * math.cos(phase) + spring
        en = self.eps * (1.0 - self._mod[i] * math.sin(phase))
        return f, en

    def coulomb_at_rest(self, i: int, t: float, y) -> int:
        """Mode of body i at rest (v_i = 0) by eq. (7): 0 (stick) or sgn f_i (depart)."""
        f, en = self.force(i, t, y)
        return 0 if abs(f) <= en else _sgn(f)

    # -- mode ODE -------------------------------------------------------------------------
    def rhs(self, modes: tuple[int, int]):
        if modes in self._rhs_cache:
            return self._rhs_cache[modes]
        m1, m2 = modes
        eps = self.eps
        a1, a2 = self._amp
        b1, b2 = self._mod
        nu1, nu2 = self.nu
        p10, p20 = self.phi_0

        def fun(t, y):
            x1, x2, v1, v2 = y.tolist()  # plain floats: much faster than numpy scalars
            acc1 = acc2 = 0.0
            if m1:
                p1 = p10 + nu1 * t
                acc1 = a1 * math.cos(p1) - x1 + x2 - eps * (1.0 - b1 * math.sin(p1)) * m1
            if m2:
                p2 = p20 + nu2 * t
                acc2 = a2 * math.cos(p2) + x1 - x2 - eps * (1.0 - b2 * math.sin(p2)) * m2
            return [v1 if m1 else 0.0, v2 if m2 else 0.0, acc1, acc2]

        self._rhs_cache[modes] = fun
        return fun

    # -- events ---------------------------------------------------------------------------
    def events(self, modes: tuple[int, int], t0: float, y0, limits=None):
        """Terminal event functions of a segment starting at ``(t0, y0)``, and their meaning.

        Returns ``(funcs, meta)`` with ``meta[j] = (body, kind, sign)``: kind ``"v"``, the
        velocity of a sliding body (direction ``sign``) reaches zero; kind ``"f"``, ``f_i`` of a
        stuck body reaches ``sign * eps n_i``.  Every function is >= 0 while the mode is valid
        and the event is its decrease through zero (``direction = -1``).

        A body that *departs from rest* at t0 (``v_i(t0) = 0``, mode != 0) has ``m v_i = 0`` at
        the segment start; brentq would return the bracket end t0 as the root if the velocity
        came back to zero within the first step.  For such a body the velocity function is
        divided by ``t - t0``: ``m v_i / (t - t0)``, whose value at t0 is the initial
        acceleration ``m a_i(t0) = |f_i| - eps n_i >= 0``, and which has the same zeros as
        ``v_i`` for t > t0.
        """
        funcs, meta = [], []
        for i, m in enumerate(modes):
            if m and y0[2 + i] != 0.0:

                def g_v(t, y, i=i, m=m):
                    return m * y[2 + i]

                funcs.append(g_v)
                meta.append((i, "v", m))
            elif m:
                f0, en0 = self.force(i, t0, y0)
                acc0 = m * (f0 - en0 * m)

                def g_dep(t, y, i=i, m=m, acc0=acc0):
                    dt = t - t0
                    return acc0 if dt <= 0.0 else m * y[2 + i] / dt

                funcs.append(g_dep)
                meta.append((i, "v", m))
            else:
                for s in (1, -1):

                    def g_f(t, y, i=i, s=s):
                        f, en = self.force(i, t, y)
                        return en - s * f

                    funcs.append(g_f)
                    meta.append((i, "f", s))
        if limits is not None:  # spring envelope on the deflection x2 - x1
            d_min, d_max = limits

            def g_low(t, y):
                return (y[1] - y[0]) - d_min

            def g_high(t, y):
                return d_max - (y[1] - y[0])

            funcs += [g_low, g_high]
            meta += [(-1, "d", -1), (-1, "d", 1)]
        for g in funcs:
            g.terminal = True
            g.direction = -1.0
        return funcs, meta


def _initial_modes(model: _Model, y, modes0) -> tuple[list[int], list[tuple]]:
    modes, events = [0, 0], []
    for i in range(2):
        v = y[2 + i]
        if v != 0.0:
            modes[i] = _sgn(v)
            if modes0 is not None and int(modes0[i]) != modes[i]:
                raise ValueError(f"mode0[{i}] = {modes0[i]} inconsistent with velocity {v}")
        else:
            modes[i] = model.coulomb_at_rest(i, 0.0, y)
            given = None if modes0 is None else int(modes0[i])
            if given is None or given == modes[i]:
                if modes[i]:  # departure from rest at t = 0, already part of the state
                    events.append((0.0, i + 1, "start"))
            else:  # the given mode is overruled by the Coulomb law: a switch at t = 0
                events.append((0.0, i + 1, "depart" if modes[i] else "stick"))
    return modes, events


def reference_simulate(
    eps: float,
    alpha: float,
    beta: float,
    nu1: float,
    nu2: float,
    phi1_0: float,
    phi2_0: float,
    t_eval,
    x0=(0.0, 0.0),
    v0=(0.0, 0.0),
    rtol: float = 1e-11,
    atol: float = 1e-12,
    *,
    max_step: float = 0.25,
    grid_step: float = 0.01,
    max_events: int | None = None,
    modes0=None,
    deflection_limits: tuple[float, float] | None = None,
) -> dict:
    """Integrate eqs. (6)-(8) with the full Coulomb law from t = 0 and sample at ``t_eval``.

    Parameters
    ----------
    eps, alpha, beta:
        Dimensionless parameters of eq. (5).
    nu1, nu2:
        Constant rotor speeds; ``phi_i(t) = phi_i_0 + nu_i t``.
    phi1_0, phi2_0:
        Rotor angles at t = 0.
    t_eval:
        Increasing sample times, ``t_eval[0] >= 0``.  The state (x0, v0) is given at t = 0.
    x0, v0:
        Initial positions and velocities of the two bodies.  A body with ``v = 0`` starts
        stuck or departs according to eq. (7).
    rtol, atol:
        Tolerances of DOP853 (``rtol <= 1e-10`` recommended).
    max_step:
        Largest integrator step (also bounds how long an event function can stay hidden
        between step end points).
    grid_step:
        Spacing h of the dense-output grid used to detect events missed between steps.  A
        dip of an event function below zero that falls between grid points has a depth of at
        most ``max|g''| h^2 / 8`` (~1e-5) and a duration below h, so missing it would change
        positions by ~1e-9 at most.
    max_events:
        Raise :class:`ReferenceSolverError` if more events occur (default ``1000 + 50 T``).
    modes0:
        Optional initial modes (e.g. from a state array).  For a moving body they must equal
        ``sgn v``; for a body at rest the Coulomb law decides, and if it overrules the given
        mode the change is recorded as a switch at t = 0 (``"depart"`` or ``"stick"``).
    deflection_limits:
        Optional ``(d_min, d_max)``: stop when ``x2 - x1`` reaches one of them (a start outside
        ``(d_min, d_max)`` stops at t = 0).

    Returns
    -------
    dict with numpy arrays ``t, x1, x2, v1, v2, X`` (float) and ``mode1, mode2`` (int, +1/-1
    sliding direction, 0 stuck) at ``t_eval``; ``events``: list of ``(time, body, kind)`` with
    body 1 or 2 and kind one of ``"start"`` (departure from rest at t = 0 that agrees with
    ``modes0``, i.e. not a switch), ``"stick"`` (velocity reached zero, body sticks),
    ``"reverse"`` (velocity reached zero, slides back), ``"pass"`` (velocity touched zero,
    keeps direction), ``"depart"`` (stuck body starts sliding);
    ``event_states``: ``(n_events, 4)`` state ``(x1, x2, v1, v2)`` at each event time *before*
    the Coulomb law was applied (so the event function can be evaluated there);
    ``event_modes``: the body's mode right after each event;
    ``final``: ``(x1, x2, v1, v2)`` at ``t_eval[-1]``; ``final_modes``; ``stuck_time``:
    time each body spent stuck in ``[0, t_eval[-1]]``; ``n_segments``; ``n_grid_events``
    (events found only by the grid check, normally 0); ``n_degenerate`` (departures whose
    direction had to be decided an instant later because force and friction limit were both
    at round-off level, e.g. zero normal force at alpha nu^2 = 1; normally 0);
    ``envelope_event`` (``"collision"``, ``"over_stretch"`` or None), ``envelope_time`` (or
    None) and ``n_valid`` (samples before the stop; later ones are NaN).
    """
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0:
        raise ValueError("t_eval must be a non-empty 1-D array")
    if t_eval[0] < 0.0 or np.any(np.diff(t_eval) < 0.0):
        raise ValueError("t_eval must be non-decreasing and start at >= 0")
    if rtol > 1e-10:
        raise ValueError("the reference solver is meant to run with rtol <= 1e-10")
    T = float(t_eval[-1])
    if max_events is None:
        max_events = int(1000 + 50 * T)

    model = _Model(eps, alpha, beta, nu1, nu2, phi1_0, phi2_0)
    y = np.array([x0[0], x0[1], v0[0], v0[1]], dtype=float)
    modes, events = _initial_modes(model, y, modes0)
    event_states = [y.copy() for _ in events]
    event_modes = [modes[b - 1] for _, b, _ in events]

    n = t_eval.size
    out = np.empty((4, n))
    out_modes = np.empty((2, n), dtype=np.int64)
    stuck_time = np.zeros(2)
    t = 0.0
    k = 0  # next sample index
    n_segments = 0
    n_grid_events = 0
    n_degenerate = 0
    stop_kind = None
    stop_time = None
    limits = None
    if deflection_limits is not None:
        limits = (float(deflection_limits[0]), float(deflection_limits[1]))
        if y[1] - y[0] <= limits[0]:
            stop_kind = "collision"
        elif y[1] - y[0] >= limits[1]:
            stop_kind = "over_stretch"
    if stop_kind is not None:  # outside the envelope from the start
        T, stop_time = 0.0, 0.0

    while True:
        n_segments += 1
        if len(events) > max_events:
            raise ReferenceSolverError(f"more than {max_events} events before t = {t}")
        mode_t = (modes[0], modes[1])
        if t >= T:
            te, status, hits, seg = T, 0, [], None
        else:
            departing = [modes[i] != 0 and y[2 + i] == 0.0 for i in range(2)]
            funcs, meta = model.events(mode_t, t, y, limits)
            span = T - t
            sol = solve_ivp(
                model.rhs(mode_t),
                (t, T),
                y,
                method="DOP853",
                rtol=rtol,
                atol=atol,
                events=funcs,
                dense_output=True,
                max_step=max_step,
                first_step=min(1e-3, max_step, span),
            )
            if sol.status == -1:
                raise ReferenceSolverError(f"solve_ivp failed at t = {t}: {sol.message}")
            seg = sol.sol
            te = float(sol.t[-1])
            status = sol.status
            hits = [meta[j] for j, tj in enumerate(sol.t_events) if tj.size]
            # Guard against events hidden between step end points.
            tm, mm = _grid_check(model, seg, funcs, meta, t, te, grid_step)
            if tm is not None:
                te, status, hits = tm, 1, [mm]
                n_grid_events += 1
            if status == 1 and not hits:
                raise ReferenceSolverError(f"terminal status without an event at t = {te}")
            envelope_hits = [h for h in hits if h[1] == "d"]
            if envelope_hits:  # the envelope wins over a switch at the same instant
                stop_kind = "collision" if envelope_hits[0][2] == -1 else "over_stretch"
                stop_time = te
                status = 0

        # Samples in [t, te) belong to this segment; at the end of the run include T itself.
        last = status == 0
        k_end = np.searchsorted(t_eval, te, side="right" if last else "left")
        if k_end > k:
            ts = t_eval[k:k_end]
            if seg is None:
                out[:, k:k_end] = y[:, None]
            else:
                out[:, k:k_end] = seg(ts)
            for i in range(2):
                if modes[i] == 0:  # stuck bodies are exactly at rest
                    out[i, k:k_end] = y[i]
                    out[2 + i, k:k_end] = 0.0
            out_modes[:, k:k_end] = np.array(modes)[:, None]
            k = k_end
        for i in range(2):
            if modes[i] == 0:
                stuck_time[i] += te - t

        if last:
            if seg is not None:
                y_end = np.asarray(seg(te), dtype=float)
                for i in range(2):
                    if modes[i] == 0:
                        y_end[i], y_end[2 + i] = y[i], 0.0
                y = y_end
            break

        # --- resolve the event(s) at te by the Coulomb law ---------------------------------
        y_seg = np.asarray(seg(te), dtype=float)
        for i in range(2):
            if modes[i] == 0:  # stuck bodies are exactly where they were
                y_seg[i], y_seg[2 + i] = y[i], 0.0
        y = y_seg.copy()
        n_before = len(events)
        done = set()
        for i, kind, s in hits:
            if i in done:
                continue
            done.add(i)
            if kind == "v":
                y[2 + i] = 0.0
                new = model.coulomb_at_rest(i, te, y)
                if departing[i] and te - t <= _ZERO_PROGRESS * max(1.0, abs(t)):
                    # The body departed at t and its velocity came back to zero at once:
                    # |f_i| and eps n_i were both at round-off level at t (e.g. n_i = 0 at
                    # alpha nu^2 = 1), so the law at t is ill-conditioned and would repeat
                    # itself forever.  Decide by the law an instant later instead (the
                    # positions do not change in between).
                    new = model.coulomb_at_rest(i, te + _NUDGE, y)
                    n_degenerate += 1
                    if new == modes[i]:
                        raise ReferenceSolverError(f"cannot resolve the contact of body {i + 1} at t = {te}")
                events.append((te, i + 1, _velocity_zero_kind(modes[i], new)))
                modes[i] = new
            else:
                modes[i] = s  # |f_i| reached eps n_i: slide in direction sgn f_i
                events.append((te, i + 1, "depart"))
        for i in range(2):  # consistency of the bodies that did not trigger
            if i in done:
                continue
            if modes[i] == 0:
                f, en = model.force(i, te, y)
                if abs(f) > en:
                    modes[i] = _sgn(f)
                    events.append((te, i + 1, "depart"))
            elif modes[i] * y[2 + i] < 0.0:
                y[2 + i] = 0.0
                new = model.coulomb_at_rest(i, te, y)
                events.append((te, i + 1, _velocity_zero_kind(modes[i], new)))
                modes[i] = new
        event_states.extend([y_seg] * (len(events) - n_before))
        event_modes.extend(modes[b - 1] for _, b, _ in events[n_before:])  # <= 1 per body
        t = te

    n_valid = k
    out[:, k:] = np.nan
    out_modes[:, k:] = 0
    x1, x2, v1, v2 = out
    return {
        "t": t_eval.copy(),
        "x1": x1,
        "x2": x2,
        "v1": v1,
        "v2": v2,
        "X": 0.5 * (x1 + x2),
        "mode1": out_modes[0],
        "mode2": out_modes[1],
        "events": events,
        "event_states": np.array(event_states).reshape(-1, 4),
        "event_modes": np.array(event_modes, dtype=np.int64),
        "final": y.copy(),
        "final_modes": (modes[0], modes[1]),
        "stuck_time": stuck_time,
        "n_segments": n_segments,
        "n_grid_events": n_grid_events,
        "n_degenerate": n_degenerate,
        "envelope_event": stop_kind,
        "envelope_time": stop_time,
        "n_valid": n_valid,
    }


def _velocity_zero_kind(old: int, new: int) -> str:
    if new == 0:
        return "stick"
    return "pass" if new == old else "reverse"


def _grid_check(model: _Model, seg, funcs, meta, t0: float, t1: float, h: float):
    """First zero crossing of an event function missed by solve_ivp, found on a grid.

    The segment's dense output is sampled every ``h`` in (t0, t1); if an event function is
    negative (beyond a 1e-13 margin) somewhere, its first crossing is located by brentq in
    the grid interval before and returned as ``(time, meta)``; otherwise ``(None, None)``.
    """
    if t1 - t0 <= 2 * h:
        return None, None
    grid = np.arange(t0 + h, t1 - 0.5 * h, h)
    Y = seg(grid)
    f1, f2, en1, en2 = body_forces(
        model.eps, model.alpha, model.beta, model.nu, model.phi_0, grid, Y[0], Y[1]
    )
    first_t, first_meta = None, None
    for g_fun, mt in zip(funcs, meta, strict=True):
        i, kind, s = mt
        if kind == "v":
            g = s * Y[2 + i]
        elif kind == "d":
            g = g_fun(grid, Y)
        else:
            g = (en1 - s * f1) if i == 0 else (en2 - s * f2)
        bad = np.nonzero(g < -_GRID_MARGIN)[0]
        if bad.size == 0:
            continue
        j = bad[0]
        lo = t0 if j == 0 else grid[j - 1]
        hi = grid[j]
        if g_fun(lo, seg(lo)) < 0.0:  # already violated at the bracket start
            root = lo
        else:
            root = brentq(
                lambda tt, g_fun=g_fun: g_fun(tt, seg(tt)), lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps
            )
        if first_t is None or root < first_t:
            first_t, first_meta = root, mt
    return first_t, first_meta


def reference_advance(
    eps: float,
    alpha: float,
    beta: float,
    state,
    speeds,
    durations,
    n_samples: int = 0,
    deflection_limits: tuple[float, float] | None = None,
    **kwargs,
) -> dict:
    """Piecewise-constant rotor speeds: chain :func:`reference_simulate` over pieces.

    Parameters
    ----------
    state:
        ``[x1, x2, v1, v2, phi1, phi2, mode1, mode2]`` (the core's state layout).
    speeds:
        ``(K, 2)`` rotor speeds ``(nu1, nu2)`` of the K pieces.
    durations:
        ``(K,)`` durations of the pieces.
    n_samples:
        If > 0, also return ``samples``: a dict of concatenated trajectories sampled with
        ``n_samples`` points per piece (end points included), with a global time axis.
    deflection_limits:
        Optional ``(d_min, d_max)`` of ``x2 - x1``: stop at the first crossing (see
        :func:`reference_simulate`); then ``state`` is the state at contact and the mean
        velocity and stuck fractions refer to ``[0, envelope_time]``.

    Returns
    -------
    dict with ``state`` (final state, same layout; angles continuous, not wrapped),
    ``mean_velocity`` ((X_end - X_0) / total duration), ``stuck_fraction`` (2,),
    ``events`` (global times), ``envelope_event`` / ``envelope_time`` (global; None if not
    hit) and optionally ``samples``.
    """
    s = np.asarray(state, dtype=float).copy()
    speeds = np.atleast_2d(np.asarray(speeds, dtype=float))
    durations = np.atleast_1d(np.asarray(durations, dtype=float))
    if speeds.shape != (durations.size, 2):
        raise ValueError("speeds must have shape (K, 2) matching durations (K,)")
    X0 = 0.5 * (s[0] + s[1])
    t_start = 0.0
    stuck = np.zeros(2)
    events = []
    pieces = []
    hit, hit_time = None, None
    for (w1, w2), d in zip(speeds, durations, strict=True):
        te = np.linspace(0.0, d, n_samples) if n_samples > 0 else np.array([d])
        res = reference_simulate(
            eps,
            alpha,
            beta,
            w1,
            w2,
            s[4],
            s[5],
            te,
            x0=(s[0], s[1]),
            v0=(s[2], s[3]),
            modes0=(s[6], s[7]),
            deflection_limits=deflection_limits,
            **kwargs,
        )
        x1, x2, v1, v2 = res["final"]
        if res["envelope_event"] is not None:
            hit, d = res["envelope_event"], res["envelope_time"]
            hit_time = t_start + d
        s = np.array([x1, x2, v1, v2, s[4] + w1 * d, s[5] + w2 * d, *res["final_modes"]])
        stuck += res["stuck_time"]
        events.extend((t_start + ev_t, b, kind) for ev_t, b, kind in res["events"])
        if n_samples > 0:
            piece = {key: res[key] for key in ("x1", "x2", "v1", "v2", "X", "mode1", "mode2")}
            piece["t"] = t_start + res["t"]
            pieces.append(piece)
        t_start += d
        if hit is not None:
            break
    total = float(durations.sum()) if hit is None else hit_time
    result = {
        "state": s,
        "mean_velocity": (0.5 * (s[0] + s[1]) - X0) / total if total > 0.0 else 0.0,
        "stuck_fraction": stuck / total if total > 0.0 else np.zeros(2),
        "events": events,
        "envelope_event": hit,
        "envelope_time": hit_time,
    }
    if n_samples > 0:
        result["samples"] = {key: np.concatenate([p[key] for p in pieces]) for key in pieces[0]}
    return result
