"""The averaged equations (19)-(22) of the robot and their integration (first-order averaging).

State ``(V, a, psi, chi)``: midpoint velocity, amplitude of the relative oscillation
(``x2 - x1 = 2 a cos(phi)``), spring-mode phase and half rotor phase difference (eqs. 12, 18).
The right-hand side is the derived form (the printed (19)-(21) have typesetting errors, see
``docs/averaged_model.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.params import VibroParams, check_detuning_sign, check_phase_shift

__all__ = [
    "DEFAULT_START_AMPLITUDE",
    "AveragedTrajectory",
    "averaged_jacobian",
    "averaged_rhs",
    "averaged_rhs_cartesian",
    "averaged_rhs_cartesian_one",
    "integrate_averaged",
]

SQRT2 = math.sqrt(2.0)
PI = math.pi

#: Default starting amplitude of :func:`integrate_averaged` (dimensionless, units of l).  The
#: exact motion from rest has ``a = 0``; see :func:`integrate_averaged` for why a small ``a0``
#: with ``V0 = 0``, ``psi0 = 0`` represents it.
DEFAULT_START_AMPLITUDE = 1e-3
#: Amplitude at or below which :func:`averaged_rhs_cartesian` takes the direction psi as 0.
TINY_AMPLITUDE = 1e-9


def _solve_ivp(*args, **kwargs):
    """``scipy.integrate.solve_ivp``, imported on first use (keeps ``import vibrobot_env`` fast)."""
    from scipy.integrate import solve_ivp

    return solve_ivp(*args, **kwargs)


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
    """Right-hand side of the averaged equations (19)-(22) (derived form: errata 2-5 of
    ``docs/averaged_model.md``).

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


def cartesian_terms(arc, w, uc, a, c_psi, s_psi, s_chi, mean_detuning, eps, alpha, beta):
    """The right-hand side of eqs. (19)-(21) in (V, p, q) from the friction terms
    ``arc = asin(uc)``, ``w = sqrt(1 - uc^2)`` (``uc`` the clipped ``V / (sqrt 2 a)``), the
    amplitude ``a``, the spring phase's cos / sin and ``sin(chi)``: arithmetic only, so the
    same expression serves numpy arrays (:func:`averaged_rhs_cartesian`) and, compiled,
    scalars (:func:`averaged_rhs_cartesian_one`), the same operations in the same order."""
    dV = -(2.0 * eps / PI) * (arc - 2.0 * alpha * s_chi * s_psi * w)
    da = -(eps / (SQRT2 * PI)) * (
        2.0 * w - PI * beta * s_chi * c_psi - 2.0 * alpha * s_chi * s_psi * (arc - uc * w)
    )
    a_dpsi = (eps / (SQRT2 * PI)) * (
        -PI * beta * s_chi * s_psi + 2.0 * alpha * s_chi * c_psi * (arc + uc * w)
    ) + mean_detuning * a
    return dV, da * c_psi - a_dpsi * s_psi, da * s_psi + a_dpsi * c_psi


#: :func:`cartesian_terms` compiled for scalars.
cartesian_terms_compiled = nb.njit(cache=True)(cartesian_terms)


def averaged_rhs_cartesian(
    V: ArrayLike,
    p: ArrayLike,
    q: ArrayLike,
    chi: ArrayLike,
    mean_detuning: ArrayLike,
    eps: ArrayLike,
    alpha: ArrayLike,
    beta: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The averaged equations (19)-(21) of :func:`averaged_rhs` in the Cartesian amplitude
    coordinates ``p = a cos psi``, ``q = a sin psi``, which are bounded at ``a = 0``.

    ``p' = a' cos psi - a psi' sin psi`` and ``q' = a' sin psi + a psi' cos psi``, with ``a'``
    of (20) and ``a psi'`` of (21) (the ``1/a`` of (21) cancels).  ``mean_detuning`` is the
    last term of (21), ``eps (Delta_1 + Delta_2) / 2``; chi (eq. 22) is an input, so the
    caller integrates it.  ``eps``, ``alpha`` and ``beta`` are passed explicitly (not as
    :class:`VibroParams`) so that a caller may evaluate the equations with modified forcing
    coefficients.  At ``a <= TINY_AMPLITUDE`` psi is taken as 0 and ``u`` as ``2 sgn V``.

    Returns ``(V', p', q')``; the arguments broadcast against each other.
    """
    a = np.hypot(p, q)
    small = a <= TINY_AMPLITUDE
    a_safe = np.where(small, 1.0, a)
    c_psi = np.where(small, 1.0, p / a_safe)
    s_psi = np.where(small, 0.0, q / a_safe)
    u = np.where(small, np.sign(V) * 2.0, V / (SQRT2 * a_safe))
    arc, w = _inner_terms(u)
    uc = np.clip(u, -1.0, 1.0)
    s_chi = np.sin(chi)
    return cartesian_terms(arc, w, uc, a, c_psi, s_psi, s_chi, mean_detuning, eps, alpha, beta)


@nb.njit(cache=True)
def averaged_rhs_cartesian_one(V, p, q, s_chi, mean_detuning, eps, alpha, beta):
    """:func:`averaged_rhs_cartesian` (eqs. 19-21) for one state, compiled, given
    ``s_chi = sin(chi)``: the same operations in the same order (numba does not reassociate
    without fastmath), so the two agree to the last bit wherever numpy's and the C library's
    sin / asin / hypot do.  The averaged MPC's compiled prediction calls it."""
    a = math.hypot(p, q)
    if a <= TINY_AMPLITUDE:
        c_psi = 1.0
        s_psi = 0.0
        u = np.sign(V) * 2.0
    else:
        c_psi = p / a
        s_psi = q / a
        u = V / (SQRT2 * a)
    uc = min(max(u, -1.0), 1.0)
    arc = math.asin(uc)
    w = math.sqrt(max(1.0 - uc * uc, 0.0))
    return cartesian_terms_compiled(arc, w, uc, a, c_psi, s_psi, s_chi, mean_detuning, eps, alpha, beta)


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


def _checked_start(
    params: VibroParams,
    phi0: float,
    detuning_sign: int,
    t_eval: ArrayLike,
    V0: float,
    a0: float,
    psi0: float | None,
    detunings: tuple[float, float] | None,
    amplitude_floor: float,
) -> tuple[NDArray[np.float64], list[float], tuple[float, float]]:
    """The checked inputs of :func:`integrate_averaged`: sample times, the start
    ``[V, a, psi, chi]`` (``chi(0) = phi0 / 2``, eq. 23) and the signed detunings."""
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

    return times, [float(V0), float(a0), float(psi0), chi0], (d1, d2)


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

    From rest (``a = 0``, where psi is singular) the only trajectory of the averaged field leaves
    along ``psi = 0`` (``pi`` if ``sin chi < 0``) with ``V' = 0``, hence the defaults ``V0 = 0``,
    ``psi0 = 0`` (or pi) and a small ``a0`` (``DEFAULT_START_AMPLITUDE``); derivation in
    ``docs/averaged_model.md``.  The start is mildly stiff, hence the default LSODA.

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
    times, start, (d1, d2) = _checked_start(
        params, phi0, detuning_sign, t_eval, V0, a0, psi0, detunings, amplitude_floor
    )
    floor = float(amplitude_floor)

    def collapse(t: float, y: NDArray[np.float64], *_: object) -> float:
        return float(y[1] - floor)

    collapse.terminal = True  # type: ignore[attr-defined]
    collapse.direction = -1  # type: ignore[attr-defined]

    sol = _solve_ivp(
        averaged_rhs,
        (0.0, float(times[-1])),
        start,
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
