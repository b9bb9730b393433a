"""The paper's averaged (first-order Bogoliubov-Mitropolskii) theory of the robot.

Everything here is dimensionless, in the variables of eq. (5) (lengths in units of the rotor
eccentricity ``l``, time in units of ``sqrt((M + m) / c)``, see :mod:`vibrobot_env.params`).

Slow variables (eqs. 12, 18)
----------------------------
With the fast phase ``phi`` of the spring mode (frequency sqrt(2))::

    x1 = X - a cos(phi),  x2 = X + a cos(phi),  V = dX/dt,
    xi_i = phi_i - phi,   psi = (xi_1 + xi_2) / 2,  chi = (xi_2 - xi_1) / 2,

so ``V`` is the velocity of the midpoint ``X`` (the robot's average velocity), ``a >= 0`` the
amplitude of the bodies' relative oscillation (``x2 - x1 = 2 a cos(phi)``), ``psi`` the phase
of the spring mode relative to the mean rotor phase, and ``chi`` half the rotor phase
difference (``chi = phi0 / 2`` for equal rotor speeds, eq. 23).  Body velocities are
``dx1/dt = V + sqrt(2) a sin(phi)`` and ``dx2/dt = V - sqrt(2) a sin(phi)``, and the ratio
``u = V / (sqrt(2) a)`` (eq. 24) tells whether both bodies reverse direction during a period
(``|u| < 1``) or both slide the same way all period (``|u| > 1``).

The averaged equations (14)-(17) / (19)-(22), as implemented
-------------------------------------------------------------
With ``p = arcsin(u_c)``, ``w = sqrt(1 - u_c^2)`` and ``u_c = clip(u, -1, 1)``::

    V'   = -(2 eps / pi) [p - 2 alpha sin(chi) sin(psi) w]
    a'   = -(eps / (sqrt(2) pi)) [2 w - pi beta sin(chi) cos(psi)
                                   - 2 alpha sin(chi) sin(psi) (p - u_c w)]
    psi' =  (eps / (sqrt(2) pi a)) [-pi beta sin(chi) sin(psi)
                                   + 2 alpha sin(chi) cos(psi) (p + u_c w)]
            + eps (Delta_1 + Delta_2) / 2
    chi' =  eps (Delta_2 - Delta_1) / 2

The clip reproduces the three branches of the paper exactly: for ``|u| >= 1`` it gives
``V' = -eps sgn(u)`` and the outer-branch formulas (re-derived in ``docs/averaged_model.md``),
and the right-hand side is continuous across ``|u| = 1``.  It is singular at ``a = 0``
(``psi'`` has ``1/a``), the usual polar-coordinate singularity of an oscillation amplitude.

Where this differs from the printed paper
-----------------------------------------
The printed (13), (16)-(17), (19)-(21) and (29) contain typesetting errors; every formula here
was re-derived from (6) (errata 1-9, the steady-state discussion and the limits of the theory
are in ``docs/averaged_model.md``).  In short: (19) has ``sqrt(1-u^2)`` on the alpha term only,
(20)'s outer branches are swapped, (21) is rewritten from (16)-(17) with (18), and (29) is
used in the derived form of :func:`~vibrobot_env.averaged_steady.amplitude_from_u`.

Modules: :mod:`vibrobot_env.averaged_ode` (the ODE (19)-(22) and its integration),
:mod:`vibrobot_env.averaged_steady` (closed forms (25)-(35), steady states), and this module
(the cached steady branch and its inverses); all public names are re-exported here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.averaged_ode import (
    DEFAULT_START_AMPLITUDE,
    AveragedTrajectory,
    averaged_jacobian,
    averaged_rhs,
    averaged_rhs_cartesian,
    integrate_averaged,
)
from vibrobot_env.averaged_steady import (
    SCAN_POINTS,
    ApproximateSteadyState,
    SteadyState,
    amplitude_from_u,
    approximate_steady_state,
    gamma_squared_from_u,
    make_steady_state,
    min_forcing_gamma,
    psi_from_u,
    steady_state,
    steady_state_residuals,
    steady_states,
)
from vibrobot_env.controls import Controls
from vibrobot_env.params import VibroParams, check_detuning_sign

__all__ = [
    "DEFAULT_START_AMPLITUDE",
    "ApproximateSteadyState",
    "AveragedTrajectory",
    "Controls",
    "SteadyState",
    "amplitude_from_u",
    "approximate_steady_state",
    "averaged_jacobian",
    "averaged_rhs",
    "averaged_rhs_cartesian",
    "controls_for_velocity",
    "gamma_squared_from_u",
    "integrate_averaged",
    "max_velocity",
    "min_forcing_gamma",
    "psi_from_u",
    "steady_state",
    "steady_state_residuals",
    "steady_states",
    "steady_velocity",
]

SQRT2 = math.sqrt(2.0)
PI = math.pi

#: Number of u-grid points of the cached steady branch used by the vectorized inverses.
_BRANCH_POINTS = 4097


# ====================================================== the steady branch, cached per params
@dataclass(frozen=True)
class _Branch:
    """The stable steady branch for Delta = +delta, tabulated on ``u in [0, u_max]``."""

    u: NDArray[np.float64]
    gamma: NDArray[np.float64]
    speed: NDArray[np.float64]  # |V| along the branch
    direction: int  # sign of V for detuning_sign = +1
    gamma_min: float
    u_max: float  # u at gamma = 1 (phi0 = pi)
    v_max: float
    problem: str | None  # why the branch cannot be inverted, or None


def _speed_from_u(u: NDArray[np.float64], params: VibroParams) -> NDArray[np.float64]:
    return np.abs(SQRT2 * u * amplitude_from_u(u, params, params.delta))


@lru_cache(maxsize=64)
def _branch(params: VibroParams) -> _Branch:
    from scipy.optimize import brentq  # on first use (keeps ``import vibrobot_env`` fast)

    theta = np.linspace(0.0, 0.5 * PI, SCAN_POINTS)[:-1]
    scan_u = np.sin(theta)
    scan_g2 = gamma_squared_from_u(scan_u, params)
    gamma_min = min_forcing_gamma(params)
    problem: str | None = None
    if not np.all(np.diff(scan_g2) > 0.0):
        problem = (
            "eq. (28) is not monotone in u for these parameters (several steady states per "
            "phi0); the inverse is only implemented for a single branch"
        )
    u_max = (
        brentq(lambda x: float(gamma_squared_from_u(x, params)) - 1.0, 0.0, scan_u[-1])
        if (scan_g2[0] < 1.0 < scan_g2[-1])
        else math.nan
    )
    if not math.isfinite(u_max):
        problem = (
            f"no steady state exists even at phi0 = pi (the smallest |sin(phi0/2)| with a "
            f"steady state is {gamma_min:.6g})"
        )
        u = np.zeros(1)
        return _Branch(u, np.sqrt(scan_g2[:1]), np.zeros(1), 1, gamma_min, 0.0, 0.0, problem)
    u = u_max * np.sin(np.linspace(0.0, 0.5 * PI, _BRANCH_POINTS))  # dense near u_max
    u[-1] = u_max
    gamma = np.sqrt(np.minimum(gamma_squared_from_u(u, params), 1.0))
    a_signed = amplitude_from_u(u[1:], params, params.delta)
    direction = 1 if a_signed[-1] > 0 else -1
    speed = _speed_from_u(u, params)
    if problem is None and not np.all(direction * a_signed > 0.0):
        problem = "the steady velocity changes sign along the branch"
    if problem is None and not np.all(np.diff(speed) > 0.0):
        problem = "the steady speed is not monotone in phi0 for these parameters"
    if problem is None:
        for uk in u[1 :: max(1, (_BRANCH_POINTS - 1) // 64)]:
            g = float(math.sqrt(min(float(gamma_squared_from_u(uk, params)), 1.0)))
            phi = 2.0 * math.asin(g)
            st = make_steady_state(direction * float(uk), params, phi, g, params.delta)
            if not st.stable:
                problem = f"the steady branch is unstable at phi0 = {phi:.6g}"
                break
    return _Branch(u, gamma, speed, direction, gamma_min, u_max, float(speed[-1]), problem)


def _invert_monotone(
    x_table: NDArray[np.float64],
    y_table: NDArray[np.float64],
    y: NDArray[np.float64],
    func: object,
) -> NDArray[np.float64]:
    """Solve ``func(x) = y`` for x with the increasing table ``y_table(x_table)``: bracket by
    the table, then vectorized bisection to machine precision."""
    k = np.clip(np.searchsorted(y_table, y), 1, y_table.size - 1)
    lo, hi = x_table[k - 1].copy(), x_table[k].copy()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = func(mid) < y  # type: ignore[operator]
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
        if np.all(hi - lo <= 4e-16 * np.maximum(np.abs(hi), 1e-300)):
            break
    return 0.5 * (lo + hi)


def max_velocity(params: VibroParams) -> float:
    """The largest steady speed |V| of the averaged model, reached at phi0 = pi (gamma = 1),
    for either detuning sign (eqs. 28-29 with gamma = 1).

    Raises ValueError if no steady motion exists even at phi0 = pi.
    """
    br = _branch(params)
    if not math.isfinite(br.u_max) or br.u_max == 0.0:
        raise ValueError(f"no steady motion exists for {params!r}, even at phi0 = pi")
    if br.problem is not None:
        return abs(steady_state(params, PI, +1).velocity)
    return br.v_max


def _finite_array(values: ArrayLike, name: str) -> NDArray[np.float64]:
    """``values`` as a float array, or ``ValueError`` naming the first non-finite entry."""
    arr = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)].flat[0]
        raise ValueError(f"{name} must be finite, got {bad!r}")
    return arr


def _usable_branch(params: VibroParams, caller: str):
    """The tabulated steady branch of ``params``, or ``ValueError`` saying why there is none."""
    br = _branch(params)
    if br.problem is not None:
        raise ValueError(f"{caller} not available for {params!r}: {br.problem}")
    return br


def steady_velocity(params: VibroParams, phi0: ArrayLike, detuning_sign: int) -> NDArray[np.float64] | float:
    """Steady average velocity V of the stable branch (same as ``steady_state(...).velocity``),
    vectorized over ``phi0`` [rad]; 0 where no steady motion exists (robot at rest).

    Uses the cached branch table of (28)-(29) and bisection; requires a single monotone stable
    branch (true at the prototype), otherwise raises ValueError.
    """
    sign = check_detuning_sign(detuning_sign)
    phis = _finite_array(phi0, "phi0")
    br = _usable_branch(params, "steady_velocity")
    g = np.abs(np.sin(0.5 * phis))
    moving = g > br.gamma_min
    gm = np.where(moving, np.minimum(g, 1.0), 1.0)

    def gamma_of(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.sqrt(gamma_squared_from_u(x, params))

    u = _invert_monotone(br.u, br.gamma, gm, gamma_of)
    v = np.where(moving, sign * br.direction * _speed_from_u(u, params), 0.0)
    return float(v) if np.ndim(phi0) == 0 else v


# ===================================================================== controls (inverse)
def controls_for_velocity(params: VibroParams, v_target: ArrayLike) -> Controls:
    """Invert the averaged model: the (phi0, detuning_sign) whose stable steady velocity is
    ``v_target`` (scalar or array; the result has the same shape).

    * The direction is set by the detuning sign (symmetry ``u -> -u`` under Delta -> -Delta).
    * ``0 < |v_target| < max_velocity``: phi0 in (phi0_threshold, pi) from the monotone branch
      of (28)-(29) (table of u, bracketing, bisection to machine precision; cached per params).
    * ``|v_target| >= max_velocity``: ``phi0 = pi``, ``saturated = True``.
    * ``v_target == 0``: ``phi0 = 0``, ``detuning_sign = +1``: the rotors then do not force the
      spring mode (gamma = 0), the oscillation dies out and the averaged model gives V = 0.  (The
      speed is 0 for every phi0 up to the threshold ``2 asin(min_forcing_gamma)``, ~0.29 rad at
      the prototype; the inverse for small nonzero targets tends to that threshold.)

    Raises
    ------
    ValueError: for NaN or infinite targets (naming the value), or when the parameters do not
        have a single monotone stable branch.
    """
    v = _finite_array(v_target, "v_target")
    br = _usable_branch(params, "controls_for_velocity")
    speed = np.abs(v)
    saturated = speed >= br.v_max
    moving = (speed > 0.0) & ~saturated
    s = np.where(moving, speed, 0.5 * br.v_max)
    u = _invert_monotone(br.u, br.speed, s, lambda x: _speed_from_u(x, params))
    g = np.sqrt(np.minimum(gamma_squared_from_u(u, params), 1.0))
    phi0 = np.where(moving, 2.0 * np.arcsin(g), 0.0)
    phi0 = np.where(saturated, PI, phi0)
    sign = np.where(v < 0.0, -br.direction, br.direction).astype(np.int64)
    sign = np.where(speed == 0.0, 1, sign).astype(np.int64)
    if v.ndim == 0:
        return Controls(phi0=float(phi0), detuning_sign=int(sign), saturated=bool(saturated))
    return Controls(phi0=phi0, detuning_sign=sign, saturated=saturated)
