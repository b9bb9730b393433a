"""Multi-harmonic balance of the stick-free equations: a refinement of the corrected model's
steady states (issue 23).

:mod:`vibrobot_env.averaged_corrected` keeps one rotor harmonic in the body velocities.  The
Coulomb force also drives the harmonics ``2 nu, 3 nu, ...``: its normal-force factor
``1 - alpha nu^2 sin(phi_i)`` times ``sgn(x_i')`` has a large second harmonic.  When the
amplitude is small (small phi0, heavy friction), these harmonics shift the sign changes of the
velocities and the steady amplitude by up to 25 %.  This module solves the steady periodic
motion of the same stick-free equations numerically, per operating point:

    X'' = eps beta nu^2 cos(chi) cos(theta) + (r1 + r2)/2,
    y'' + 2 y = -eps beta nu^2 sin(chi) sin(theta) + (r2 - r1)/2,    r_i = -eps n_i sgn(x_i'),

with ``X' = V + sum_k 2 Re(X_k e^{i k theta})`` and ``y' = sum_k 2 Re(Y_k e^{i k theta})``
(``k = 1..harmonics``, ``theta = nu t + phi0/2``) and ``x_{1,2}' = X' -+ y'``.  The equations
are the mean of the X equation and the harmonics ``1..harmonics`` of both equations.  The
friction's Fourier coefficients are computed on ``samples`` points of one period, with each sign
change located by linear interpolation (so the residual is continuous in the unknowns), and the
system is solved by ``scipy.optimize.root`` (hybr), starting from the first-harmonic model.

It does not integrate anything: there is no time stepping, no stick phase and no run of the exact
plant, and nothing is fitted.  Cost: about 40 ms per operating point with the default 5
harmonics, so it is meant for steady-state tables and checks, not for an MPC's inner loop (the
slow dynamics stay those of :func:`~vibrobot_env.averaged_corrected.corrected_rhs_cartesian`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vibrobot_env.averaged_corrected import corrected_steady_state
from vibrobot_env.params import VibroParams, check_detuning_sign, check_phase_shift

__all__ = ["HarmonicBalanceState", "harmonic_balance_steady_state"]


@dataclass(frozen=True)
class HarmonicBalanceState:
    """Steady periodic motion of the stick-free equations by multi-harmonic balance.

    Attributes
    ----------
    velocity: mean velocity V of the midpoint.
    amplitude, psi: first rotor harmonic of ``y = (x2 - x1)/2``, ``a cos(theta - psi)``.
    midpoint_harmonics, spring_harmonics: complex ``X_k``, ``Y_k`` (k = 1..harmonics) of the
        velocities ``X' - V`` and ``y'`` (``sum_k 2 Re(. e^{i k theta})``).
    residual: max-norm of the balance equations at the solution.
    phi0, detuning_sign, harmonics, samples: the inputs.
    """

    velocity: float
    amplitude: float
    psi: float
    midpoint_harmonics: NDArray[np.complex128]
    spring_harmonics: NDArray[np.complex128]
    residual: float
    phi0: float
    detuning_sign: int
    harmonics: int
    samples: int


def _interval_signs(w: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean of ``sgn`` over each interval ``[j, j+1]`` (periodic) of the samples ``w``, with the
    velocity taken linear in between."""
    wn = np.roll(w, -1)
    s, sn = np.sign(w), np.sign(wn)
    same = s == sn
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(same, 0.5, w / np.where(same, 1.0, w - wn))
    return np.where(same, s, s * f + sn * (1.0 - f))


