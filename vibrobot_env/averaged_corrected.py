"""A corrected averaged model of the robot (issue 23), beside the paper's (:mod:`vibrobot_env.averaged`).

The paper's first-order averaging (eqs. 13-35) assumes ``eps beta = m/(M+m) = O(eps)``, puts
``nu^2 = 2`` into the forcing and the normal force, and drops the response of the bodies at the
rotor frequency.  This model keeps all three and treats only the friction as small:

* the linear part of eqs. (6) is solved exactly: the midpoint ``X = (x1+x2)/2`` carries the
  rotor-frequency ripple ``X_r' = eps beta nu cos(chi) sin(theta)`` (both rotors turn the same
  way, so the ripple does not cancel), and the spring mode ``y = (x2-x1)/2`` is written in the
  basis of the *true* rotor speed ``nu = sqrt(2) + eps Delta``:
  ``y = a cos(theta - psi)``, ``y' = -a nu sin(theta - psi)``, ``theta = nu t + phi0/2`` the
  mean rotor phase, ``chi = phi0/2``;
* the Coulomb force ``-eps n_i sgn(x_i')`` (``n_i = 1 - alpha nu^2 sin(phi_i)``) is averaged over
  one rotor period with the body velocities ``x_i' = V + X_r' -+ y'``, each a constant plus one
  harmonic, so the averages are closed forms (:func:`sign_harmonics`); this is where the drift
  comes from: the ripple and the normal-force modulation are in phase, so friction is weaker
  while a body moves forwards and the robot creeps forwards even at ``phi0 = 0``.

The slow state is ``(V, a, psi)`` (same meaning as in the paper's model; in the exact motion
``a`` and ``psi`` are the amplitude and phase of the first rotor harmonic of ``y``).  Internally
the Cartesian form ``(V, c, d) = (V, a cos psi, a sin psi)`` is used: it is smooth at ``a = 0``,
so a transient can start exactly from rest.  Derivation, every assumption with its size at the
prototype, and what is still neglected: ``docs/averaged_model.md``, section "A corrected
averaged model".  Nothing here is fitted to the exact plant, and nothing runs it.

Public API (what a controller needs):

* :func:`corrected_steady_state` -> :class:`CorrectedSteadyState` (velocity, amplitude, psi);
* :func:`corrected_steady_velocity` (vectorized, interpolated on a cached table);
* :func:`corrected_controls_for_velocity` -> :class:`vibrobot_env.controls.Controls`;
* :func:`corrected_rhs` / :func:`corrected_rhs_cartesian`: the slow dynamics for an
  integrator or an MPC; :func:`corrected_start_state` (the exact rest start);
  :func:`integrate_corrected`; :func:`body_velocity_amplitudes` (to detect a body at rest).

Refined steady states (more rotor harmonics, ~40 ms each):
:func:`vibrobot_env.harmonic_balance.harmonic_balance_steady_state`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numba as nb
import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.controls import Controls
from vibrobot_env.params import VibroParams, check_detuning_sign, check_phase_shift

__all__ = [
    "BRANCH_NODES",
    "STICK_GUARD",
    "CorrectedBranch",
    "CorrectedSteadyState",
    "CorrectedTrajectory",
    "body_velocity_amplitudes",
    "corrected_branch",
    "corrected_controls_for_velocity",
    "corrected_rhs",
    "corrected_rhs_cartesian",
    "corrected_rhs_cartesian_one",
    "corrected_start_state",
    "corrected_steady_state",
    "corrected_steady_velocity",
    "drift_velocity",
    "friction_moments_one",
    "integrate_corrected",
    "sign_harmonics",
    "sign_harmonics_one",
]

SQRT2 = math.sqrt(2.0)
PI = math.pi

#: Nodes of the cached steady-state table (:func:`corrected_branch`), uniform on [0, pi].
BRANCH_NODES = 181


# ================================================================== friction averages
@nb.njit(cache=True)
def sign_harmonics_one(V: float, P: float, Q: float) -> tuple[float, complex, complex]:
    """Fourier coefficients of ``s(theta) = sgn(V + P sin(theta) + Q cos(theta))`` for one
    ``(V, P, Q)``, compiled: ``(<s>, <s e^{-i theta}>, <s e^{-2 i theta}>)`` (averages over one
    period).  With ``R = hypot(P, Q)``, ``eta = atan2(Q, P)``, ``tau = theta + eta`` and
    ``u = clip(V/R, -1, 1)``, ``p = arcsin u``, ``w = sqrt(1 - u^2)``: ``s = (2/pi) p + (4/pi) w
    sin(tau) + (4/pi) u w cos(2 tau) + ...`` (``s`` depends on ``sin(tau)`` only), hence
    ``<s> = 2p/pi``, ``<s e^{-i theta}> = (2 w / (i pi)) e^{i eta}``,
    ``<s e^{-2 i theta}> = (2 u w / pi) e^{2 i eta}``.  ``R = 0`` gives ``s = sgn(V)``."""
    R = math.hypot(P, Q)
    if R == 0.0:
        s = 0.0 if V == 0.0 else math.copysign(1.0, V)
        return s, 0j, 0j
    u = min(1.0, max(-1.0, V / R))
    w = math.sqrt(max(1.0 - u * u, 0.0))
    e = complex(P, Q) / R  # e^{i eta}
    return (2.0 / PI) * math.asin(u), (-2j / PI) * w * e, (2.0 / PI) * u * w * e * e


@nb.njit(cache=True)
def _sign_harmonics_many(V, P, Q, s0, s1, s2):
    for k in range(V.size):
        s0[k], s1[k], s2[k] = sign_harmonics_one(V[k], P[k], Q[k])


def sign_harmonics(
    V: ArrayLike, P: ArrayLike, Q: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.complex128], NDArray[np.complex128]]:
    """:func:`sign_harmonics_one` on arrays (broadcast together)."""
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (V, P, Q)))
    shape = arrays[0].shape
    V, P, Q = (np.array(x, dtype=float).reshape(-1) for x in arrays)  # contiguous copies
    s0 = np.empty(V.size)
    s1 = np.empty(V.size, dtype=complex)
    s2 = np.empty(V.size, dtype=complex)
    _sign_harmonics_many(V, P, Q, s0, s1, s2)
    return s0.reshape(shape), s1.reshape(shape), s2.reshape(shape)


@nb.njit(cache=True)
def friction_moments_one(V: float, P: float, Q: float, an: float, ep: complex) -> tuple[float, complex]:
    """``(<n s>, <n s e^{-i theta}>)`` of one body, compiled: ``n = 1 - an sin(theta + phase)``
    (``ep = e^{i phase}``) and ``s = sgn(V + P sin(theta) + Q cos(theta))``, from
    ``<s sin(theta+phase) e^{-i m theta}> = (e^{i phase} S_{m-1} - e^{-i phase} S_{m+1}) / (2i)``."""
    s0, s1, s2 = sign_harmonics_one(V, P, Q)
    m0 = s0 - an * ((ep * s1.conjugate() - ep.conjugate() * s1) / 2j).real
    m1 = s1 - an * (ep * s0 - ep.conjugate() * s2) / 2j
    return m0, m1


@nb.njit(cache=True)
def corrected_rhs_cartesian_one(eps, beta, an, nu, kappa, r, chi, V, c, d):
    """:func:`corrected_rhs_cartesian` (docs/averaged_model.md, step 5) for one state,
    compiled: ``(V', c', d')`` from ``eps``, ``beta``, ``an = alpha nu^2``, the rotor speed
    ``nu``, ``kappa = (nu^2 - 2)/2``, the ripple ``r = eps beta nu cos(chi)`` and
    ``chi = phi0/2`` (any real chi: the arguments are taken as they are, so a caller may slew
    chi within a step).  The one implementation of the equations: the array form, the
    Newton solver and the corrected MPC's prediction call it."""
    e1 = complex(math.cos(chi), -math.sin(chi))  # e^{i phase} of body 1 (phase -chi)
    e2 = e1.conjugate()
    m0_1, m1_1 = friction_moments_one(V, r + nu * c, -nu * d, an, e1)
    m0_2, m1_2 = friction_moments_one(V, r - nu * c, nu * d, an, e2)
    W = 0.5j * eps * beta * nu * nu * math.sin(chi) - 0.5 * eps * (m1_2 - m1_1)
    dA = (1j / nu) * (kappa * complex(c, d) + W.conjugate())
    return -0.5 * eps * (m0_1 + m0_2), dA.real, dA.imag


@nb.njit(cache=True)
def _rhs_many(eps, beta, an, nu, kappa, r, chi, V, c, d, out):
    for k in range(V.size):
        out[0, k], out[1, k], out[2, k] = corrected_rhs_cartesian_one(
            eps, beta, an, nu, kappa, r, chi, V[k], c[k], d[k]
        )


def _basis(params: VibroParams, detuning_sign: int, true_rotor_speed: bool) -> tuple[float, float]:
    """``(nu, kappa)``: the rotor speed used in the forcing, the normal force and the basis, and
    ``kappa = (nu^2 - 2)/2`` (detuning term).  ``true_rotor_speed=False`` is the paper's
    first-order choice ``nu = sqrt 2``, ``kappa = sqrt(2) eps Delta``."""
    if true_rotor_speed:
        nu = params.rotor_speed(detuning_sign)
        return nu, 0.5 * (nu * nu - 2.0)
    return SQRT2, SQRT2 * params.eps * params.delta * detuning_sign


def corrected_rhs_cartesian(
    params: VibroParams,
    state: ArrayLike,
    phi0: float,
    detuning_sign: int,
    *,
    rotor_ripple: bool = True,
    true_rotor_speed: bool = True,
) -> NDArray[np.float64]:
    """Slow dynamics in Cartesian amplitude coordinates: ``d(V, c, d)/dt``.

    ``state = (V, c, d)`` with ``c + i d = a e^{i psi}`` (shape ``(3, ...)`` evaluates many
    states at once).  With ``A = c + i d``, ``theta`` the mean rotor phase and
    ``W = <(rotor force + friction of the spring mode) e^{-i theta}>``::

        V' = -(eps/2) (<n1 s1> + <n2 s2>)
        A' = (i / nu) (kappa A + conj(W)),   kappa = (nu^2 - 2)/2,
        W  = i eps beta nu^2 sin(chi) / 2 - (eps/2) (<n2 s2 e^{-i theta}> - <n1 s1 e^{-i theta}>),

    where ``s_i = sgn(x_i')``, ``x_1' = V + r sin(theta) + nu (c sin(theta) - d cos(theta))``,
    ``x_2' = V + r sin(theta) - nu (c sin(theta) - d cos(theta))``, ``r = eps beta nu cos(chi)``
    (the rotor ripple of X'), ``n_i = 1 - alpha nu^2 sin(theta -+ chi)``, ``chi = phi0/2``.

    ``rotor_ripple=False`` drops ``r``; ``true_rotor_speed=False`` uses ``nu = sqrt 2`` (both
    off: the paper's equations (19)-(21), derived form).  The two switches exist to show what
    each correction contributes; a controller should leave them on.
    """
    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    x = np.asarray(state, dtype=float)
    nu, kappa = _basis(params, sign, true_rotor_speed)
    eps, chi = params.eps, 0.5 * phi0
    r = eps * params.beta * nu * math.cos(chi) if rotor_ripple else 0.0
    an = params.alpha * nu * nu
    if x.shape == (3,):
        return np.array(
            corrected_rhs_cartesian_one(eps, params.beta, an, nu, kappa, r, chi, x[0], x[1], x[2])
        )
    if x.ndim == 0 or x.shape[0] != 3:
        raise ValueError(f"state must have shape (3, ...), got {x.shape}")
    flat = np.ascontiguousarray(x.reshape(3, -1))
    out = np.empty(flat.shape)
    _rhs_many(eps, params.beta, an, nu, kappa, r, chi, flat[0].copy(), flat[1].copy(), flat[2].copy(), out)
    return out.reshape(x.shape)


def corrected_rhs(
    params: VibroParams,
    state: ArrayLike,
    phi0: float,
    detuning_sign: int,
    *,
    rotor_ripple: bool = True,
    true_rotor_speed: bool = True,
) -> NDArray[np.float64]:
    """Slow dynamics ``d(V, a, psi)/dt`` of the corrected model at the controls
    ``(phi0, detuning_sign)`` (held fixed); ``state = (V, a, psi)``, ``a > 0`` (shape
    ``(3, ...)`` allowed).  Polar form of :func:`corrected_rhs_cartesian` (``psi'`` is singular
    at ``a = 0``: start transients from rest with the Cartesian form or
    :func:`integrate_corrected`).  Returns NaN rows where ``a <= 0``.
    """
    V, a, psi = np.asarray(state, dtype=float)
    c, d = a * np.cos(psi), a * np.sin(psi)
    dV, dc, dd = corrected_rhs_cartesian(
        params,
        np.stack([V, c, d]),
        phi0,
        detuning_sign,
        rotor_ripple=rotor_ripple,
        true_rotor_speed=true_rotor_speed,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = a > 0.0
        da = np.where(ok, (c * dc + d * dd) / np.where(ok, a, 1.0), np.nan)
        dpsi = np.where(ok, (c * dd - d * dc) / np.where(ok, a * a, 1.0), np.nan)
    return np.stack([dV, da, dpsi]).astype(float)


#: :func:`integrate_corrected` stops when a body's velocity ``V + P sin(theta) + Q cos(theta)``
#: comes within ``STICK_GUARD * eps beta nu`` of zero as a whole (``hypot(V, hypot(P, Q))``): the
#: body then stands still, which the stick-free model cannot resolve.  At the regular steady
#: states of the prototype and the randomisation box (phi0 >= 0.3) this distance is >= 0.068.
STICK_GUARD = 0.03


def body_velocity_amplitudes(
    params: VibroParams, state: ArrayLike, phi0: float, detuning_sign: int
) -> NDArray[np.float64]:
    """``(R1, R2)``: amplitudes of the rotor harmonic of the bodies' velocities
    ``x_i' = V + P_i sin(theta) + Q_i cos(theta)`` in the Cartesian state ``(V, c, d)``.

    ``V = 0`` together with ``R_i = 0`` is where body i stands still: the corrected model's
    friction average is discontinuous there and the stick-free model does not apply (see
    :class:`CorrectedBranch`).  A controller can use this to detect that regime."""
    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    _, c, d = np.asarray(state, dtype=float)
    nu = params.rotor_speed(sign)
    r = params.eps * params.beta * nu * math.cos(0.5 * phi0)
    return np.stack([np.hypot(r + nu * c, nu * d), np.hypot(r - nu * c, nu * d)])


def corrected_start_state(params: VibroParams, phi0: float, detuning_sign: int) -> NDArray[np.float64]:
    """The Cartesian slow state ``(V, c, d)`` of the exact rest start (``x_i = x_i' = 0``,
    ``phi1 = 0``, ``phi2 = phi0``): ``a = 0`` and ``X' = V + X_r' = 0``, i.e.
    ``V = -eps beta nu cos(chi) sin(chi) = -(eps beta nu / 2) sin(phi0)``."""
    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    nu = params.rotor_speed(sign)
    return np.array([-0.5 * params.eps * params.beta * nu * math.sin(phi0), 0.0, 0.0])


def drift_velocity(params: VibroParams, detuning_sign: int) -> float:
    """Steady velocity at ``phi0 = 0`` (no spring-mode forcing, ``a = 0``): the pure drift.

    Both bodies move with ``x' = V + r sin(theta)``, ``r = eps beta nu``, and
    ``<n s> = (2/pi)[arcsin u - alpha nu^2 sqrt(1-u^2)] = 0``, ``u = V/r``; so
    ``V = r sin(p)`` with ``p = alpha nu^2 cos(p)`` (one root in (0, pi/2)).
    """
    from scipy.optimize import brentq

    nu = params.rotor_speed(check_detuning_sign(detuning_sign))
    k = params.alpha * nu * nu
    p = brentq(lambda x: x - k * math.cos(x), 0.0, 0.5 * PI, xtol=1e-15)
    return params.eps * params.beta * nu * math.sin(p)


# ====================================================================== steady states
@dataclass(frozen=True)
class CorrectedSteadyState:
    """An equilibrium of the corrected slow dynamics.

    Attributes
    ----------
    velocity: steady mean velocity V of the midpoint [l / time unit].
    amplitude: a, amplitude of the rotor harmonic of the half deflection ``(x2 - x1)/2``.
    psi: phase psi [rad] in (-pi, pi]: ``(x2 - x1)/2 ~ a cos(nu t + phi0/2 - psi)``.
    stable: every eigenvalue of the Cartesian Jacobian has negative real part.
    eigenvalues: those eigenvalues (rates per dimensionless time).
    residual: max-norm of the right-hand side at the returned state.
    phi0, detuning_sign: the controls it belongs to.
    """

    velocity: float
    amplitude: float
    psi: float
    stable: bool
    eigenvalues: tuple[complex, ...]
    residual: float
    phi0: float
    detuning_sign: int


def _field(params: VibroParams, phi0: float, sign: int):
    """``x -> corrected_rhs_cartesian(params, x, phi0, sign)`` for one state (scalar fast path,
    constants computed once)."""
    nu, kappa = _basis(params, sign, True)
    chi = 0.5 * phi0
    r = params.eps * params.beta * nu * math.cos(chi)
    consts = (params.eps, params.beta, params.alpha * nu * nu, nu, kappa, r, chi)

    def fun(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array(corrected_rhs_cartesian_one(*consts, x[0], x[1], x[2]))

    return fun


def _jacobian(fun, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Central-difference Jacobian of ``fun`` at ``x`` (steps ``1e-6 max(1, |x_j|)``)."""
    jac = np.empty((3, 3))
    for j in range(3):
        h = 1e-6 * max(1.0, abs(x[j]))
        xp, xm = x.copy(), x.copy()
        xp[j] += h
        xm[j] -= h
        jac[:, j] = (fun(xp) - fun(xm)) / (2.0 * h)
    return jac


def _solve(
    params: VibroParams,
    phi0: float,
    sign: int,
    guess: NDArray[np.float64],
    jac: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], float]:
    """Chord-Newton iteration from ``guess``: the Jacobian ``jac`` (default: at the guess) is
    kept while each step reduces the residual by half; otherwise it is recomputed at the current
    point, and with a fresh Jacobian the step is halved until the residual decreases."""
    fun = _field(params, phi0, sign)
    x = np.array(guess, dtype=float)
    f = fun(x)
    fresh = jac is None
    J = _jacobian(fun, x) if jac is None else jac
    tol = 1e-13 * params.eps
    for _ in range(60):
        norm = float(np.max(np.abs(f)))
        if norm < tol:
            break
        try:
            step = np.linalg.solve(J, -f)
        except np.linalg.LinAlgError:
            if fresh:
                break
            J, fresh = _jacobian(fun, x), True
            continue
        t, accepted = 1.0, False
        for _ in range(1 if not fresh else 30):
            xn = x + t * step
            fn = fun(xn)
            if float(np.max(np.abs(fn))) < (0.5 if not fresh else 1.0) * norm:
                accepted = True
                break
            t *= 0.5
        if accepted:
            x, f = xn, fn
        elif fresh:
            break
        else:
            J, fresh = _jacobian(fun, x), True
    return x, float(np.max(np.abs(f)))


def _linear_guess(params: VibroParams, phi0: float, sign: int) -> NDArray[np.float64]:
    """Frictionless resonant response ``a = eps beta nu^2 sin(chi) / (nu^2 - 2)`` at
    ``psi = pi/2`` (``y = a sin(theta)``) scaled by 1/2 for friction, ``V = 0``."""
    nu = params.rotor_speed(sign)
    a = 0.5 * params.eps * params.beta * nu * nu * math.sin(0.5 * phi0) / (nu * nu - 2.0)
    return np.array([0.0, 0.0, a])


def _make_state(params: VibroParams, x: NDArray[np.float64], res: float, phi0: float, sign: int):
    eig = np.linalg.eigvals(_jacobian(_field(params, phi0, sign), x))
    a = float(math.hypot(x[1], x[2]))
    return CorrectedSteadyState(
        velocity=float(x[0]),
        amplitude=a,
        psi=float(math.atan2(x[2], x[1])),
        stable=bool(np.all(eig.real < 0.0)),
        eigenvalues=tuple(complex(e) for e in eig),
        residual=res,
        phi0=phi0,
        detuning_sign=sign,
    )


@dataclass(frozen=True)
class CorrectedBranch:
    """The corrected model's steady states on a uniform phi0 grid (:func:`corrected_branch`).

    Arrays ``(2, n)``: row 0 detuning sign +1, row 1 sign -1; ``cartesian`` is ``(2, 3, n)``
    (V, c, d).  ``regular`` is False at nodes where no regular steady state was found (NaN
    there): the continuation ran into a point where a body's velocity harmonic vanishes
    (``|r -+ nu A| = 0``, the body moves at the constant V and, at V = 0, sticks), which the
    stick-free averaged model cannot resolve.  ``stable`` flags each regular node.
    """

    params: VibroParams
    phi0_grid: NDArray[np.float64]
    velocity: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    psi: NDArray[np.float64]
    cartesian: NDArray[np.float64]
    regular: NDArray[np.bool_]
    stable: NDArray[np.bool_]

    @staticmethod
    def row(detuning_sign: int) -> int:
        return 0 if check_detuning_sign(detuning_sign) == 1 else 1

    def segments(self, detuning_sign: int) -> list[tuple[int, int]]:
        """Maximal runs ``(i0, i1)`` (inclusive) of regular nodes of one branch."""
        ok = self.regular[self.row(detuning_sign)]
        out, k = [], 0
        while k < ok.size:
            if ok[k]:
                k1 = k
                while k1 + 1 < ok.size and ok[k1 + 1]:
                    k1 += 1
                out.append((k, k1))
                k = k1 + 1
            else:
                k += 1
        return out


def _continue(
    params: VibroParams, grid: NDArray[np.float64], sign: int, order: range, x: NDArray[np.float64]
) -> dict[int, tuple[NDArray[np.float64], bool]]:
    """Natural-parameter continuation over ``grid[order]`` from the guess ``x``; stops at the
    first node where Newton fails.  Returns ``{node: (state, stable)}``."""
    out: dict[int, tuple[NDArray[np.float64], bool]] = {}
    jac = None
    for k in order:
        x, res = _solve(params, float(grid[k]), sign, x, jac)
        if not res < 1e-9 * params.eps:
            break
        jac = _jacobian(_field(params, float(grid[k]), sign), x)
        out[k] = (x, bool(np.all(np.linalg.eigvals(jac).real < 0.0)))
    return out


@lru_cache(maxsize=64)
def corrected_branch(params: VibroParams) -> CorrectedBranch:
    """Steady states on :data:`BRANCH_NODES` uniform nodes of [0, pi], both signs.

    Continuation from phi0 = pi (start: the frictionless resonant response
    ``a = eps beta nu^2 / (nu^2 - 2)``, halved) downwards, and from phi0 = 0 (the drift state
    ``a = 0``, :func:`drift_velocity`) upwards, each until Newton fails; nodes neither reaches are
    not ``regular``.  Cached per params (0.2-0.5 s to build)."""
    grid = np.linspace(0.0, PI, BRANCH_NODES)
    n = grid.size
    cart = np.full((2, 3, n), np.nan)
    regular = np.zeros((2, n), dtype=bool)
    stable = np.zeros((2, n), dtype=bool)
    for r, sign in enumerate((1, -1)):
        found = _continue(params, grid, sign, range(n - 1, -1, -1), _linear_guess(params, PI, sign))
        if 0 not in found:
            low = _continue(params, grid, sign, range(n), np.array([drift_velocity(params, sign), 0.0, 0.0]))
            found.update({k: v for k, v in low.items() if k not in found})
        for k, (x, st) in found.items():
            cart[r, :, k], regular[r, k], stable[r, k] = x, True, st
    return CorrectedBranch(
        params=params,
        phi0_grid=grid,
        velocity=cart[:, 0].copy(),
        amplitude=np.hypot(cart[:, 1], cart[:, 2]),
        psi=np.arctan2(cart[:, 2], cart[:, 1]),
        cartesian=cart,
        regular=regular,
        stable=stable,
    )


def _interpolants(br: CorrectedBranch, sign: int) -> list[tuple[int, int, object]]:
    """PCHIP interpolants of the velocity on each regular segment (>= 2 nodes) of a branch."""
    from scipy.interpolate import PchipInterpolator

    r = br.row(sign)
    return [
        (a, b, PchipInterpolator(br.phi0_grid[a : b + 1], br.velocity[r, a : b + 1]))
        for a, b in br.segments(sign)
        if b > a
    ]


def _reduce_phi0(phi0: NDArray[np.float64]) -> NDArray[np.float64]:
    """Map phi0 to [0, pi]: ``phi0 -> -phi0`` swaps the bodies' roles and ``phi0 -> phi0 + 2 pi``
    is the same rotor arrangement; both leave V and a unchanged and shift psi by pi."""
    r = np.mod(phi0, 2.0 * PI)
    return np.where(r > PI, 2.0 * PI - r, r)


def corrected_steady_state(params: VibroParams, phi0: float, detuning_sign: int) -> CorrectedSteadyState:
    """The steady state of the corrected model at ``(phi0, detuning_sign)``.

    Solved by Newton from the cached branch table (:func:`corrected_branch`), so the first call
    per params builds the table (~0.1 s) and later calls cost ~1 ms.  ``psi`` refers to the
    given phi0 (for phi0 outside [0, pi] the state is computed at that phi0 directly).

    Raises ValueError for a bad sign or non-finite phi0, or if Newton does not converge.
    """
    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    br = corrected_branch(params)
    ref = float(_reduce_phi0(np.asarray(phi0)))
    r = br.row(sign)
    ok = br.regular[r]
    if not ok.any():
        raise ValueError(f"the corrected model has no regular steady state for {params!r}, sign {sign}")
    g = br.phi0_grid[ok]
    guess = np.array([np.interp(ref, g, br.cartesian[r, i, ok]) for i in range(3)])
    if math.sin(0.5 * phi0) < 0.0:  # phi0 -> -phi0 or phi0 + 2 pi: same V and a, psi + pi
        guess[1:] *= -1.0
    x, res = _solve(params, phi0, sign, guess)
    if not res < 1e-9 * params.eps:
        parts = [
            (round(float(br.phi0_grid[a]), 4), round(float(br.phi0_grid[b]), 4)) for a, b in br.segments(sign)
        ]
        raise ValueError(
            f"corrected steady state not found at phi0 = {phi0!r}, detuning_sign = {sign} "
            f"(residual {res:.3g}); the regular part of the branch is phi0 in {parts}"
            " (outside it a body's velocity harmonic vanishes and the body sticks, which this "
            "stick-free model does not resolve)"
        )
    return _make_state(params, x, res, phi0, sign)


def corrected_steady_velocity(
    params: VibroParams, phi0: ArrayLike, detuning_sign: ArrayLike
) -> float | NDArray[np.float64]:
    """Steady velocity of the corrected model, vectorized over ``phi0`` and ``detuning_sign``:
    PCHIP interpolation of the cached table (:func:`corrected_branch`); differs from
    :func:`corrected_steady_state` by < 1e-4 at the prototype (tested).  NaN where the branch
    has no regular steady state (see :class:`CorrectedBranch`)."""
    phis = np.asarray(phi0, dtype=float)
    if not np.all(np.isfinite(phis)):
        raise ValueError(f"phi0 must be finite, got {phis[~np.isfinite(phis)].flat[0]!r}")
    signs = np.asarray(detuning_sign)
    bad = (signs != 1) & (signs != -1)
    if np.any(bad):
        raise ValueError(f"detuning_sign must be +1 or -1, got {signs[bad].flat[0]!r}")
    br = corrected_branch(params)
    ref = _reduce_phi0(phis)
    shape = np.broadcast_shapes(signs.shape, ref.shape)
    ref, signs = np.broadcast_to(ref, shape), np.broadcast_to(signs, shape)
    out = np.full(shape, np.nan)
    g = br.phi0_grid
    for sign in (1, -1):
        for a, b, f in _interpolants(br, sign):
            m = (signs == sign) & (ref >= g[a]) & (ref <= g[b])
            out[m] = f(ref[m])
    return float(out) if out.ndim == 0 else out


# ========================================================================== inverse
def _monotone_runs(v: NDArray[np.float64]) -> list[tuple[int, int]]:
    """Maximal strictly monotone node runs ``(i0, i1)`` of ``v``."""
    d = np.sign(np.diff(v))
    runs, i0 = [], 0
    for i in range(1, d.size + 1):
        if i == d.size or d[i] != d[i0]:
            if d[i0] != 0.0:
                runs.append((i0, i))
            i0 = i
    return runs


def corrected_controls_for_velocity(params: VibroParams, v_target: ArrayLike) -> Controls:
    """Invert the corrected model: ``(phi0, detuning_sign)`` whose corrected steady velocity is
    ``v_target`` (scalar or array; :class:`~vibrobot_env.controls.Controls` of its shape).

    Same rule as the exact map's :meth:`~vibrobot_env.exact_map.VelocityMap.controls_for`:
    each branch is split into maximal monotone runs of the table; the *primary* run contains the
    maximum-speed node (phi0 = pi).  The forward branch (largest velocity, +1 at the prototype)
    serves ``v_target >= 0``, the backward branch ``v_target < 0``; primary runs first, then the
    other runs (larger phi0 first), then the other branch; a target no run covers gets the
    nearest node's controls with ``saturated = True``.  Within a run the PCHIP interpolant is
    inverted by bisection, so ``corrected_steady_velocity(controls) == v_target`` to ~1e-12.

    Raises ValueError for non-finite targets.
    """
    t = np.asarray(v_target, dtype=float)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"v_target must be finite, got {t[~np.isfinite(t)].flat[0]!r}")
    br = corrected_branch(params)
    g, vg = br.phi0_grid, br.velocity
    pieces = []  # (row, i0, i1, primary, interpolant)
    for r, sign in enumerate((1, -1)):
        j = int(np.nanargmax(np.abs(vg[r])))
        for s0, s1, f in _interpolants(br, sign):
            for a, b in _monotone_runs(vg[r, s0 : s1 + 1]):
                pieces.append((r, s0 + a, s0 + b, s0 + a <= j <= s0 + b, f))
    forward = int(np.nanargmax(np.nanmax(vg, axis=1)))
    backward = int(np.nanargmin(np.nanmin(vg, axis=1)))
    flat = t.reshape(-1)
    phi = np.zeros(flat.size)
    row = np.zeros(flat.size, dtype=np.int64)
    done = np.zeros(flat.size, dtype=bool)
    for pref, select in ((forward, flat >= 0.0), (backward, flat < 0.0)):
        for r, a, b, _, f in sorted(pieces, key=lambda p: (not p[3], p[0] != pref, -g[p[1]])):
            lo_v, hi_v = sorted((vg[r, a], vg[r, b]))
            m = select & ~done & (flat >= lo_v) & (flat <= hi_v)
            if not m.any():
                continue
            lo = np.full(m.sum(), g[a])
            hi = np.full(m.sum(), g[b])
            increasing = vg[r, b] > vg[r, a]
            target = flat[m]
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                below = (f(mid) < target) == increasing
                lo = np.where(below, mid, lo)
                hi = np.where(below, hi, mid)
            phi[m] = 0.5 * (lo + hi)
            row[m] = r
            done |= m
    saturated = ~done
    for i in np.flatnonzero(saturated):
        row[i], j = divmod(int(np.nanargmin(np.abs(vg.reshape(-1) - flat[i]))), g.size)
        phi[i] = g[j]
    sign = np.where(row == 0, 1, -1).astype(np.int64)
    if t.ndim == 0:
        return Controls(phi0=float(phi[0]), detuning_sign=int(sign[0]), saturated=bool(saturated[0]))
    return Controls(
        phi0=phi.reshape(t.shape), detuning_sign=sign.reshape(t.shape), saturated=saturated.reshape(t.shape)
    )


# ========================================================================= transients
@dataclass(frozen=True)
class CorrectedTrajectory:
    """A solution of the corrected slow dynamics sampled at ``t``: ``velocity`` V(t),
    ``amplitude`` a(t), ``psi`` (t) [rad, in (-pi, pi]], and the Cartesian ``cartesian``
    (3, len(t)) = (V, a cos psi, a sin psi).

    ``body_stuck`` is True if the integration stopped at ``stuck_time`` because a body came to a
    standstill (:data:`STICK_GUARD`); the arrays then end there."""

    t: NDArray[np.float64]
    velocity: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    psi: NDArray[np.float64]
    cartesian: NDArray[np.float64]
    body_stuck: bool = False
    stuck_time: float | None = None


def integrate_corrected(
    params: VibroParams,
    phi0: float,
    detuning_sign: int,
    t_eval: ArrayLike,
    state0: ArrayLike | None = None,
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> CorrectedTrajectory:
    """Integrate :func:`corrected_rhs_cartesian` from ``t = 0`` (``solve_ivp``, RK45; the
    Cartesian field is bounded and continuous at ``a = 0``).  Stops early, with
    ``body_stuck = True``, where a body comes to a standstill (:data:`STICK_GUARD`): the field is
    discontinuous there and an adaptive solver would stall.

    ``state0`` is a Cartesian ``(V, c, d)``; default :func:`corrected_start_state` (the exact
    rest start).  ``t_eval``: non-decreasing sample times >= 0 ending after 0.
    """
    from scipy.integrate import solve_ivp

    sign = check_detuning_sign(detuning_sign)
    phi0 = check_phase_shift(phi0)
    times = np.asarray(t_eval, dtype=float)
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
        raise ValueError(f"t_eval must be a non-empty finite 1-D array, got {t_eval!r}")
    if times[0] < 0.0 or np.any(np.diff(times) < 0.0) or times[-1] <= 0.0:
        raise ValueError("t_eval must be >= 0, non-decreasing and end after t = 0")
    x0 = corrected_start_state(params, phi0, sign) if state0 is None else np.asarray(state0, dtype=float)
    if x0.shape != (3,) or not np.all(np.isfinite(x0)):
        raise ValueError(f"state0 must be a finite Cartesian (V, c, d), got {state0!r}")
    guard = STICK_GUARD * params.eps * params.beta * params.rotor_speed(sign)

    def standstill(_t: float, y: NDArray[np.float64]) -> float:
        return float(np.min(np.hypot(y[0], body_velocity_amplitudes(params, y, phi0, sign))) - guard)

    standstill.terminal = True  # type: ignore[attr-defined]
    standstill.direction = -1  # type: ignore[attr-defined]
    sol = solve_ivp(
        lambda _t, y: corrected_rhs_cartesian(params, y, phi0, sign),
        (0.0, float(times[-1])),
        x0,
        t_eval=times,
        events=standstill,
        rtol=rtol,
        atol=atol,
    )
    if sol.status < 0:
        raise ValueError(f"corrected slow dynamics: integration failed: {sol.message}")
    y = sol.y
    stuck = sol.status == 1
    return CorrectedTrajectory(
        t=sol.t,
        velocity=y[0],
        amplitude=np.hypot(y[1], y[2]),
        psi=np.arctan2(y[2], y[1]),
        cartesian=y,
        body_stuck=stuck,
        stuck_time=float(sol.t_events[0][0]) if stuck else None,
    )
