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

Package layout
--------------
:mod:`.state_layout` (state and ``out`` slots, status codes, :func:`switch_budget`,
:func:`fold_phase_shift`), :mod:`.segments` (closed-form segments), :mod:`.events` (event
location and the Coulomb decisions), :mod:`.integrator` (the compiled integrator and its entry
:func:`advance_in_place`), :mod:`.states` (building and checking states), :mod:`.envelope`
(:class:`SpringEnvelope`), :mod:`.inputs` (the argument checks of the public entries,
:data:`PHASE_LIMIT`, :data:`MAX_DURATION`, :class:`InputTypeError`), :mod:`.api`
(:func:`simulate`, :func:`advance`, :func:`advance_batch` and their result types).

Input
-----
Every public entry (``simulate``, ``advance``, ``advance_batch``, ``make_state``,
``rest_state``, ``check_state``) refuses bad arguments with an error naming the argument and
the value: a ``params`` that is not a :class:`~vibrobot_env.params.VibroParams`, bools,
strings or other non-numbers where numbers go (:class:`InputTypeError`, a ``TypeError`` and a
``ValueError``), NaN or infinite values, wrong shapes, negative durations, calls longer than
``MAX_DURATION`` = 1e12 time units, and rotor angles beyond ``PHASE_LIMIT`` = 1e6 rad, which
cannot be reduced modulo 2 pi accurately (they are refused, not reduced: every accepted
angle is used exactly as given, see :mod:`.inputs`).

Note for developers: numba's on-disk cache (``cache=True``) keys a compiled function on its
own file only, so after editing one module of this package the cached callers in the other
modules may still hold the old code.  Delete ``vibrobot_env/dynamics/__pycache__/*.nb[ic]``
after such an edit (an installed package is not affected).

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
A call may perform at most :func:`switch_budget` ``(duration) = 10_000 + 1_000 * ceil(duration)``
switches (steady motion at the prototype makes about one per time unit).  Exceeding the bound
raises :class:`SwitchAccumulationError` rather than hanging; the state is not modified.  The
bound is only a bound: :func:`simulate` logs every switch in a buffer that the integrator
doubles when it is full, so its memory follows the switches made, not the bound.

Spring envelope (optional)
--------------------------
``simulate``, ``advance`` and ``advance_batch`` accept ``envelope=SpringEnvelope(rest_length,
max_stretch)``: the deflection ``d = x2 - x1`` reaching ``-rest_length`` (the bodies collide)
or ``+max_stretch`` (the spring leaves its linear range) ends the integration at that instant.
After a segment's switch is found, ``d`` (whose closed form has no quadratic part) is searched
on the same segment with the same safeguarded steps (bound on ``|d''|``) and Newton finish, so
the crossing is located like a switch, and a segment whose range stays clear of both limits
is skipped.  The switch search itself is unchanged, so every result that does not hit the
envelope is bit-identical to the result without it; without an envelope nothing changes.
Results say whether and when it was hit (``Trajectory.event``/``event_time``,
``StepResult.envelope_event``/``event_time``, ``out[OUT_ENVELOPE_EVENT]``/``out[OUT_EVENT_TIME]``).
"""

from vibrobot_env.dynamics.api import (
    BatchStepResult,
    StepResult,
    SwitchAccumulationError,
    Trajectory,
    advance,
    advance_batch,
    simulate,
)
from vibrobot_env.dynamics.envelope import (
    ENVELOPE_EVENTS,
    SpringEnvelope,
    deflection_limits,
    envelope_event_name,
)
from vibrobot_env.dynamics.inputs import MAX_DURATION, PHASE_LIMIT, InputTypeError
from vibrobot_env.dynamics.integrator import advance_in_place, advance_many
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
    OUT_SIZE,
    OUT_STATUS,
    OUT_STUCK1,
    OUT_STUCK2,
    PHI1,
    PHI2,
    STATE_SIZE,
    STATUS_DEGENERATE,
    STATUS_OK,
    STATUS_TOO_MANY_SWITCHES,
    V1,
    V2,
    X1,
    X2,
    fold_phase_shift,
    switch_budget,
)
from vibrobot_env.dynamics.states import (
    amplitude_of,
    check_state,
    check_states,
    make_state,
    rest_state,
)

__all__ = [
    "ENVELOPE_COLLISION",
    "ENVELOPE_EVENTS",
    "ENVELOPE_NONE",
    "ENVELOPE_OVER_STRETCH",
    "MAX_DURATION",
    "MODE1",
    "MODE2",
    "OUT_AMPLITUDE",
    "OUT_ENVELOPE_EVENT",
    "OUT_EVENT_TIME",
    "OUT_MEAN_VELOCITY",
    "OUT_N_SWITCHES",
    "OUT_SIZE",
    "OUT_STATUS",
    "OUT_STUCK1",
    "OUT_STUCK2",
    "PHASE_LIMIT",
    "PHI1",
    "PHI2",
    "STATE_SIZE",
    "STATUS_DEGENERATE",
    "STATUS_OK",
    "STATUS_TOO_MANY_SWITCHES",
    "V1",
    "V2",
    "X1",
    "X2",
    "BatchStepResult",
    "InputTypeError",
    "SpringEnvelope",
    "StepResult",
    "SwitchAccumulationError",
    "Trajectory",
    "advance",
    "advance_batch",
    "advance_in_place",
    "advance_many",
    "amplitude_of",
    "check_state",
    "check_states",
    "deflection_limits",
    "envelope_event_name",
    "fold_phase_shift",
    "make_state",
    "rest_state",
    "simulate",
    "switch_budget",
]
