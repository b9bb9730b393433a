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
``V' = -eps sgn(u)`` and the outer-branch formulas (re-derived below), and the right-hand side is
continuous across ``|u| = 1``.  It is singular at ``a = 0`` (``psi'`` has ``1/a``), the usual
polar-coordinate singularity of an oscillation amplitude.

Typesetting errata
------------------
The printed equations contain typesetting errors.  Every formula used here was re-derived from
eq. (6) by averaging eq. (13) over ``phi`` by hand; the derivation was checked numerically (the
tests average the right-hand side of (13) by quadrature and compare) and the eliminations behind
(28)-(29) symbolically.  Where printed and derived disagree, the derived form is used:

1. **(13), equation for a':** the prefactor is printed ``-xi / (2 sqrt 2)``; it is
   ``-eps / (2 sqrt 2)`` (variation of constants for ``x2 - x1``).
2. **(19), |V| <= a sqrt 2:** printed
   ``-(2 eps/pi)[arcsin u - 2 alpha sin chi sin psi] sqrt(1-u^2)``.  The square root
   multiplies only the alpha term, as in (14) and in the steady-state equation (25):
   ``-(2 eps/pi)[arcsin u - 2 alpha sin chi sin psi sqrt(1-u^2)]``.  The printed placement
   would also make ``V'`` jump from 0 to ``-eps`` at ``|u| = 1``.
3. **(20), outer branches:** the ``V < -a sqrt 2`` and ``V > a sqrt 2`` formulas are swapped
   relative to (15) (which direct averaging confirms).  Correct:
   ``a' = (eps/sqrt 2) sin chi [beta cos psi - sgn(u) alpha sin psi]`` for ``|u| > 1``, which
   also makes ``a'`` continuous at ``|u| = 1``.
4. **(16), (17), outer branches:** the alpha term lacks a factor pi: inside
   ``eps/(2 sqrt 2 pi a)[...]`` it must read ``+- pi alpha (sin xi_2 - sin xi_1)``, i.e.
   ``xi_i' = eps/(2 sqrt 2 a)[beta (cos xi_2 - cos xi_1) +- alpha (sin xi_2 - sin xi_1)] +
   eps Delta_i`` (direct averaging; continuity with the inner branch at ``|u| = 1``).
5. **(21), all branches:** rewriting (16)-(17) with (18) uses
   ``cos xi_2 - cos xi_1 = -2 sin chi sin psi`` and ``sin xi_2 - sin xi_1 = 2 sin chi cos psi``,
   so the inner branch is ``eps/(sqrt 2 pi a)[-pi beta sin chi sin psi + 2 alpha sin chi cos psi
   (arcsin u + u sqrt(1-u^2))] + eps (Delta_1 + Delta_2)/2``; the printed (21) has sin psi and
   cos psi interchanged (and a wrong sign), and its outer branches copy those of (20).  The
   steady-state equation (27) agrees with the derived form, not with the printed (21): (27) is
   ``psi' = 0`` multiplied by ``sqrt 2 pi a / eps``.  (20) inner branch and (22) are correct.
6. **(29):** eliminating psi from (25)-(27) (``gamma sin psi = arcsin u / (2 alpha w)`` from (25),
   ``gamma cos psi = [2 w^2 - arcsin u (arcsin u - u w)] / (pi beta w)`` from (26), both into
   (27)) gives::

       a = 1 / (Delta pi sqrt(2) sqrt(1 - u^2)) * { pi beta arcsin(u) / (2 alpha)
             - 2 alpha / (pi beta) [(2 + u^2)(1 - u^2) arcsin u + 2 u (1 - u^2)^(3/2)
                                    - arcsin^3 u] }

   The printed (29) has ``(1 - u^2)`` instead of ``sqrt(1 - u^2)`` in the prefactor and the
   product ``2u(1-u^2)sqrt(1-u^2) arcsin^3 u`` instead of the difference
   ``2u(1-u^2)^(3/2) - arcsin^3 u``.  The paper's own numbers side with the derived form: at
   ``u = 0.63`` / ``0.5`` it gives ``a = 3.08`` / ``2.12`` (paper: 3.1 / 2.2), the printed form
   ``3.97`` / ``2.45``.
7. **(28)** is correct as printed (same elimination; ``gamma^2 = (gamma sin psi)^2 +
   (gamma cos psi)^2``).  (31), (33), (34), (35) are correct first-order consequences of
   (25)-(27) with ``psi = pi/2 + delta``, ``gamma = 1``.
8. **"Eq. (3.15)"** in section 4 is eq. (28) in the journal's per-section numbering ((14) is
   (3.1), so (28) is (3.15)).
