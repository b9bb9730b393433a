"""Building and checking states of the exact core (layout in :mod:`~vibrobot_env.dynamics.state_layout`)."""

from __future__ import annotations

import numpy as np

from vibrobot_env.dynamics.events import resolve_start
from vibrobot_env.dynamics.inputs import (
    PHASE_LIMIT,
    angle_message,
    check_angle,
    check_number,
    check_params,
    check_sign,
    real_array,
)
from vibrobot_env.dynamics.segments import amplitude
from vibrobot_env.dynamics.state_layout import MODE1, PHI1, PHI2, STATE_SIZE, V1, V2
from vibrobot_env.params import VibroParams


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
    default is the nominal speed ``sqrt(2) + eps delta``.  They must be legal rotor speeds
    (:meth:`VibroParams.check_rotor_speed`).  Positions and velocities must be finite real
    numbers and the angles within ``PHASE_LIMIT`` (:mod:`~vibrobot_env.dynamics.inputs`).
    """
    check_params(params)
    values = [check_number(value, name) for name, value in (("x1", x1), ("x2", x2), ("v1", v1), ("v2", v2))]
    values += [check_angle(phi1, "phi1"), check_angle(phi2, "phi2")]
    if rotor_speeds is None:
        nu = params.rotor_speed(+1)
        speeds = np.array([nu, nu])
    else:
        speeds = real_array(rotor_speeds, "rotor_speeds")
        if speeds.shape != (2,):
            raise ValueError(f"rotor_speeds must be (nu1, nu2), got shape {speeds.shape}")
        for b in range(2):
            params.check_rotor_speed(speeds[b], f"rotor_speeds[{b}]")
    state = np.array([*values, 0.0, 0.0], dtype=np.float64)
    for b in range(2):
        state[MODE1 + b] = np.sign(state[V1 + b])
    resolve_start(state, float(speeds[0]), float(speeds[1]), params.eps, params.alpha, params.beta)
    return state


def rest_state(params: VibroParams, phi0: float = 0.0, detuning_sign: int = 1) -> np.ndarray:
    """Rest at the origin with ``phi1 = 0`` and ``phi2 = phi0``, as in eq. (6)."""
    check_params(params)
    phi0 = check_angle(phi0, "phi0")
    nu = params.rotor_speed(check_sign(detuning_sign))
    return make_state(params, phi1=0.0, phi2=phi0, rotor_speeds=(nu, nu))


def check_state(state: object, name: str = "state") -> np.ndarray:
    """Validate a single state (shape (8,), real, finite, angles within ``PHASE_LIMIT``,
    consistent modes); return a float64 copy."""
    arr = real_array(state, name)
    if arr.shape != (STATE_SIZE,):
        raise ValueError(f"{name} must have shape ({STATE_SIZE},), got {arr.shape}")
    check_states(arr[None, :], name)
    return arr


def check_states(states: np.ndarray, name: str) -> None:
    """Validate the rows of a float64 array of states (N, 8) as :func:`check_state` does."""
    bad = ~np.isfinite(states).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(f"{name} must be finite; row {i} is {states[i].tolist()}")
    angles = states[:, PHI1 : PHI2 + 1]
    big = np.abs(angles) > PHASE_LIMIT
    if big.any():
        i, b = (int(k) for k in np.argwhere(big)[0])
        raise ValueError(angle_message(f"{name} row {i}: phi{b + 1}", float(angles[i, b])))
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
