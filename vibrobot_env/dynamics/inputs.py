"""Checking the arguments of the public entries of the exact core.

:func:`~vibrobot_env.dynamics.simulate`, :func:`~vibrobot_env.dynamics.advance`,
:func:`~vibrobot_env.dynamics.advance_batch`, :func:`~vibrobot_env.dynamics.make_state`,
:func:`~vibrobot_env.dynamics.rest_state` and :func:`~vibrobot_env.dynamics.check_state` check
their arguments with the functions below, and every refusal names the argument and the
offending value.  The rules:

* ``params`` is a :class:`~vibrobot_env.params.VibroParams` (anything else: ``TypeError``).
* A number is a real number of any numeric type (Python or numpy integers and floats, 0-d
  arrays of them).  Bools, strings, complex numbers and other objects are refused with
  :class:`InputTypeError`; NaN and infinities with ``ValueError``.
* An array is anything ``numpy`` reads as a rectangular array of real numbers; bool, complex,
  string and object arrays of non-numbers, and ragged nestings, are refused with
  :class:`InputTypeError`.
* Rotor angles (``phi0``, ``phi1``, ``phi2`` and the angle slots of a state) must satisfy
  ``|angle| <= PHASE_LIMIT`` (``1e6`` rad).  The integrator adds ``nu * tau`` to the angles and
  reduces them modulo the double ``2 pi`` (``fmod``, exact) only at the end of each piece.
  Beyond about ``1e6`` rad that does not work: the spacing of doubles there (``1.2e-10`` rad at
  ``1e6``, ``16`` rad at ``1e17``) swallows the increments, and ``fmod`` by the rounded
  ``2 pi`` (off by ``2.4e-16``) shifts the physical angle by ``|angle| * 4e-17`` rad (``4`` rad at
  ``1e17``).  Such an angle carries no accurate phase, so it is refused rather than reduced;
  reduce it yourself, from a representation that still holds the phase.  Every accepted angle
  is used exactly as before (no reduction on entry), so results are unchanged bit for bit.
  What an accepted large angle costs (measured, prototype, 100 time units): from
  ``phi0 = 1e6`` the positions agree with those from ``fmod(1e6, 2 pi)`` to ``1e-8`` and the
  switch times to ``1e-9`` (``3e-12`` and ``2e-13`` from ``1e3``).  A long :func:`simulate` run
  carries its own angles up to ``nu * t`` in the same way, so ``1e6`` is also the size the
  integrator already works with in a run of ``7e5`` time units.
* Durations are finite and ``>= 0``, and one call covers at most ``MAX_DURATION`` (``1e12``)
  time units in total: beyond ``~1e15`` the double time no longer advances by a segment and
  the switch budget (:func:`~vibrobot_env.dynamics.switch_budget`) overflows, and at the
  prototype's speed ``1e12`` time units already take about a week to integrate.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from vibrobot_env.params import VibroParams, check_detuning_sign

__all__ = [
    "MAX_DURATION",
    "PHASE_LIMIT",
    "InputTypeError",
    "angle_message",
    "check_angle",
    "check_number",
    "check_params",
    "check_sign",
    "describe",
    "is_real_scalar",
    "real_array",
]

#: Largest accepted ``|angle|`` of a rotor [rad] (see the module docstring).
PHASE_LIMIT = 1e6
#: Largest total duration of one call [dimensionless time] (see the module docstring).
MAX_DURATION = 1e12


class InputTypeError(TypeError, ValueError):
    """An argument of a public entry has the wrong type (e.g. a bool or a string for a number).

    A ``TypeError``, and also a ``ValueError`` because these entries refused some wrong types
    with ``ValueError`` before, and callers catch that.
    """


def describe(value: Any, limit: int = 80) -> str:
    """``repr(value)`` cut to about ``limit`` characters, with its type: for error messages."""
    text = repr(value)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return f"{text} ({type(value).__name__})"


def is_real_scalar(value: Any) -> bool:
    """Whether ``value`` is a real number that is not a bool (Python or numpy types)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_params(params: Any, name: str = "params") -> VibroParams:
    """Return ``params`` if it is a :class:`VibroParams`, else raise ``TypeError`` naming it."""
    if not isinstance(params, VibroParams):
        raise InputTypeError(f"{name} must be a VibroParams, got {describe(params)}")
    return params


def check_number(value: Any, name: str) -> float:
    """Return ``value`` as a finite float; refuse non-real types (bools too) and NaN/inf."""
    scalar = value[()] if isinstance(value, np.ndarray) and value.ndim == 0 else value
    if not is_real_scalar(scalar):
        raise InputTypeError(f"{name} must be a real number, got {describe(value)}")
    try:
        number = float(scalar)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def check_angle(value: Any, name: str) -> float:
    """:func:`check_number` and ``|value| <= PHASE_LIMIT`` [rad]; the value is not reduced."""
    angle = check_number(value, name)
    if abs(angle) > PHASE_LIMIT:
        raise ValueError(angle_message(name, angle))
    return angle


def angle_message(name: str, angle: float) -> str:
    """The refusal of an angle beyond :data:`PHASE_LIMIT` (shared with the state checks)."""
    return (
        f"{name} = {angle!r} rad is too large to reduce modulo 2 pi accurately: |angle| must "
        f"be <= {PHASE_LIMIT:g} rad (doubles near it are {math.ulp(angle):.3g} rad "
        "apart); reduce the angle before passing it"
    )


def check_sign(value: Any, name: str = "detuning_sign") -> int:
    """The detuning sign as the int +1 or -1; bools and other values are refused naming it."""
    if isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{name} must be +1 or -1, got {describe(value)}")
    return check_detuning_sign(value)


def real_array(value: Any, name: str) -> np.ndarray:
    """A new float64 array of ``value``, which must be a rectangular array of real numbers."""
    try:
        arr = np.asarray(value)
    except (ValueError, TypeError):
        raise InputTypeError(
            f"{name} must be a rectangular array of real numbers, got {describe(value)}"
        ) from None
    kind = arr.dtype.kind
    if kind == "O" and all(is_real_scalar(v) for v in arr.flat):
        arr = arr.astype(np.float64)
    elif kind not in "iuf":
        what = {"b": "bools", "c": "complex numbers", "U": "strings", "S": "bytes", "O": "non-numbers"}.get(
            kind, f"dtype {arr.dtype}"
        )
        raise InputTypeError(f"{name} must be real numbers, got {what}: {describe(value)}")
    return np.array(arr, dtype=np.float64)
