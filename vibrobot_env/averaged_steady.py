"""Closed forms of the averaged theory, (25)-(35), and its steady states.

For equal rotor speeds ``chi = phi0/2`` is constant and the equilibria of (19)-(21) solve
(25)-(27); eliminating psi gives (28) for ``gamma^2 = sin^2(phi0/2)`` as a function of
``u = V / (sqrt 2 a)`` and (29) for the amplitude.  Each root ``|u|`` of (28) gives one
admissible equilibrium (``a > 0``) per detuning sign; below ``|sin(phi0/2)| = 2/(pi beta)``
there is none (discussion and the errata of the printed (29) in ``docs/averaged_model.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.averaged_ode import averaged_jacobian
from vibrobot_env.params import VibroParams, check_detuning_sign, check_phase_shift

__all__ = [
    "SCAN_POINTS",
    "ApproximateSteadyState",
    "SteadyState",
    "amplitude_from_u",
    "approximate_steady_state",
    "gamma_squared_from_u",
    "make_steady_state",
    "min_forcing_gamma",
    "psi_from_u",
    "steady_state",
    "steady_state_residuals",
    "steady_states",
]

SQRT2 = math.sqrt(2.0)
PI = math.pi

#: Points of the u-scan (``u = sin(theta)``, theta in [0, pi/2)) used to bracket every root of
#: eq. (28).
SCAN_POINTS = 2049


def _brentq(*args, **kwargs):
    """``scipy.optimize.brentq``, imported on first use (keeps ``import vibrobot_env`` fast)."""
    from scipy.optimize import brentq

    return brentq(*args, **kwargs)


# ======================================================== closed forms (25)-(29), (31)-(35)
def gamma_squared_from_u(u: ArrayLike, params: VibroParams) -> NDArray[np.float64]:
    """Eq. (28): ``gamma^2 = sin^2(phi0/2)`` of the steady state with ratio ``u``, ``|u| < 1``.

    ``gamma^2 = arcsin^2 u / (4 alpha^2 (1-u^2))
                + [2 (1-u^2) - arcsin u (arcsin u - u sqrt(1-u^2))]^2 / (pi^2 beta^2 (1-u^2))``
    (correct as printed).  Even in u.
    """
    u = np.asarray(u, dtype=float)
    p = np.arcsin(u)
    w2 = 1.0 - u * u
    w = np.sqrt(w2)
    h = 2.0 * w2 - p * (p - u * w)
    return p * p / (4.0 * params.alpha**2 * w2) + h * h / (PI**2 * params.beta**2 * w2)


def amplitude_from_u(u: ArrayLike, params: VibroParams, detuning: float) -> NDArray[np.float64]:
    """Eq. (29), derived form (errata 6 of ``docs/averaged_model.md``): steady amplitude ``a``
    for ratio ``u``.

    ``a = {pi beta arcsin(u) / (2 alpha) - 2 alpha / (pi beta) [(2+u^2)(1-u^2) arcsin u
           + 2u (1-u^2)^(3/2) - arcsin^3 u]} / (Delta pi sqrt 2 sqrt(1-u^2))``,
    with ``detuning`` the signed Delta.  Odd in u and independent of gamma; only values > 0
    are physical.
    """
    u = np.asarray(u, dtype=float)
    alpha, beta = params.alpha, params.beta
    p = np.arcsin(u)
    w = np.sqrt(1.0 - u * u)
    bracket = (2.0 + u * u) * w * w * p + 2.0 * u * w**3 - p**3
    numer = PI * beta * p / (2.0 * alpha) - 2.0 * alpha / (PI * beta) * bracket
    return numer / (detuning * PI * SQRT2 * w)


def psi_from_u(u: ArrayLike, params: VibroParams, gamma: float) -> NDArray[np.float64]:
    """Steady phase psi [rad] in (-pi, pi] from (25) and (26) for a root u of (28).

    ``gamma sin psi = arcsin u / (2 alpha sqrt(1-u^2))`` (25) and
    ``gamma cos psi = [2(1-u^2) - arcsin u (arcsin u - u sqrt(1-u^2))] / (pi beta sqrt(1-u^2))``
    (26); ``gamma = sin(phi0/2)`` must be nonzero.
    """
    u = np.asarray(u, dtype=float)
    p = np.arcsin(u)
    w = np.sqrt(1.0 - u * u)
    g_sin = p / (2.0 * params.alpha * w)
    g_cos = (2.0 * w * w - p * (p - u * w)) / (PI * params.beta * w)
    sgn = 1.0 if gamma > 0 else -1.0
    return np.arctan2(sgn * g_sin, sgn * g_cos)


def steady_state_residuals(
    u: float, psi: float, a: float, params: VibroParams, gamma: float, detuning: float
) -> NDArray[np.float64]:
    """Left-hand sides of (25), (26), (27) (zero at a steady state); ``detuning`` is signed."""
    alpha, beta = params.alpha, params.beta
    p = math.asin(u)
    w = math.sqrt(1.0 - u * u)
    s, c = math.sin(psi), math.cos(psi)
    return np.array(
        [
            p - 2.0 * alpha * gamma * s * w,
            2.0 * w - PI * beta * gamma * c - 2.0 * alpha * gamma * s * (p - u * w),
            -PI * beta * gamma * s + 2.0 * alpha * gamma * c * (p + u * w) + SQRT2 * PI * detuning * a,
        ]
    )


@dataclass(frozen=True)
class ApproximateSteadyState:
    """Solution of the paper's approximate system (30), (31), (33), (35) for phi0 = pi.

    Attributes: ``u`` (root of (31)), ``psi_offset`` (delta of (30), ``psi = +-pi/2 + delta``
    [rad], from (33)), ``a`` (amplitude, (35)), ``velocity = sqrt(2) a u``, ``psi`` [rad].
    """

    u: float
    psi_offset: float
    a: float
    velocity: float
    psi: float


def approximate_steady_state(params: VibroParams, detuning_sign: int) -> ApproximateSteadyState:
    """The approximate steady state (30)-(35) at ``phi0 = pi`` (``gamma = 1``).

    (31) ``arcsin u = 2 alpha sqrt(1-u^2)`` (unique root in (0, 1), eq. 32),
    (33) ``delta = 2/(pi beta) [alpha arcsin u - (alpha u + 1) sqrt(1-u^2)]``,
    (35) ``a = [pi beta + 2 alpha delta (arcsin u + u sqrt(1-u^2))] / (pi Delta sqrt 2)``.
    For ``detuning_sign = -1`` the mirror image ``(u, delta, psi) -> (-u, -delta, -psi)``.
    """
    sign = check_detuning_sign(detuning_sign)
    alpha, beta = params.alpha, params.beta
    u = _brentq(lambda x: math.asin(x) - 2.0 * alpha * math.sqrt(1.0 - x * x), 0.0, 1.0, xtol=1e-15)
    p, w = math.asin(u), math.sqrt(1.0 - u * u)
    offset = 2.0 / (PI * beta) * (alpha * p - (alpha * u + 1.0) * w)
    a = (PI * beta + 2.0 * alpha * offset * (p + u * w)) / (PI * params.delta * SQRT2)
    u_s, off_s = sign * u, sign * offset
    return ApproximateSteadyState(
        u=u_s, psi_offset=off_s, a=a, velocity=SQRT2 * a * u_s, psi=sign * PI / 2 + off_s
    )


# ============================================================================ steady states
@dataclass(frozen=True)
class SteadyState:
    """An equilibrium of the averaged equations (19)-(21) at ``chi = phi0/2``, i.e. a root of
    (25)-(27).

    Attributes
    ----------
    u: ``V / (sqrt(2) a)`` (eq. 24), ``|u| < 1``.
    a: amplitude of the relative oscillation, ``x2 - x1 = 2 a cos(phi)`` [units of l].
    velocity: steady average velocity ``V = sqrt(2) a u`` of the midpoint [l / time unit].
    psi: steady phase psi [rad], in (-pi, pi].
    stable: True if every eigenvalue of the (V, a, psi) Jacobian has negative real part.
    eigenvalues: those eigenvalues (rates per dimensionless time, O(eps)).
    phi0: the phase shift [rad] it was computed for.
    detuning: the signed Delta.
    gamma: ``sin(phi0/2)``.
    """

    u: float
    a: float
    velocity: float
    psi: float
    stable: bool
    eigenvalues: tuple[complex, ...] = field(default=())
    phi0: float = math.nan
    detuning: float = math.nan
    gamma: float = math.nan


def min_forcing_gamma(params: VibroParams) -> float:
    """Smallest ``|sin(phi0/2)|`` with a steady motion: ``min_u sqrt(gamma^2(u))`` of (28).

    Equals ``2 / (pi beta)`` (the value at u = 0) whenever (28) increases in |u|, which holds
    for friction coefficients ``k = alpha/beta < pi/4``.
    """
    theta = np.linspace(0.0, 0.5 * PI, SCAN_POINTS)[:-1]
    return float(math.sqrt(gamma_squared_from_u(np.sin(theta), params).min()))


def _scan_roots(params: VibroParams, gamma: float) -> list[float]:
    """All roots in [0, 1) of ``gamma^2(u) = gamma^2`` (eq. 28), by scan + brentq."""
    target = gamma * gamma
    theta = np.linspace(0.0, 0.5 * PI, SCAN_POINTS)[:-1]  # u = sin(theta) resolves u -> 1
    grid = np.sin(theta)
    vals = gamma_squared_from_u(grid, params) - target
    roots: list[float] = []
    for k in range(grid.size - 1):
        f0, f1 = vals[k], vals[k + 1]
        if f0 == 0.0:
            roots.append(float(grid[k]))
        elif f0 * f1 < 0.0:
            roots.append(
                _brentq(
                    lambda x: float(gamma_squared_from_u(x, params)) - target,
                    grid[k],
                    grid[k + 1],
                    xtol=1e-15,
                    rtol=1e-15,
                )
            )
    # beyond the last grid point gamma^2 -> infinity, so one more sign change may sit there
    if vals[-1] < 0.0:
        hi = math.nextafter(1.0, 0.0)
        roots.append(_brentq(lambda x: float(gamma_squared_from_u(x, params)) - target, grid[-1], hi))
    return roots


def make_steady_state(
    u: float, params: VibroParams, phi0: float, gamma: float, detuning: float
) -> SteadyState:
    """The :class:`SteadyState` of a root ``u`` of (28): psi from (25)-(26), ``a`` from (29),
    stability from the eigenvalues of the (V, a, psi) Jacobian of (19)-(21)."""
    psi = float(psi_from_u(u, params, gamma))
    a = float(amplitude_from_u(u, params, detuning))
    state = (SQRT2 * a * u, a, psi, 0.5 * phi0)
    eig = np.linalg.eigvals(averaged_jacobian(state, params, detuning, detuning))
    stable = bool(np.all(eig.real < -1e-9 * params.eps))
    return SteadyState(
        u=u,
        a=a,
        velocity=SQRT2 * a * u,
        psi=psi,
        stable=stable,
        eigenvalues=tuple(complex(e) for e in eig),
        phi0=phi0,
        detuning=detuning,
        gamma=gamma,
    )


def steady_states(params: VibroParams, phi0: float, detuning_sign: int) -> list[SteadyState]:
    """Every admissible root (``|u| < 1``, ``a > 0``) of (25)-(27), with its stability.

    ``gamma = sin(phi0/2)``, ``Delta = detuning_sign * params.delta``.  Roots of (28) are
    bracketed by a scan in ``u = sin(theta)`` and polished by brentq; for each root ``|u|`` the
    sign of u giving ``a > 0`` in (29) is taken.  Sorted by u.  Empty if ``|gamma|`` is below
    :func:`min_forcing_gamma` (no steady motion; ``gamma = 0`` at ``phi0 = 0``).  Roots with
    ``a`` or ``u`` within 1e-12 of zero (the threshold itself) are not admissible.
    """
    phi0 = check_phase_shift(phi0)
    detuning = check_detuning_sign(detuning_sign) * params.delta
    gamma = math.sin(0.5 * phi0)
    if gamma == 0.0:
        return []
    out: list[SteadyState] = []
    for root in _scan_roots(params, abs(gamma)):
        if root <= 1e-12:
            continue
        a_pos = float(amplitude_from_u(root, params, detuning))
        u = root if a_pos > 0.0 else -root
        if abs(a_pos) <= 1e-12:
            continue
        out.append(make_steady_state(u, params, phi0, gamma, detuning))
    return sorted(out, key=lambda s: s.u)


def steady_state(params: VibroParams, phi0: float, detuning_sign: int) -> SteadyState:
    """The stable steady state followed in the paper's section 4.

    If several admissible roots are stable, the one with the largest ``|velocity|`` (for the
    prototype there is exactly one root, and it is stable, for every phi0 above the threshold).

    Raises
    ------
    ValueError: if no admissible root exists (``|sin(phi0/2)|`` below
        :func:`min_forcing_gamma`, e.g. phi0 = 0 where the rotors do not force the spring mode
        at all) or if every root is unstable.
    """
    states = steady_states(params, phi0, detuning_sign)
    stable = [s for s in states if s.stable]
    if not stable:
        gamma = math.sin(0.5 * check_phase_shift(phi0))
        if not states:
            raise ValueError(
                f"no steady motion for phi0 = {phi0!r}: |sin(phi0/2)| = {abs(gamma):.6g} is below "
                f"the threshold {min_forcing_gamma(params):.6g} (about 2/(pi beta)) needed for "
                "the rotors to sustain the spring oscillation against Coulomb damping; the "
                "averaged model predicts that the robot comes to rest"
            )
        raise ValueError(
            f"no stable steady motion for phi0 = {phi0!r}: all {len(states)} root(s) of "
            "(25)-(27) are unstable under the averaged equations"
        )
    return max(stable, key=lambda s: abs(s.velocity))