def _residual(z, params: VibroParams, phi0: float, sign: int, n_harm: int, n_samp: int):
    eps, nu, chi = params.eps, params.rotor_speed(sign), 0.5 * phi0
    V = z[0]
    Xk = z[1 : 1 + n_harm] + 1j * z[1 + n_harm : 1 + 2 * n_harm]
    Yk = z[1 + 2 * n_harm : 1 + 3 * n_harm] + 1j * z[1 + 3 * n_harm : 1 + 4 * n_harm]
    k = np.arange(1, n_harm + 1)
    theta = 2.0 * math.pi * np.arange(n_samp) / n_samp
    basis = np.exp(1j * np.outer(k, theta))
    Xd = V + 2.0 * (Xk @ basis).real
    Yd = 2.0 * (Yk @ basis).real
    mid = theta + math.pi / n_samp  # interval midpoints
    an = params.alpha * nu * nu
    r1 = -eps * (1.0 - an * np.sin(mid - chi)) * _interval_signs(Xd - Yd)
    r2 = -eps * (1.0 - an * np.sin(mid + chi)) * _interval_signs(Xd + Yd)
    back = np.exp(-1j * np.outer(k, mid)) / n_samp
    FX = back @ (0.5 * (r1 + r2))
    FY = back @ (0.5 * (r2 - r1))
    FX[0] += 0.5 * eps * params.beta * nu * nu * math.cos(chi)
    FY[0] += -eps * params.beta * nu * nu * math.sin(chi) / 2j
    rX = 1j * k * nu * Xk - FX
    rY = (1j * k * nu + 2.0 / (1j * k * nu)) * Yk - FY
    return np.concatenate([[np.mean(0.5 * (r1 + r2))], rX.real, rX.imag, rY.real, rY.imag])


def harmonic_balance_steady_state(
    params: VibroParams, phi0: float, detuning_sign: int, *, harmonics: int = 5, samples: int = 512
) -> HarmonicBalanceState:
    """Steady state of the stick-free equations with ``harmonics`` rotor harmonics (default 5).

    Starts from :func:`~vibrobot_env.averaged_corrected.corrected_steady_state` (the first
    harmonic plus the rotor ripple).  Raises ValueError for bad inputs, where that model has no
    regular steady state (a body sticks), or if the balance does not converge.
    """
    from scipy.optimize import root

    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    if isinstance(harmonics, bool) or int(harmonics) != harmonics or harmonics < 1:
        raise ValueError(f"harmonics must be an integer >= 1, got {harmonics!r}")
    if isinstance(samples, bool) or int(samples) != samples or samples < 8 * harmonics:
        raise ValueError(f"samples must be an integer >= 8 * harmonics, got {samples!r}")
    n_harm, n_samp = int(harmonics), int(samples)
    first = corrected_steady_state(params, phi0, sign)
    nu = params.rotor_speed(sign)
    z = np.zeros(1 + 4 * n_harm)
    z[0] = first.velocity
    z[1 + n_harm] = -0.5 * params.eps * params.beta * nu * math.cos(0.5 * phi0)  # X_1 = r / (2i)
    y1 = 0.5j * first.amplitude * nu * np.exp(-1j * first.psi)  # y' of a cos(theta - psi)
    z[1 + 2 * n_harm], z[1 + 3 * n_harm] = y1.real, y1.imag
    sol = root(
        _residual, z, args=(params, phi0, sign, n_harm, n_samp), method="hybr", options={"xtol": 1e-12}
    )
    res = float(np.max(np.abs(sol.fun)))
    if not res < 1e-9 * params.eps:
        raise ValueError(
            f"harmonic balance did not converge at phi0 = {phi0!r}, detuning_sign = {sign} "
            f"(residual {res:.3g}: {sol.message})"
        )
    x = sol.x
    Xk = x[1 : 1 + n_harm] + 1j * x[1 + n_harm : 1 + 2 * n_harm]
    Yk = x[1 + 2 * n_harm : 1 + 3 * n_harm] + 1j * x[1 + 3 * n_harm : 1 + 4 * n_harm]
    y_first = Yk[0] / (1j * nu)  # y = 2 Re(y_first e^{i theta}) = a cos(theta - psi)
    return HarmonicBalanceState(
        velocity=float(x[0]),
        amplitude=float(2.0 * abs(y_first)),
        psi=float(-np.angle(y_first)),
        midpoint_harmonics=Xk,
        spring_harmonics=Yk,
        residual=res,
        phi0=phi0,
        detuning_sign=sign,
        harmonics=n_harm,
        samples=n_samp,
    )
