"""The data contract of the exact core: state slots, status codes, ``out`` slots, budgets.

A state is a float64 array of length :data:`STATE_SIZE`::

    index  0    1    2    3    4     5     6      7
           x1   x2   v1   v2   phi1  phi2  mode1  mode2

``mode_i`` is the contact mode of body i (``+1``/``-1`` sliding forwards/backwards, ``0``
stuck).  :func:`~vibrobot_env.dynamics.advance_in_place` writes its results into a float64
array ``out`` of length :data:`OUT_SIZE`, read by the ``OUT_*`` slot names below.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

STATE_SIZE = 8
X1, X2, V1, V2, PHI1, PHI2, MODE1, MODE2 = range(STATE_SIZE)

#: Status codes (``out[OUT_STATUS]``).
STATUS_OK = 0
STATUS_TOO_MANY_SWITCHES = 1
STATUS_DEGENERATE = 2

#: Slots of the ``out`` array of :func:`~vibrobot_env.dynamics.advance_in_place`: status
#: (``STATUS_*``), mean velocity of the centre over the interval, spring amplitude at its end,
#: fraction of the interval each body spent stuck, number of stick/slip switches, the spring
#: envelope event (``ENVELOPE_*``) and its time since the call's start (0 if none).  When the
#: envelope is hit, "the interval" is the one up to the event.
OUT_STATUS = 0
OUT_MEAN_VELOCITY = 1
OUT_AMPLITUDE = 2
OUT_STUCK1 = 3
OUT_STUCK2 = 4
OUT_N_SWITCHES = 5
OUT_ENVELOPE_EVENT = 6
OUT_EVENT_TIME = 7
OUT_SIZE = 8

#: Spring envelope events (``out[OUT_ENVELOPE_EVENT]``): none; collision, the deflection
#: ``x2 - x1`` reached its lower limit (the bodies meet); over-stretch, it reached its upper
#: limit (the end of the spring's linear range).
ENVELOPE_NONE = 0
ENVELOPE_COLLISION = 1
ENVELOPE_OVER_STRETCH = 2

TWO_PI = 2.0 * math.pi


@nb.njit(cache=True)
def switch_budget(duration):
    """Largest number of stick/slip switches one call over ``duration`` may make before it is
    declared Zeno-like: ``10_000 + 1_000 * ceil(duration)`` (steady motion at the prototype
    makes about one switch per time unit)."""
    return 10_000 + 1_000 * int(math.ceil(duration))


@nb.njit(cache=True)
def fold_phase_shift(shift):
    """Phase shift ``phi2 - phi1`` [rad] folded to ``[0, pi]``.

    ``2 pi``-periodic, and ``phi0`` and ``2 pi - phi0`` are the same motion with the bodies
    relabelled.  Works on a float or on a float64 array (compiled; also callable from Python).
    """
    c = shift % TWO_PI
    return np.minimum(c, TWO_PI - c)