9. **Section 4, u ~ 0.65 at phi0 = pi:** impossible for any form of (28): with ``gamma = 1``,
   (25) requires ``arcsin u <= 2 alpha sqrt(1 - u^2)``, i.e. ``u <= 0.6318`` (the root of (31)).
   The root of (25)-(27) is ``u = 0.630``, ``a = 3.08``, ``V = 2.74`` -- in line with the
   paper's approximate system (0.63, 3.10, 2.76); the 0.65 / 2.84 is a plot-reading error.

Steady states
-------------
For equal rotor speeds (``Delta_1 = Delta_2 = Delta``, signed) ``chi = phi0/2`` is constant, and
the equilibria of (19)-(21) solve (25)-(27).  Eq. (28) is even in ``u`` and the amplitude (29) is
odd in ``u``, so each root ``|u|`` of (28) gives exactly one admissible equilibrium (``a > 0``)
for each sign of Delta: ``(u, a, psi) -> (-u, a, -psi)`` under ``Delta -> -Delta``.  Since
``gamma^2(0) = 4 / (pi beta)^2 > 0``, no steady motion exists when
``|sin(phi0/2)| < 2 / (pi beta)`` (about phi0 < 0.29 rad at the prototype): the rotors' push on
the spring mode cannot beat the Coulomb damping of the relative oscillation (the friction term
``2 sqrt(1 - u^2)`` in (26)), the amplitude decays to zero in finite time and the robot stops.
At the threshold itself ``u = 0`` and ``a = 0`` (the steady branch starts from rest).

At the prototype every phi0 above the threshold has exactly one admissible root per detuning
sign, and it is stable: one real eigenvalue and a decaying oscillatory pair whose frequency is
about ``eps * delta`` (at phi0 = pi: -0.0155 and -0.0075 +- 0.0514i per time unit), and the
averaged ODE converges to it from rest and from the starts tried in the tests.  Several roots
per phi0 require (28) to be non-monotone, which needs ``k = alpha/beta > pi/4``; for such heavy
friction ``2/(pi beta) > 1`` and typically no steady motion exists at all.

Only ``|sin(phi0/2)|`` matters for ``u``, ``a`` and ``V`` ((28)-(29) involve ``gamma^2`` only);
``phi0 -> phi0 + 2 pi`` (the same physical rotor arrangement) flips ``gamma`` and shifts psi by
pi.  ``phi0 = pi`` (``gamma = 1``) gives the largest speed.

Limits of the theory (not errors of this code)
----------------------------------------------
* First-order averaging treats ``eps beta = m / (M + m)`` as O(eps); at the prototype it is
  0.23, so the midpoint velocity carries a neglected rotor-frequency ripple of amplitude about
  ``sqrt(2) eps beta = 0.33`` around V.  Expect O(10 %) differences from the exact ODE (the paper
  itself reports ~3 and ~1.7 from simulation vs 2.84 and 1.55).
* First-order averaging also replaces ``nu_i^2`` by 2 in the forcing ``eps beta nu^2`` and in
  the normal force ``1 - alpha nu^2 sin``; with ``nu = sqrt(2) +- eps delta`` that is a +-7 %
  change of the forcing at the prototype, and it is the reason the exact motion is *not*
  symmetric under Delta -> -Delta although (28)-(29) are.  A scratch integration of the exact
  ODE (6) (sign friction, from rest; not part of the tests) gave V = +3.12 / -2.39 at
  phi0 = pi and +1.85 / -1.25 at phi0 = pi/2 for Delta = +1 / -1, against +-2.74 / +-1.54 here;
  the paper's simulated "close to 3" and "about 1.7" are the Delta = +1 values.  Evaluating
  (25)-(29) with ``alpha nu^2 / 2`` and ``beta nu^2 / 2`` in place of alpha and beta gives
  +3.07 / -2.43 and +1.75 / -1.34, i.e. most of the asymmetry.
* The averaged model ignores sticking.  A body reverses with spring force about
  ``2 a sqrt(1 - u^2)``, which must exceed the static friction bound plus the rotor force,
  about ``eps (1 + 2 alpha + 2 beta)`` (0.56 at the prototype), so roughly ``a > 0.3``; close to
  the threshold (small a) the real motion involves stick-slip.
