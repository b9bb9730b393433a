"""Building and checking states of the exact core (layout in :mod:`~vibrobot_env.dynamics.layout`)."""

from __future__ import annotations

import numpy as np

from vibrobot_env.dynamics.events import resolve_start
from vibrobot_env.dynamics.layout import MODE1, STATE_SIZE, V1, V2
from vibrobot_env.dynamics.segments import amplitude
from vibrobot_env.params import VibroParams, check_phase_shift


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
    resolve_start(
        state, float(rotor_speeds[0]), float(rotor_speeds[1]), params.eps, params.alpha, params.beta
    )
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
    check_states(arr[None, :], name)
    return arr


def check_states(states: np.ndarray, name: str) -> None:
    bad = ~np.isfinite(states).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be finite; row {i} is {states[i].tolist()}")
    modes = states[:, MODE1:]
    if not np.isin(modes, (-1.0, 0.0, 1.0)).all():
        i = int(np.flatnonzero(~np.isin(modes, (-1.0, 0.0, 1.0)).all(axis=1))[0])
        raise ValueError(f"{name} modes must be -1, 0 or +1; row {i} has {modes[i].tolist()}")
    vel = states[:, V1 : V2 + 1]
    inconsistent = (vel != 0.0) & (np.sign(vel) != modes)
    if inconsistent.any():
        i = int(np.flatnonzero(inconsistent.any(axis=1))[0])
        raise ValueError(
            f"{name} row {i}: a moving body's mode must be sgn(v); got v = {vel[i].tolist()}, "
            f"mode = {modes[i].tolist()} (use make_state to derive modes)"
        )


def amplitude_of(state: np.ndarray, rotor_speed: float) -> float:
    """Amplitude of the half deflection ``(x2 - x1)/2`` in a state, at the given rotor speed."""
    return float(amplitude(np.asarray(state, dtype=np.float64), float(rotor_speed)))