* The amplitude scales as ``1 / Delta``; the theory needs ``a = O(1)``, so a small detuning
  magnitude ``delta`` (near exact resonance) is outside its range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.controls import Controls
from vibrobot_env.params import VibroParams, check_detuning_sign, check_phase_shift


def _brentq(*args, **kwargs):
    """``scipy.optimize.brentq``, imported on first use (keeps ``import vibrobot_env`` fast)."""
    from scipy.optimize import brentq

    return brentq(*args, **kwargs)


def _solve_ivp(*args, **kwargs):
    """``scipy.integrate.solve_ivp``, imported on first use."""
    from scipy.integrate import solve_ivp

    return solve_ivp(*args, **kwargs)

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

#: Default starting amplitude of :func:`integrate_averaged` (dimensionless, units of l).  The
#: exact motion from rest has ``a = 0``; see :func:`integrate_averaged` for why a small ``a0``
#: with ``V0 = 0``, ``psi0 = 0`` represents it.
DEFAULT_START_AMPLITUDE = 1e-3

#: Number of u-grid points of the cached steady branch used by the vectorized inverses.
_BRANCH_POINTS = 4097
#: Points of the u-scan used to bracket every root of eq. (28).
_SCAN_POINTS = 2049


# =============================================================================== the ODE
def _inner_terms(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(arcsin u_c, sqrt(1 - u_c^2))`` with ``u_c = clip(u, -1, 1)``."""
    uc = np.clip(u, -1.0, 1.0)
    return np.arcsin(uc), np.sqrt(np.maximum(1.0 - uc * uc, 0.0))


def averaged_rhs(
    t: float,
    state: ArrayLike,
    params: VibroParams,
    detuning_1: float,
    detuning_2: float,
) -> NDArray[np.float64]:
    """Right-hand side of the averaged equations (19)-(22) (derived form, see module errata).

    Parameters
    ----------
    t:
        Dimensionless time (unused: the averaged system is autonomous; present for solve_ivp).
    state:
        ``(V, a, psi, chi)``: midpoint velocity, relative-oscillation amplitude (> 0), spring-
        mode phase psi and half rotor phase difference chi [rad].  May have trailing
        dimensions (shape ``(4, ...)``) to evaluate many states at once.
    params:
        Plant parameters; uses ``eps``, ``alpha``, ``beta`` (``params.delta`` is ignored here).
    detuning_1, detuning_2:
        Signed detunings Delta_1, Delta_2 of eq. (11): rotor i turns at
        ``sqrt(2) + eps * Delta_i``.

    Returns
    -------
    ``d(V, a, psi, chi)/dt``, same shape as ``state``.  Not defined for ``a <= 0``.
    """
    V, a, psi, chi = np.asarray(state, dtype=float)
    eps, alpha, beta = params.eps, params.alpha, params.beta
    u = V / (SQRT2 * a)
    p, w = _inner_terms(u)
    uc = np.clip(u, -1.0, 1.0)
    s_chi = np.sin(chi)
    s_psi, c_psi = np.sin(psi), np.cos(psi)
    dV = -(2.0 * eps / PI) * (p - 2.0 * alpha * s_chi * s_psi * w)
    da = -(eps / (SQRT2 * PI)) * (
        2.0 * w - PI * beta * s_chi * c_psi - 2.0 * alpha * s_chi * s_psi * (p - uc * w)
    )
    dpsi = (eps / (SQRT2 * PI * a)) * (
        -PI * beta * s_chi * s_psi + 2.0 * alpha * s_chi * c_psi * (p + uc * w)
    ) + 0.5 * eps * (detuning_1 + detuning_2)
    dchi = np.broadcast_to(0.5 * eps * (detuning_2 - detuning_1), np.shape(dV))
    return np.stack([dV, da, dpsi, dchi]).astype(float)


def averaged_jacobian(
    state: ArrayLike,
    params: VibroParams,
    detuning_1: float,
    detuning_2: float,
) -> NDArray[np.float64]:
    """Jacobian ``d(V', a', psi')/d(V, a, psi)`` of (19)-(21) at fixed chi, shape (3, 3).

    Central finite differences of :func:`averaged_rhs` with steps ``1e-6 * max(1, |x|)``
    (truncation error ~1e-12 relative; the entries are O(eps)).  ``state`` is
    ``(V, a, psi, chi)`` with ``a > 0``.
    """
    x = np.asarray(state, dtype=float).copy()
    jac = np.empty((3, 3))
    for j in range(3):
        h = 1e-6 * max(1.0, abs(x[j]))
        if j == 1:
            h = min(h, 0.5 * x[1])
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        fp = averaged_rhs(0.0, xp, params, detuning_1, detuning_2)
        fm = averaged_rhs(0.0, xm, params, detuning_1, detuning_2)
        jac[:, j] = (fp[:3] - fm[:3]) / (2.0 * h)
    return jac


# ======================================================================== integration
@dataclass(frozen=True)
class AveragedTrajectory:
    """A solution of the averaged ODE (19)-(22) sampled at ``t``.

    Attributes
    ----------
    t: sample times (dimensionless), the requested ``t_eval`` up to the end of integration.
    velocity: V(t), midpoint velocity.
    amplitude: a(t), relative-oscillation amplitude.
    psi: psi(t) [rad], not wrapped.
    chi: chi(t) [rad].
    amplitude_collapsed:
        True if ``a`` fell to ``amplitude_floor`` and the integration stopped there (the
        relative oscillation dies out; below the forcing threshold the robot comes to rest).
        The arrays then end before the requested final time.
    collapse_time: time of the collapse, or None.
    """

    t: NDArray[np.float64]
    velocity: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    psi: NDArray[np.float64]
    chi: NDArray[np.float64]
    amplitude_collapsed: bool
    collapse_time: float | None

    @property
    def u(self) -> NDArray[np.float64]:
        """``V / (sqrt(2) a)`` (eq. 24)."""
        return self.velocity / (SQRT2 * self.amplitude)


def integrate_averaged(
    params: VibroParams,
    phi0: float,
    detuning_sign: int,
    t_eval: ArrayLike,
    V0: float = 0.0,
    a0: float = DEFAULT_START_AMPLITUDE,
    psi0: float | None = None,
    *,
    detunings: tuple[float, float] | None = None,
    method: str = "LSODA",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    amplitude_floor: float = 1e-9,
) -> AveragedTrajectory:
    """Integrate the averaged equations (19)-(22) from ``t = 0`` with ``scipy.integrate.solve_ivp``.

    The start ``chi(0) = phi0 / 2`` (eq. 23).  The rotors turn at
    ``sqrt(2) + eps * detuning_sign * delta`` unless ``detunings = (Delta_1, Delta_2)`` (signed)
    is given, in which case chi drifts at ``eps (Delta_2 - Delta_1) / 2`` (eq. 22).

    Starting from rest
    ------------------
    The exact ODE (6) started from rest (``x_i = dx_i/dt = 0``) has ``V = 0`` and ``a = 0``,
    where psi is undefined and ``psi'`` is singular.  In the Cartesian amplitude coordinates
    ``(a cos psi, a sin psi)`` the averaged field is bounded there: the rotor forcing is the
    constant vector ``(eps beta sin(chi) / sqrt 2, 0)`` and the Coulomb damping is radial, so
    the only trajectory leaving ``a = 0`` does so along ``psi = 0`` (``psi = pi`` if
    ``sin chi < 0``), with ``V' = 0`` there.  This agrees with the exact resonant response from
    rest, ``x2 - x1 ~ sqrt(2) eps beta sin(chi) t cos(nu t + chi)``, i.e. ``psi = 0`` and
    ``a' = eps beta sin(chi) / sqrt 2``.  Hence the defaults ``V0 = 0``, ``psi0 = 0`` (or pi)
    and a small ``a0`` (``DEFAULT_START_AMPLITUDE = 1e-3``, reached after ~0.01 time units, so
    the time shift is negligible).  The start is mildly stiff (psi relaxes at rate
    ``~eps beta / a``), hence the default LSODA.

    Parameters
    ----------
    params: plant parameters.
    phi0: rotor phase shift [rad] (eq. 6).
    detuning_sign: +1 or -1, sign of the detuning Delta.
    t_eval: non-decreasing sample times >= 0, last one > 0 (dimensionless).
    V0, a0, psi0: initial midpoint velocity, amplitude (> 0) and phase [rad].
    detunings: optional signed ``(Delta_1, Delta_2)`` overriding ``detuning_sign * delta``.
    method, rtol, atol: passed to ``solve_ivp``.
    amplitude_floor: integration stops (``amplitude_collapsed``) when ``a`` reaches this.

    Raises
    ------
    ValueError: for a non-finite ``phi0``, a bad sign, bad ``t_eval`` or initial values, or if
        the solver fails.
    """
    phi0 = check_phase_shift(phi0)
    sign = check_detuning_sign(detuning_sign)
    times = np.asarray(t_eval, dtype=float)
    if times.ndim != 1 or times.size == 0:
        raise ValueError(f"t_eval must be a non-empty 1-D array, got shape {times.shape}")
    if not np.all(np.isfinite(times)) or times[0] < 0.0 or np.any(np.diff(times) < 0.0):
        raise ValueError("t_eval must be finite, >= 0 and non-decreasing")
    if times[-1] <= 0.0:
        raise ValueError(f"t_eval must end after t = 0, got last time {times[-1]!r}")
    for name, value in (("V0", V0), ("a0", a0), ("amplitude_floor", amplitude_floor)):
        if not math.isfinite(float(value)):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if not float(a0) > float(amplitude_floor) > 0.0:
        raise ValueError(f"need a0 > amplitude_floor > 0, got a0={a0!r}, floor={amplitude_floor!r}")
    if detunings is None:
        d1 = d2 = sign * params.delta
    else:
        d1, d2 = (float(d) for d in detunings)
        if not (math.isfinite(d1) and math.isfinite(d2)):
            raise ValueError(f"detunings must be finite, got {detunings!r}")
    chi0 = 0.5 * phi0
    if psi0 is None:
        psi0 = 0.0 if math.sin(chi0) >= 0.0 else PI
    elif not math.isfinite(float(psi0)):
        raise ValueError(f"psi0 must be finite, got {psi0!r}")

    floor = float(amplitude_floor)

    def collapse(t: float, y: NDArray[np.float64], *_: object) -> float:
        return float(y[1] - floor)

    collapse.terminal = True  # type: ignore[attr-defined]
    collapse.direction = -1  # type: ignore[attr-defined]

    sol = _solve_ivp(
        averaged_rhs,
        (0.0, float(times[-1])),
        [float(V0), float(a0), float(psi0), chi0],
        method=method,
        t_eval=times,
        args=(params, d1, d2),
        events=collapse,
        rtol=rtol,
        atol=atol,
    )
    if sol.status == -1:
        raise ValueError(f"averaged ODE integration failed: {sol.message}")
    collapsed = sol.status == 1
    t_collapse = float(sol.t_events[0][0]) if collapsed else None
    return AveragedTrajectory(
        t=sol.t,
        velocity=sol.y[0],
        amplitude=sol.y[1],
        psi=sol.y[2],
        chi=sol.y[3],
        amplitude_collapsed=collapsed,
        collapse_time=t_collapse,
    )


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
    """Eq. (29), derived form (see module errata 6): steady amplitude ``a`` for ratio ``u``.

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
            -PI * beta * gamma * s
            + 2.0 * alpha * gamma * c * (p + u * w)
            + SQRT2 * PI * detuning * a,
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
    return _branch(params).gamma_min


def _scan_roots(params: VibroParams, gamma: float) -> list[float]:
    """All roots in [0, 1) of ``gamma^2(u) = gamma^2`` (eq. 28), by scan + brentq."""
    target = gamma * gamma
    theta = np.linspace(0.0, 0.5 * PI, _SCAN_POINTS)[:-1]  # u = sin(theta) resolves u -> 1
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
        roots.append(
            _brentq(lambda x: float(gamma_squared_from_u(x, params)) - target, grid[-1], hi)
        )
    return roots


def _make_steady_state(
    u: float, params: VibroParams, phi0: float, gamma: float, detuning: float
) -> SteadyState:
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
        out.append(_make_steady_state(u, params, phi0, gamma, detuning))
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
    theta = np.linspace(0.0, 0.5 * PI, _SCAN_POINTS)[:-1]
    scan_u = np.sin(theta)
    scan_g2 = gamma_squared_from_u(scan_u, params)
    gamma_min = float(math.sqrt(scan_g2.min()))
    problem: str | None = None
    if not np.all(np.diff(scan_g2) > 0.0):
        problem = (
            "eq. (28) is not monotone in u for these parameters (several steady states per "
            "phi0); the inverse is only implemented for a single branch"
        )
    u_max = (
        _brentq(lambda x: float(gamma_squared_from_u(x, params)) - 1.0, 0.0, scan_u[-1])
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
            st = _make_steady_state(direction * float(uk), params, phi, g, params.delta)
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


def steady_velocity(
    params: VibroParams, phi0: ArrayLike, detuning_sign: int
) -> NDArray[np.float64] | float:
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
