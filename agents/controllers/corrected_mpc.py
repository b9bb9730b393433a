"""A deployable MPC on the corrected slow dynamics of (V, a, psi) (issue 23), with an extended
Kalman filter as its observer.

:class:`CorrectedMPCController` keeps the averaged MPC's horizon, cost, plan search
(:func:`agents.controllers.mpc_common.search_plans`) and decision loop
(:class:`~agents.controllers.averaged_mpc.AveragedMPCController`, which it extends), and
replaces its two model-dependent parts:

Prediction model
----------------
The corrected averaged model of :mod:`vibrobot_env.averaged_corrected` (docs/averaged_model.md,
"A corrected averaged model", step 5), for the env's *nominal* parameters: Cartesian slow state
``(V, c, d) = (V, a cos psi, a sin psi)``, right-hand side
:func:`vibrobot_env.averaged_corrected.corrected_rhs_cartesian_one` (the compiled form of
:func:`~vibrobot_env.averaged_corrected.corrected_rhs_cartesian`), with the true rotor speed
``nu = sqrt(2) + sign eps delta`` of the interval's detuning sign.  Per control interval the
rotors slew the phase shift to the command by the env's own actuator plan
(:func:`vibrobot_env.envs.kernel.slew_rates`, :func:`~vibrobot_env.envs.kernel.slew_to_phase`):
rotor 2 runs ``rate`` faster for ``t_slew``.  During the slew ``chi = c/2`` moves at
``rate/2`` and the mean rotor phase ``theta`` turns ``rate/2`` faster than the model's basis,
so ``A = c + i d`` (the spring mode's phase relative to ``theta``) gains ``i (rate/2) A``.
Each piece (slew, hold) is integrated by ``substeps`` classical RK4 steps together with
``X' = V``; the interval's predicted mean velocity is ``X / duration`` (the rotor ripple
``X_r'`` averages out over the interval's whole rotor periods).

Observer: an extended Kalman filter
-----------------------------------
State ``x = (V, c, d, b)`` at the start of the last interval, ``b`` an output bias of the
velocity (what the nominal model gets wrong on this plant: a random walk, the online estimate
of the plant's velocity error), covariance ``P`` (4 x 4).  The measurements after an interval
are the observation's ``mean_velocity`` (``z_v = Vbar(x) + b``) and ``spring_amplitude`` at the
interval's end (``z_a = |A_end(x)|``, the first rotor harmonic of ``(x2 - x1)/2``), both
functions of the interval's start state.  So each step:

1. the interval map ``x -> (Vbar, |A_end|, x_end)`` and its Jacobians by forward differences
   (three more model predictions per copy);
2. the Kalman update of the start state (``S = H P H^T + R``, ``K = P H^T S^-1``, Joseph form);
3. the updated start state predicted over the interval again (``x_end``), and
   ``P <- F P F^T + Q``.

psi is never measured: it is inferred through the model's response of ``V`` and ``a`` to the
forcing, with the covariance telling how well.  The rotor phase difference is re-synchronised
to the measured folded phase shift.  Only the observation is read (nominal parameters, no
privileged state).

Online parameter estimates (options, off by default)
----------------------------------------------------
Over the randomisation box the corrected model's steady map depends mostly on
``beta / delta`` (docs/mpc.md, "Online estimates").  ``forcing_walk > 0`` adds ``theta``, the
log of a forcing scale (the model's ``beta`` is ``exp(theta) beta_nominal``), as a fifth state
of the filter (a random walk), with its Jacobian by one more forward difference; the plans,
the filter and the hold centre then use the estimate.  ``eps_walk > 0`` does the same for
the scale of ``eps``.  ``ratio_forcing`` uses the slower amplitude ratio ``g`` as the forcing
scale instead.  ``integral_gain`` adds an integral of the settled velocity error to the
cost's target, ``target_model="sine"`` continues a sinusoidal target over the horizon, and
``bias_target_band`` freezes ``b`` while the target moves.  ``alpha_walk > 0`` estimates
the scale of ``alpha`` from the velocity.  ``project_clips`` makes the filter consistent with
the clips of ``b`` and ``theta`` (:func:`project_to_bounds`), ``bias_model_settle`` freezes
``b`` while the model is in a transient, ``innovation_gate`` (with ``gate_velocity_only``)
inflates the slow state's covariance on an innovation the filter calls impossible, and
``brake_lookahead`` starts the runaway brake an interval earlier.  What each did on the tuning
episodes is in docs/mpc.md.

Supervisors
-----------
The averaged MPC's supervisors remain available through the same parameters.  By default it
keeps what this model still needs, as measured in docs/mpc.md, section "The corrected MPC":
* the amplitude cap in the plan cost (without it, 6 collisions on the default suite);
* the amplitude-gated move suppression;
* an envelope brake on a runaway only: a measured amplitude at or above 0.64 a_env that has
  also grown by 2 l over the last interval (``brake_growth``).  A fast sine of the full suite
  collided without it.

The sign dwell is off (``min_sign_hold=0``).

The cost's target is the observed target, with a ramp's slope extrapolated by one interval
(``extrapolation_steps``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

from agents.controllers.averaged_mpc import (
    N_OWN_SLOTS,
    S_AMP_OFFSET,
    S_BRAKING,
    S_C,
    S_OFFSET,
    S_P,
    S_Q,
    S_V,
    AveragedMPCController,
    unfold_phase,
)
from agents.controllers.model_based import TabulatedInverse
from agents.controllers.mpc_common import (
    N_PLAN_COMMON,
    PLAN_COST,
    PLAN_SIGN_HELD,
    PLAN_STARTED,
    MPCSettings,
    PlanStateLayout,
)
from vibrobot_env.averaged_corrected import (
    corrected_branch,
    corrected_controls_for_velocity,
    corrected_rhs_cartesian_one,
)
from vibrobot_env.envs.data_contract import (
    OBS_MEAN_VELOCITY,
    OBS_PHASE_SHIFT,
    OBS_PREVIOUS_MEAN_VELOCITY,
    OBS_SPRING_AMPLITUDE,
    OBS_TARGET_VELOCITY,
)
from vibrobot_env.envs.kernel import slew_rates, slew_to_phase
from vibrobot_env.errors import UserInputError
from vibrobot_env.params import VibroParams

__all__ = [
    "CORRECTED_MPC_SETTINGS",
    "CorrectedMPCController",
    "EstimatorOptions",
    "predict_plans_corrected",
    "project_to_bounds",
]

SQRT2 = math.sqrt(2.0)
TWO_PI = 2.0 * math.pi

#: Default search settings: the oracle's (no sign dwell; see docs/mpc.md, "The corrected MPC").
CORRECTED_MPC_SETTINGS = MPCSettings(min_sign_hold=0)

#: Covariance slots (upper triangle of the 4 x 4 ``P`` of ``(V, c, d, b)``), after the averaged
#: MPC's own slots.
S_COV = N_PLAN_COMMON + N_OWN_SLOTS
N_STATE = 4
_IU = np.triu_indices(N_STATE)
N_COV = len(_IU[0])
#: The target the observation showed at the previous decision.
S_LAST_TARGET = S_COV + N_COV
#: The amplitude the observation showed at the previous decision.
S_LAST_AMPLITUDE = S_LAST_TARGET + 1
#: The log forcing scale ``theta`` of the filter (``forcing_walk > 0``): the model's ``beta`` is
#: ``exp(theta)`` times the nominal one.
S_THETA = S_LAST_AMPLITUDE + 1
#: The integral of the settled velocity error (``integral_gain > 0``) [velocity].
#: The log eps scale ``theta_eps`` of the filter (``eps_walk > 0``).
S_THETA_EPS = S_THETA + 1
S_INTEGRAL = S_THETA_EPS + 1
#: The targets shown 2, 3 and 4 decisions ago (``target_model="sine"``), and how many
#: decisions the episode has had (capped).
S_TARGET_HISTORY = S_INTEGRAL + 1
S_TARGET_COUNT = S_TARGET_HISTORY + 3
#: The log alpha scale ``theta_alpha`` of the filter (``alpha_walk > 0``).
S_THETA_ALPHA = S_TARGET_COUNT + 1
#: Covariance slots of the up to 7 x 7 ``P`` of ``(V, c, d, b, theta, theta_eps,
#: theta_alpha)`` (the estimated parameters present).
N_STATE_FORCING = 7
_IU5 = np.triu_indices(N_STATE_FORCING)
S_COV_FORCING = S_THETA_ALPHA + 1
N_COV_FORCING = len(_IU5[0])
N_CORRECTED_SLOTS = S_COV_FORCING + N_COV_FORCING - (N_PLAN_COMMON + N_OWN_SLOTS)
#: Forward-difference step of the filter's Jacobian in ``theta``.
FD_THETA = 0.02
#: Target models of the plan cost (``target_model``).
TARGET_MODELS = ("linear", "sine")
#: The sine fit of the target (``target_model="sine"``) is used only for periods of at least
#: this many decisions and a recurrence residual below ``SINE_FIT_TOLERANCE v_top``, and only
#: while the fitted ``w = 2 cos(omega)`` is below ``2 - SINE_MIN_CURVATURE`` (else: a ramp).
SINE_MIN_PERIOD = 8
SINE_FIT_TOLERANCE = 1e-3
SINE_MIN_CURVATURE = 1e-4
#: Bounds of the online amplitude ratio ``g`` (:class:`CorrectedMPCController`).
RATIO_LIMITS = (0.7, 1.6)
#: The steady velocity's elasticity in alpha at phi0 = pi: d ln V / d ln alpha = 0.517 / 1.028
#: (sign +1) and 0.444 / 0.793 (sign -1) of d ln V / d ln beta, about 1/2 (the corrected
#: model's steady map at the prototype).  The hold centre divides the target by
#: ``alpha_scale ** ALPHA_VELOCITY_EXPONENT``.
ALPHA_VELOCITY_EXPONENT = 0.5
#: Forward-difference steps of the filter's Jacobians (V, c, d).
FD_STEP = 0.02


# ---------------------------------------------------------------------- compiled prediction
@nb.njit(cache=True)
def _integrate_piece(V, c, d, X, duration, substeps, chi0, chi_rate, spin, eps, beta, an, nu, kappa):
    """Classical RK4 of the corrected slow dynamics over one piece of constant rotor speeds
    (``X' = V`` alongside).  ``chi = chi0 + chi_rate t``; ``spin``: the extra turning rate of
    the mean rotor phase over the model's basis (``A' += i spin A``)."""
    if duration == 0.0:
        return V, c, d, X
    dt = duration / substeps
    h = 0.5 * dt
    w6 = dt / 6.0
    t = 0.0
    for _ in range(substeps):
        chi1 = chi0 + chi_rate * t
        chi2 = chi0 + chi_rate * (t + h)
        chi4 = chi0 + chi_rate * (t + dt)
        r1 = eps * beta * nu * math.cos(chi1)
        r2 = eps * beta * nu * math.cos(chi2)
        r4 = eps * beta * nu * math.cos(chi4)
        k1v, k1c, k1d = corrected_rhs_cartesian_one(eps, beta, an, nu, kappa, r1, chi1, V, c, d)
        k1c, k1d = k1c - spin * d, k1d + spin * c
        v2, c2, d2 = V + h * k1v, c + h * k1c, d + h * k1d
        k2v, k2c, k2d = corrected_rhs_cartesian_one(eps, beta, an, nu, kappa, r2, chi2, v2, c2, d2)
        k2c, k2d = k2c - spin * d2, k2d + spin * c2
        v3, c3, d3 = V + h * k2v, c + h * k2c, d + h * k2d
        k3v, k3c, k3d = corrected_rhs_cartesian_one(eps, beta, an, nu, kappa, r2, chi2, v3, c3, d3)
        k3c, k3d = k3c - spin * d3, k3d + spin * c3
        v4, c4, d4 = V + dt * k3v, c + dt * k3c, d + dt * k3d
        k4v, k4c, k4d = corrected_rhs_cartesian_one(eps, beta, an, nu, kappa, r4, chi4, v4, c4, d4)
        k4c, k4d = k4c - spin * d4, k4d + spin * c4
        X = X + w6 * (V + 2.0 * v2 + 2.0 * v3 + v4)
        V = V + w6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        c = c + w6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        d = d + w6 * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
        t = t + dt
    return V, c, d, X


@nb.njit(cache=True)
def predict_plans_corrected(
    V0,
    c0,
    d0,
    ph0,
    a0,
    sign,
    eps,
    alpha,
    beta,
    delta,
    periods_per_step,
    phase_slew,
    substeps,
    forcing,
    eps_scale,
    alpha_scale,
):
    """The corrected slow dynamics over plans (see the module docstring).

    ``V0, c0, d0`` (K,) are the Cartesian slow states, ``ph0`` (K,) the unfolded rotor phase
    differences, ``a0, sign`` (K, H) the plans, ``eps, alpha, beta, delta`` the nominal plant,
    ``forcing`` (K,) the forcing scale of each plan's model: its ``beta`` is
    ``forcing * beta`` (1: the nominal model), ``eps_scale`` (K,) the scale of its ``eps``
    (the friction and detuning scale: ``eps_scale * eps``), ``alpha_scale`` (K,) the scale of
    its ``alpha`` (the normal force's modulation and the rotors' slew).
    Returns ``(means, amplitudes, V, c, d, ph)``: the interval-mean velocities and end
    amplitudes ``hypot(c, d)`` (K, H) and the states (K,) at the end of the horizon.
    """
    k_count, h_count = a0.shape
    means = np.empty((k_count, h_count))
    amplitudes = np.empty((k_count, h_count))
    V_end = np.empty(k_count)
    c_end = np.empty(k_count)
    d_end = np.empty(k_count)
    ph_end = np.empty(k_count)
    for i in range(k_count):
        V, c, d, ph = V0[i], c0[i], d0[i], ph0[i]
        beta_i = beta * forcing[i]
        eps_i = eps * eps_scale[i]
        alpha_i = alpha * alpha_scale[i]
        for j in range(h_count):
            sg = sign[i, j]
            phase_target = 0.5 * (min(max(a0[i, j], -1.0), 1.0) + 1.0) * math.pi
            nu = SQRT2 + sg * eps_i * delta
            kappa = 0.5 * (nu * nu - 2.0)
            an = alpha_i * nu * nu
            duration = periods_per_step * TWO_PI / nu
            up, down = slew_rates(alpha_i, nu, phase_slew)
            rate, t_slew = slew_to_phase(ph % TWO_PI, phase_target, up, down)
            t_slew = min(t_slew, duration)
            V, c, d, X = _integrate_piece(
                V, c, d, 0.0, t_slew, substeps, 0.5 * ph, 0.5 * rate, 0.5 * rate, eps_i, beta_i, an, nu, kappa
            )
            ph = (ph + rate * t_slew) % TWO_PI
            V, c, d, X = _integrate_piece(
                V, c, d, X, duration - t_slew, substeps, 0.5 * ph, 0.0, 0.0, eps_i, beta_i, an, nu, kappa
            )
            means[i, j] = X / duration
            amplitudes[i, j] = math.hypot(c, d)
        V_end[i], c_end[i], d_end[i], ph_end[i] = V, c, d, ph
    return means, amplitudes, V_end, c_end, d_end, ph_end


def project_to_bounds(
    x: NDArray[np.float64], P: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """A Kalman estimate ``x`` ``(n, k)`` with covariance ``P`` ``(n, k, k)`` made consistent
    with the box ``lower <= x <= upper`` (``(k,)``, infinite: unbounded) by estimate
    projection: each component outside its bound is held at that bound as a perfect
    measurement ``D x = d`` (``D`` the rows of the identity of the active components),

        x+ = x + P D^T (D P D^T)^-1 (d - D x),    P+ = P - P D^T (D P D^T)^-1 D P,

    the covariance-weighted projection onto the constraint (the conditional mean and
    covariance of a Gaussian given ``D x = d``).  The correlated components take the part of
    the innovation the clipped one cannot, and the clipped one's variance and cross-covariances
    are zero afterwards, so the filter does not go on trusting a state it cannot reach.  The
    active set grows until no component is outside (a projection may push another one out).
    Returns ``(x+, P+, clipped)``, ``clipped`` ``(n,)``: the rows that were projected."""
    x = np.array(x, dtype=np.float64, copy=True)
    P = np.array(P, dtype=np.float64, copy=True)
    lower = np.asarray(lower, dtype=np.float64)
    upper = np.asarray(upper, dtype=np.float64)
    outside = (x < lower) | (x > upper)
    clipped = outside.any(axis=1)
    for i in np.flatnonzero(clipped):
        x0, P0 = x[i].copy(), P[i].copy()
        bound = np.where(x0 < lower, lower, upper)
        active = outside[i].copy()
        xi, Pi = x0, P0
        for _ in range(x0.size):
            idx = np.flatnonzero(active)
            PDt = P0[:, idx]
            gain = PDt @ np.linalg.pinv(P0[np.ix_(idx, idx)])
            xi = x0 + gain @ (bound[idx] - x0[idx])
            Pi = P0 - gain @ PDt.T
            xi[idx] = bound[idx]  # exact (pinv of a vanishing variance), and so are
            Pi[idx, :] = 0.0  # the held components' variances and cross-covariances
            Pi[:, idx] = 0.0
            more = ((xi < lower) | (xi > upper)) & ~active
            if not more.any():
                break
            bound = np.where(more, np.where(xi < lower, lower, upper), bound)
            active |= more
        x[i], P[i] = xi, 0.5 * (Pi + Pi.T)
    return x, P, clipped


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise UserInputError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _non_negative(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v >= 0.0):
        raise UserInputError(f"{name} must be finite and >= 0, got {value!r}")
    return v


#: EstimatorOptions' fields that must be finite and > 0, finite and >= 0, or in [0, 1].
_POSITIVE_OPTIONS = ("velocity_noise", "amplitude_noise", "forcing_limit", "eps_limit", "alpha_limit")
_NON_NEGATIVE_OPTIONS = (
    "process_velocity",
    "process_amplitude",
    "bias_walk",
    "bias_prior",
    "bias_settle_band",
    "brake_growth",
    "ramp_limit",
    "forcing_walk",
    "forcing_prior",
    "eps_walk",
    "eps_prior",
    "alpha_walk",
    "alpha_prior",
    "integral_limit",
)
_UNIT_OPTIONS = ("bias_gain", "amplitude_ratio_gain", "integral_gain")


@dataclass(frozen=True)
class EstimatorOptions:
    """The corrected MPC's own settings beyond the averaged MPC's: the filter's noise model, the
    velocity bias, the online estimates, the brake's growth rule, the integral action and the
    target model (their meaning: :class:`CorrectedMPCController`'s parameters).  Validated on
    construction: a bad value raises :class:`~vibrobot_env.errors.UserInputError` naming it."""

    velocity_noise: float = 0.01
    amplitude_noise: float = 0.15
    process_velocity: float = 0.001
    process_amplitude: float = 0.05
    bias_walk: float = 0.008
    bias_prior: float = 0.03
    bias_settle_band: float = 0.04
    bias_gain: float = 0.0
    rescale_bias: bool = True
    bias_target_band: float = math.inf
    brake_growth: float = 2.0
    extrapolation_steps: int = 1
    ramp_limit: float = 0.2
    amplitude_ratio_gain: float = 0.3
    forcing_walk: float = 0.0
    ratio_forcing: bool = False
    forcing_prior: float = 0.2
    forcing_limit: float = 0.6
    forcing_settle_only: bool = False
    forcing_amplitude_only: bool = False
    project_clips: bool = False
    bias_model_settle: bool = False
    innovation_gate: float = math.inf
    gate_velocity_only: bool = False
    brake_lookahead: bool = False
    lookahead_sign_hold: int = 0
    forcing_sign_hold: int = 0
    alpha_velocity_only: bool = True
    eps_walk: float = 0.0
    eps_prior: float = 0.15
    eps_limit: float = 0.4
    alpha_walk: float = 0.0
    alpha_prior: float = 0.1
    alpha_limit: float = 0.4
    integral_gain: float = 0.0
    integral_limit: float = 0.1
    target_model: str = "linear"
    sine_steps: int | None = None

    def __post_init__(self) -> None:
        for name in _POSITIVE_OPTIONS:
            object.__setattr__(self, name, _positive(name, getattr(self, name)))
        for name in _NON_NEGATIVE_OPTIONS:
            object.__setattr__(self, name, _non_negative(name, getattr(self, name)))
        for name in _UNIT_OPTIONS:
            value = getattr(self, name)
            if not (0.0 <= float(value) <= 1.0):
                raise UserInputError(f"{name} must be in [0, 1], got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in (
            "rescale_bias",
            "ratio_forcing",
            "forcing_settle_only",
            "forcing_amplitude_only",
            "project_clips",
            "bias_model_settle",
            "alpha_velocity_only",
            "gate_velocity_only",
            "brake_lookahead",
        ):
            object.__setattr__(self, name, bool(getattr(self, name)))
        for name in ("lookahead_sign_hold", "forcing_sign_hold"):
            value = getattr(self, name)
            if int(value) != value or int(value) < 0:
                raise UserInputError(f"{name} must be an integer >= 0, got {value!r}")
            object.__setattr__(self, name, int(value))
        steps = self.extrapolation_steps
        if int(steps) != steps or int(steps) < 0:
            raise UserInputError(f"extrapolation_steps must be an integer >= 0, got {steps!r}")
        object.__setattr__(self, "extrapolation_steps", int(steps))
        if self.ratio_forcing and self.forcing_walk > 0.0:
            raise UserInputError(
                f"ratio_forcing and forcing_walk > 0 are two estimates of one scale; got "
                f"ratio_forcing={self.ratio_forcing!r}, forcing_walk={self.forcing_walk!r}"
            )
        if not (float(self.innovation_gate) > 0.0):
            raise UserInputError(f"innovation_gate must be > 0 (inf: off), got {self.innovation_gate!r}")
        object.__setattr__(self, "innovation_gate", float(self.innovation_gate))
        if not (float(self.bias_target_band) >= 0.0):
            raise UserInputError(f"bias_target_band must be >= 0 (inf: off), got {self.bias_target_band!r}")
        object.__setattr__(self, "bias_target_band", float(self.bias_target_band))
        if self.target_model not in TARGET_MODELS:
            raise UserInputError(
                f"target_model must be one of {list(TARGET_MODELS)}, got {self.target_model!r}"
            )
        steps = self.sine_steps
        if steps is not None:
            if int(steps) != steps or int(steps) < 0:
                raise UserInputError(f"sine_steps must be an integer >= 0 or None, got {steps!r}")
            object.__setattr__(self, "sine_steps", int(steps))


class CorrectedMPCController(AveragedMPCController):
    """Observation-only MPC on the corrected slow dynamics, with an EKF (module docstring).

    Parameters
    ----------
    params, v_top, amplitude_scale, periods_per_step, phase_slew, settings, substeps, seed:
        as :class:`~agents.controllers.averaged_mpc.AveragedMPCController` (``params`` are
        the *nominal* plant: the model's parameters).
    velocity_noise, amplitude_noise: std of the filter's measurement errors, in units of
        ``v_top`` and of the amplitude [l] (observation noise plus what the first-harmonic
        model misses: its steady velocity is within 0.01 v_top and its amplitude within a few
        per cent at the prototype, docs/averaged_model.md).
    process_velocity, process_amplitude: std per interval of the model error of ``V``
        (units of v_top) and of ``c, d`` [l] (transients, the plant's higher harmonics).
    bias_walk: std per interval of the random walk of the velocity bias ``b`` (units of v_top).
    bias_prior: prior std of ``b`` at the start of an episode (units of v_top: the randomised
        plants' steady velocity differs from the nominal model's by up to about 0.1 v_top).
    offset_limit: ``b`` is clipped to ``+-offset_limit v_top``.
    bias_settle_band: ``b`` is updated only while the measured velocity has settled,
        ``|v - v_prev| <=`` this (units of v_top): it stands for the model's steady error, and
        a transient's mismatch goes into the slow state (the gain's ``b`` row is zeroed; the
        Joseph form keeps the covariance consistent with that gain).
    bias_gain: 0: ``b`` is a state of the filter.  > 0: ``b`` is left out of the filter and
        integrates the settled velocity innovation with this gain (the averaged MPC's
        offset), and the filter then corrects ``(V, c, d)`` only.
    max_amplitude, deflection_limit, brake_fraction, release_fraction,
    amplitude_change_weight, steady_fraction, change_weight: the averaged MPC's supervisors
        (same meaning).  ``brake_fraction=inf`` switches the envelope brake off,
        ``amplitude_change_weight=0`` the move suppression, ``max_amplitude=inf`` the cap.
    amplitude_ratio_gain: gain of the online estimate ``g`` of the plant's amplitude relative
        to the nominal model's: while the controller holds a plan it rates as on target
        (previous plan cost below 0.01) and the velocity has settled, ``g`` moves by this
        fraction towards ``a_meas / a_model`` (the model's steady amplitude at the applied
        controls).  The amplitude cap ``max_amplitude`` applies to ``g`` times the predicted
        amplitude, so a plant that swings more than the nominal one (a larger beta, a smaller
        detuning) is not pushed onto the envelope by plans the model rates as safe.  0: off.
    extrapolation_steps, ramp_limit: the plan cost's target over the horizon.  The target's
        change since the previous decision, if at most ``ramp_limit v_top`` (a ramp or a
        sinusoid, not a step), is extrapolated linearly for ``extrapolation_steps`` intervals
        and then held (a prediction from the targets already shown, not a preview).  0: the
        target held constant, as the averaged MPC does.
    brake_growth: the envelope brake starts only on a measured amplitude at or above
        ``brake_fraction a_env`` that has also grown by at least this [l] over the last
        interval (a runaway, e.g. sign toggling that pumps the spring).  A randomised plant
        that merely swings more than the nominal one in steady motion is left alone: braking
        it on the level alone (``brake_growth=0``, the averaged MPC's rule) cost 0.003 v_top on
        the default suite.
    rescale_bias: rescale ``b`` by ``|r_new / r_old|`` (at most 2) on a target change.
    forcing_walk: std per interval of the random walk of ``theta``, the log of the plant's
        forcing scale (0: off, the model is the nominal one).  > 0: ``theta`` is a fifth
        state of the filter, and the model's ``beta`` is ``exp(theta) beta_nominal`` in the
        filter, in the plans and (scaling the velocity) in the hold centre.  Over the
        randomisation box the steady map depends mostly on ``beta / delta``: the nominal
        model's steady velocity is up to 0.47 v_top off at the box's corners, the model with
        ``beta`` scaled by the true ``beta / delta`` ratio at most 0.05 v_top
        (docs/mpc.md, "The corrected MPC").  The amplitude ratio ``g`` is then measured
        against the scaled model.
    ratio_forcing: the slower estimate instead of ``theta``: the model's forcing scale is the
        online amplitude ratio ``g`` (``amplitude_ratio_gain``, measured against the nominal
        model's steady amplitude while a plan is held on target and settled; the steady
        amplitude scales about as ``beta / delta``), and the amplitude cap applies to the
        scaled model's amplitude as it is.
    forcing_prior: prior std of ``theta`` at the start of an episode.
    forcing_limit: ``theta`` is clipped to ``+-forcing_limit``.
    forcing_settle_only: ``theta`` learns only while the measured velocity has settled (as
        ``b``); False: on every interval.
    forcing_amplitude_only: ``theta`` learns from the amplitude innovation only (the gain's
        velocity entry of its row zeroed): the velocity error is left to ``b``.  Both
        ``forcing_*`` switches apply to ``theta_eps`` too.
    project_clips: make the filter consistent with the clips of ``b`` (``offset_limit``) and
        ``theta`` (``forcing_limit``, ``eps_limit``): an updated estimate outside its bound is
        projected onto it with the covariance weights (:func:`project_to_bounds`), so the
        correlated states (``V`` above all) take the velocity error a clipped ``b`` cannot,
        and the clipped state's variance is zero until the walk restores it.  False: the
        estimate is clipped and the covariance left as it was.
    bias_model_settle: ``b`` learns only while the model is settled too: its predicted mean
        velocity over the interval within ``bias_settle_band v_top`` of its velocity at the
        interval's start.
    innovation_gate: a gate on the normalised innovation squared ``nu^T S^-1 nu`` (2 degrees
        of freedom; 13.8 is the chi-square 99.9 % point).  Above it the covariance of
        ``(V, c, d)`` is inflated by ``nis / gate`` before the update, so that a filter that
        has lost the plant (a model far off on a mismatched plant) is pulled back by the
        measurements instead of pushing the whole error into the clipped ``b``.  inf: off.
    brake_lookahead: the envelope brake's level test reads the measured amplitude one interval
        ahead at its last growth, ``a + (a - a_prev)``, so that a runaway is braked an interval
        earlier.
    lookahead_sign_hold: > 0: the look-ahead applies only while the applied detuning sign has
        been held for fewer than this many intervals (a runaway by sign toggling; an ordinary
        step transient keeps its sign).
    forcing_sign_hold: > 0: the estimated parameters learn only once the applied detuning sign
        has been held for at least this many intervals.
    gate_velocity_only: the gate reads the velocity innovation alone, ``nu_v^2 / S_vv`` (1
        degree of freedom; 10.8 is the chi-square 99.9 % point), and inflates the variance of
        ``V`` alone (its cross-covariances by the square root).
    bias_target_band: ``b`` learns only while the shown target has moved by at most this
        (units of v_top) since the last decision (inf: always, as before).
    eps_walk, eps_prior, eps_limit: the same for ``theta_eps``, the log of the plant's eps
        scale (friction, detuning and the time scale of the slow dynamics; 0: off), a further
        state of the filter; the model's ``eps`` is ``exp(theta_eps) eps_nominal``.
    alpha_walk, alpha_prior, alpha_limit: the same for ``theta_alpha``, the log of the plant's
        alpha scale (the normal force's modulation; 0: off); the model's ``alpha`` is
        ``exp(theta_alpha) alpha_nominal``.  In the corrected model's steady map alpha moves
        the velocity (about half as much as beta, relatively) and hardly the amplitude
        (``|d ln a / d ln alpha| < 0.08`` for phi0 >= 0.6), so with ``theta`` learning from
        the amplitude the two are separable.  ``forcing_amplitude_only`` does not apply to it.
    alpha_velocity_only: ``theta_alpha`` learns from the velocity innovation only.
    integral_gain, integral_limit: integral action on the velocity error: while the measured
        velocity has settled and the target has not stepped (changed by more than
        ``ramp_limit v_top``), ``I += integral_gain (r - v)`` per interval, clipped to
        ``+-integral_limit v_top``; the plan cost's target path and the hold centre are
        ``r + I``.  A step of the target resets ``I``.  0: off.
    target_model: ``"linear"``: the target path of ``extrapolation_steps``.  ``"sine"``: the
        last five shown targets are fitted by the recurrence of a sinusoid with an offset,
        ``d_{k+1} = w d_k - d_{k-1}`` of the differences ``d_k = r_k - r_{k-1}`` (least
        squares in ``w = 2 cos omega``); where the fit holds (residual below
        :data:`SINE_FIT_TOLERANCE` v_top, a period of at least :data:`SINE_MIN_PERIOD`
        decisions, no step), the target path over the whole horizon is that recurrence, else
        the linear path.  A prediction from the targets already shown, not a preview.
    sine_steps: the fitted sinusoid is continued for this many intervals and then held
        (None: the whole horizon).
    """

    name = "corrected_mpc"

    def __init__(
        self,
        params: VibroParams | None = None,
        v_top: float | None = None,
        *,
        amplitude_scale: float | None = None,
        periods_per_step: int = 5,
        phase_slew: float = 0.1,
        settings: MPCSettings | None = None,
        substeps: int = 3,
        offset_limit: float = 0.15,
        max_amplitude: float = 8.0,
        deflection_limit: float | None = 25.0,
        amplitude_change_weight: float = 0.03,
        steady_fraction: float = 0.25,
        brake_fraction: float = 0.64,
        release_fraction: float = 0.2,
        change_weight: float = 0.0,
        seed: int = 0,
        **options: Any,
    ):
        unknown = sorted(set(options) - {f.name for f in fields(EstimatorOptions)})
        if unknown:
            raise UserInputError(
                f"unknown CorrectedMPCController option(s) {unknown}; known: the parameters above "
                f"and {[f.name for f in fields(EstimatorOptions)]}"
            )
        estimator = EstimatorOptions(**options)
        if int(substeps) != substeps or int(substeps) < 1:
            raise UserInputError(f"substeps must be an integer >= 1, got {substeps!r}")
        if deflection_limit is not None:
            _positive("deflection_limit", deflection_limit)
        if not (0.0 < float(release_fraction) <= float(brake_fraction)):
            raise UserInputError(
                f"need 0 < release_fraction <= brake_fraction, got release_fraction={release_fraction!r}, "
                f"brake_fraction={brake_fraction!r}"
            )
        if not (float(max_amplitude) > 0.0):
            raise UserInputError(f"max_amplitude must be > 0, got {max_amplitude!r}")
        super().__init__(
            params,
            v_top,
            amplitude_scale=amplitude_scale,
            periods_per_step=periods_per_step,
            phase_slew=phase_slew,
            settings=CORRECTED_MPC_SETTINGS if settings is None else settings,
            substeps=int(substeps),
            offset_limit=_positive("offset_limit", offset_limit),
            max_amplitude=max_amplitude,
            deflection_limit=deflection_limit,
            amplitude_change_weight=_non_negative("amplitude_change_weight", amplitude_change_weight),
            steady_fraction=steady_fraction,
            brake_fraction=brake_fraction,
            release_fraction=release_fraction,
            change_weight=_non_negative("change_weight", change_weight),
            seed=seed,
        )
        self.estimator = estimator
        self._apply_estimator(estimator)
        branch = corrected_branch(self.params)
        self._velocity_range = (float(np.nanmin(branch.velocity)), float(np.nanmax(branch.velocity)))
        self._steady_amplitude_table = [
            (branch.phi0_grid[branch.regular[r]], branch.amplitude[r, branch.regular[r]]) for r in (0, 1)
        ]
        self.layout = PlanStateLayout(self.horizon, N_OWN_SLOTS + N_CORRECTED_SLOTS)
        self.state_size = self.layout.size

    def _apply_estimator(self, o: EstimatorOptions) -> None:
        """The filter's and the estimates' working values from the (validated) options."""
        self.measurement_std = (o.velocity_noise * self.v_top, o.amplitude_noise)
        self.process_std = np.array(
            [
                o.process_velocity * self.v_top,
                o.process_amplitude,
                o.process_amplitude,
                o.bias_walk * self.v_top,
            ]
        )
        self.bias_prior = o.bias_prior * self.v_top
        self.rescale_offset_on_change = o.rescale_bias
        self._estimated = []
        if o.forcing_walk > 0.0:
            self._estimated.append((S_THETA, "forcing", o.forcing_walk, o.forcing_prior, o.forcing_limit))
        if o.eps_walk > 0.0:
            self._estimated.append((S_THETA_EPS, "eps", o.eps_walk, o.eps_prior, o.eps_limit))
        if o.alpha_walk > 0.0:
            self._estimated.append((S_THETA_ALPHA, "alpha", o.alpha_walk, o.alpha_prior, o.alpha_limit))
        self.n_state = N_STATE + len(self._estimated)
        self._filter_columns = np.array(
            [0, 1, 2, 3]
            + [4] * (o.forcing_walk > 0.0)
            + [5] * (o.eps_walk > 0.0)
            + [6] * (o.alpha_walk > 0.0),
            dtype=np.int64,
        )
        self.sine_steps = self.horizon if o.sine_steps is None else o.sine_steps

    # ------------------------------------------------------------------ the model
    def _steady_inverse(self) -> TabulatedInverse:
        """The corrected model's steady inverse (the hold centre of the structured plans)."""
        prm = self.params
        velocities = corrected_branch(prm).velocity
        return TabulatedInverse(
            lambda v: corrected_controls_for_velocity(prm, v),
            float(np.nanmin(velocities)),
            float(np.nanmax(velocities)),
        )

    def _plan_model(self):
        return predict_plans_corrected, ()

    def _predict_plans(self, V, p, q, c, a0, sign, forcing=None, eps_scale=None, alpha_scale=None):
        """The compiled :func:`predict_plans_corrected`; ``forcing``, ``eps_scale`` (K,) the
        plans' forcing and eps scales (None: 1, the nominal model)."""
        prm = self.params
        arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in (V, p, q, c, a0, sign)]
        if forcing is None:
            forcing = np.ones(arrays[4].shape[0])
        if eps_scale is None:
            eps_scale = np.ones(arrays[4].shape[0])
        if alpha_scale is None:
            alpha_scale = np.ones(arrays[4].shape[0])
        return predict_plans_corrected(
            *arrays,
            float(prm.eps),
            float(prm.alpha),
            float(prm.beta),
            float(prm.delta),
            float(self.periods_per_step),
            self.phase_slew,
            self.substeps,
            np.ascontiguousarray(forcing, dtype=np.float64),
            np.ascontiguousarray(eps_scale, dtype=np.float64),
            np.ascontiguousarray(alpha_scale, dtype=np.float64),
        )

    def predict_means(self, V, p, q, c, a0, sign, forcing=None, eps_scale=None, alpha_scale=None):
        """Model interval-mean velocities and end amplitudes ``(K, H)`` of plans ``a0``,
        ``sign`` ``(K, H)`` from slow states ``V, c, d, phase`` ``(K,)`` (no bias added), for
        the forcing, eps and alpha scales ``forcing``, ``eps_scale``, ``alpha_scale`` (K,)
        (None: nominal)."""
        means, amplitudes, *_ = self._predict_plans(V, p, q, c, a0, sign, forcing, eps_scale, alpha_scale)
        return means, amplitudes

    def _advance(self, V, p, q, c, a0, sign, forcing=None, eps_scale=None, alpha_scale=None):
        """One interval per copy: ``(V, c, d, phase, mean)`` at its end."""
        means, _, V, p, q, c = self._predict_plans(
            V, p, q, c, np.reshape(a0, (-1, 1)), np.reshape(sign, (-1, 1)), forcing, eps_scale, alpha_scale
        )
        return V, p, q, c, means[:, 0]

    def predict_interval(self, V, p, q, c, a0, sign):
        """Advance the model one control interval under ``(a0, sign)`` (arrays):
        ``(V, c, d, phase, mean_velocity)`` at its end."""
        V, p, q, c, mean = self._advance(V, p, q, c, a0, sign)
        return V, p, q, c, mean

    def forcing_scale(self, st: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The model's forcing scales of state rows ``st``: ``exp(theta)`` of the filter
        (``forcing_walk > 0``), the amplitude ratio ``g`` (``ratio_forcing``), or None (the
        nominal model)."""
        if self.estimator.forcing_walk > 0.0:
            return np.exp(st[:, S_THETA])
        if self.estimator.ratio_forcing:
            return st[:, S_AMP_OFFSET].copy()
        return None

    def eps_scale(self, st: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The model's eps scales ``exp(theta_eps)`` of state rows ``st`` (None when
        ``eps_walk`` is 0)."""
        return np.exp(st[:, S_THETA_EPS]) if self.estimator.eps_walk > 0.0 else None

    def alpha_scale(self, st: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The model's alpha scales ``exp(theta_alpha)`` of state rows ``st`` (None when
        ``alpha_walk`` is 0)."""
        return np.exp(st[:, S_THETA_ALPHA]) if self.estimator.alpha_walk > 0.0 else None

    def _plan_means(self, st, owners, a0, sign):
        rows = st[owners]
        return self.predict_means(
            rows[:, S_V],
            rows[:, S_P],
            rows[:, S_Q],
            rows[:, S_C],
            a0,
            sign,
            self.forcing_scale(rows),
            self.eps_scale(rows),
            self.alpha_scale(rows),
        )

    def _hold_controls(self, st, velocity):
        """The steady inverse of ``velocity + I`` (the integral action), divided by the forcing
        scale (the steady velocity scales about as ``beta``: at phi0 = pi, 0.789 v_top at
        beta = 3.5 against 3.5 / 4.41 = 0.794) and by the alpha scale to the power
        :data:`ALPHA_VELOCITY_EXPONENT` (``alpha_walk > 0``)."""
        if self.estimator.integral_gain > 0.0:
            velocity = velocity + st[:, S_INTEGRAL]
        forcing = self.forcing_scale(st)
        if forcing is not None:
            velocity = velocity / forcing
        alpha = self.alpha_scale(st)
        if alpha is not None:
            velocity = velocity / alpha**ALPHA_VELOCITY_EXPONENT
        return self._inverse(velocity)

    # ------------------------------------------------------------------ the observer
    def covariance(self, st: NDArray[np.float64]) -> NDArray[np.float64]:
        """The filter's covariances ``(n, k, k)`` of ``(V, c, d, b)`` (k = 4) or of
        ``(V, c, d, b, theta)`` (k = 5, ``forcing_walk > 0``) from state rows ``st``."""
        n = st.shape[0]
        if self.n_state == N_STATE:
            P = np.zeros((n, N_STATE, N_STATE))
            P[:, _IU[0], _IU[1]] = st[:, S_COV : S_COV + N_COV]
            P[:, _IU[1], _IU[0]] = st[:, S_COV : S_COV + N_COV]
            return P
        P = np.zeros((n, N_STATE_FORCING, N_STATE_FORCING))
        P[:, _IU5[0], _IU5[1]] = st[:, S_COV_FORCING : S_COV_FORCING + N_COV_FORCING]
        P[:, _IU5[1], _IU5[0]] = st[:, S_COV_FORCING : S_COV_FORCING + N_COV_FORCING]
        keep = self._filter_columns
        return P[:, keep[:, None], keep[None, :]]

    def _store_covariance(self, st, P):
        if self.n_state == N_STATE:
            st[:, S_COV : S_COV + N_COV] = P[:, _IU[0], _IU[1]]
        else:
            full = np.zeros((P.shape[0], N_STATE_FORCING, N_STATE_FORCING))
            keep = self._filter_columns
            full[:, keep[:, None], keep[None, :]] = P
            st[:, S_COV_FORCING : S_COV_FORCING + N_COV_FORCING] = full[:, _IU5[0], _IU5[1]]

    def observe(
        self, obs: NDArray[np.float64], state: NDArray[np.float64], fresh: NDArray[np.bool_]
    ) -> NDArray[np.float64]:
        """One filter step alone (no plan search): the carried state ``state`` ``(n,
        state_size)`` after the observations ``obs`` ``(n, obs_size)``, for the action stored
        as the first of the state's plan (the one applied over the last interval).  ``fresh``
        marks copies whose episode starts with this observation.  Returns a new array."""
        st = np.array(state, dtype=np.float64, copy=True)
        self._observe(np.asarray(obs, dtype=np.float64), st, np.asarray(fresh, dtype=np.bool_))
        st[:, PLAN_STARTED] = 1.0
        return st

    def estimate(self, state: NDArray[np.float64]) -> dict[str, NDArray[np.float64]]:
        """The filter's estimate in carried states ``state`` ``(n, state_size)``: ``velocity``
        V, ``amplitude`` a, ``psi`` [rad], ``bias`` b, ``amplitude_ratio`` g, ``forcing_scale``
        ``exp(theta)`` (1 when not estimated), ``eps_scale`` and ``integral`` I."""
        st = np.atleast_2d(state)
        forcing = self.forcing_scale(st)
        return {
            "velocity": st[:, S_V].copy(),
            "amplitude": np.hypot(st[:, S_P], st[:, S_Q]),
            "psi": np.arctan2(st[:, S_Q], st[:, S_P]),
            "bias": st[:, S_OFFSET].copy(),
            "amplitude_ratio": st[:, S_AMP_OFFSET].copy(),
            "forcing_scale": np.ones(st.shape[0]) if forcing is None else forcing,
            "eps_scale": np.exp(st[:, S_THETA_EPS])
            if self.estimator.eps_walk > 0.0
            else np.ones(st.shape[0]),
            "alpha_scale": np.exp(st[:, S_THETA_ALPHA])
            if self.estimator.alpha_walk > 0.0
            else np.ones(st.shape[0]),
            "integral": st[:, S_INTEGRAL].copy(),
        }

    def _observe(self, obs, st, fresh):
        """One EKF step on the last interval's measurements (updates ``st`` in place)."""
        ns = self.n_state
        estimated = self._estimated  # (slot, kind, walk, prior, limit) of theta, theta_eps
        lay = self.layout
        v_meas = obs[:, OBS_MEAN_VELOCITY] * self.v_top
        a_meas = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        folded = 0.5 * (obs[:, OBS_PHASE_SHIFT] + 1.0) * math.pi
        x = np.stack([st[:, S_V], st[:, S_P], st[:, S_Q]], axis=1)  # (n, 3)
        b = st[:, S_OFFSET]
        P = self.covariance(st)
        a0 = st[:, lay.a0.start]
        sg = st[:, lay.sign.start]
        ph = st[:, S_C]
        forcing0, eps0, alpha0 = self.forcing_scale(st), self.eps_scale(st), self.alpha_scale(st)
        vbar, a_end, H, F = self._linearise(st, x, ph, a0, sg, forcing0, eps0, alpha0)
        v_prev = obs[:, OBS_PREVIOUS_MEAN_VELOCITY] * self.v_top
        unsettled = np.abs(v_meas - v_prev) > self.estimator.bias_settle_band * self.v_top
        if self.estimator.bias_gain > 0.0:
            # the bias as an integrator of the settled innovation (outside the filter)
            b = np.where(unsettled, b, b + self.estimator.bias_gain * (v_meas - vbar[0] - b))
        # the Kalman update of the interval's start state
        innovation = np.stack([v_meas - vbar[0] - b, a_meas - a_end[0]], axis=1)
        R = np.diag(np.square(self.measurement_std))
        P, PHt, S = self._gated_covariance(P, H, R, innovation)
        K = PHt @ np.linalg.inv(S)
        self._mask_gain(K, obs, st, x, vbar, unsettled)
        dx = np.einsum("nij,nj->ni", K, innovation)
        IKH = np.eye(ns) - K @ H
        P = IKH @ P @ np.transpose(IKH, (0, 2, 1)) + K @ R @ np.transpose(K, (0, 2, 1))
        limit = self.offset_limit * self.v_top
        if self.estimator.project_clips:
            dx, P = self._project_clips(x, b, st, dx, P, fresh, limit)
        x_new = x + dx[:, :3]
        b_new = np.clip(b + dx[:, 3], -limit, limit)
        for k, (slot, _, _, _, bound) in enumerate(estimated):
            st[:, slot] = np.where(fresh, 0.0, np.clip(st[:, slot] + dx[:, 4 + k], -bound, bound))
        forcing_new, eps_new = self.forcing_scale(st), self.eps_scale(st)
        # the updated start state over the interval again, and the covariance with it
        V, c, d, ph_end, _ = self._advance(
            x_new[:, 0], x_new[:, 1], x_new[:, 2], ph, a0, sg, forcing_new, eps_new, self.alpha_scale(st)
        )
        Q = np.square(self.process_std)
        if estimated:
            Q = np.append(Q, [walk**2 for _, _, walk, _, _ in estimated])
        P = F @ P @ np.transpose(F, (0, 2, 1)) + np.diag(Q)
        ph_end = unfold_phase(folded, ph_end)
        # a fresh episode: the plant starts at rest (a = 0, V = 0 at rotor angles 0)
        prior = [
            (0.02 * self.v_top) ** 2,
            self.process_std[1] ** 2,
            self.process_std[2] ** 2,
            self.bias_prior**2,
        ]
        prior += [p0**2 for _, _, _, p0, _ in estimated]
        P = np.where(fresh[:, None, None], np.diag(prior), P)
        st[:, S_V] = np.where(fresh, v_meas, V)
        st[:, S_P] = np.where(fresh, a_meas, c)
        st[:, S_Q] = np.where(fresh, 0.0, d)
        st[:, S_C] = np.where(fresh, folded, ph_end)
        st[:, S_OFFSET] = np.where(fresh, 0.0, b_new)
        self._update_amplitude_ratio(st, a_meas, a0, sg, forcing_new, unsettled, fresh)
        self._store_covariance(st, P)
        if self.estimator.integral_gain > 0.0:
            self._update_integral(st, obs, v_meas, unsettled, fresh)

    def _gated_covariance(self, P, H, R, innovation):
        """``(P, P H^T, S)`` for the Kalman gain; with ``innovation_gate``, an innovation the
        covariance calls impossible (normalised square above the gate) means the model has
        lost the plant, so the slow state's covariance is inflated by the excess (``P <- D P
        D``, ``D = diag(sqrt f, sqrt f, sqrt f, 1, ...)``, which keeps it positive definite)
        and the measurement pulls (V, c, d) back."""
        PHt = P @ np.transpose(H, (0, 2, 1))
        S = H @ PHt + R
        if not math.isfinite(self.estimator.innovation_gate):
            return P, PHt, S
        if self.estimator.gate_velocity_only:
            # the velocity innovation alone (1 degree of freedom), and V's variance alone
            nis = innovation[:, 0] ** 2 / S[:, 0, 0]
            inflated = 1
        else:
            nis = np.einsum("ni,ni->n", innovation, np.linalg.solve(S, innovation[:, :, None])[:, :, 0])
            inflated = 3
        inflate = np.maximum(nis / self.estimator.innovation_gate, 1.0)
        D = np.ones((inflate.size, self.n_state))
        D[:, :inflated] = np.sqrt(inflate)[:, None]
        P = P * D[:, :, None] * D[:, None, :]
        PHt = P @ np.transpose(H, (0, 2, 1))
        return P, PHt, H @ PHt + R

    def _mask_gain(self, K, obs, st, x, vbar, unsettled) -> None:
        """Zero the rows of the Kalman gain ``K`` (in place) of the estimates that must not
        learn from this interval."""
        estimated = self._estimated
        # the bias stands for the model's steady error: it learns only while the measured
        # velocity has settled (a transient's mismatch goes into the slow state instead)
        frozen = unsettled | (self.estimator.bias_gain > 0.0)
        if self.estimator.bias_model_settle:
            # and only while the model, too, is settled: its interval mean within the band of
            # its start velocity (a plant slow to start looks settled at rest while the model
            # accelerates, and that error is a transient's, not a steady one)
            frozen = frozen | (np.abs(vbar[0] - x[:, 0]) > self.estimator.bias_settle_band * self.v_top)
        if math.isfinite(self.estimator.bias_target_band):
            # and only while the target holds still (a ramp's or sinusoid's moving target
            # keeps the plant in a transient the bias does not stand for)
            shown_now = obs[:, OBS_TARGET_VELOCITY] * self.v_top
            frozen = frozen | (
                np.abs(shown_now - st[:, S_LAST_TARGET]) > self.estimator.bias_target_band * self.v_top
            )
        K[frozen, 3, :] = 0.0
        if estimated and self.estimator.forcing_settle_only:
            K[unsettled, 4:, :] = 0.0
        if estimated and self.estimator.forcing_sign_hold > 0:
            # not while the sign has just changed: a toggling sign pumps the spring beyond the
            # model, and that is not a forcing scale
            K[st[:, PLAN_SIGN_HELD] < self.estimator.forcing_sign_hold, 4:, :] = 0.0
        if estimated and self.estimator.forcing_amplitude_only:
            for k, (_, kind, *_) in enumerate(estimated):
                if kind != "alpha":
                    K[:, 4 + k, 0] = 0.0
        if self.estimator.alpha_velocity_only:
            for k, (_, kind, *_) in enumerate(estimated):
                if kind == "alpha":
                    K[:, 4 + k, 1] = 0.0

    def _project_clips(self, x, b, st, dx, P, fresh, limit):
        """The clips of b and theta in the update ``dx`` and its covariance ``P``
        (:func:`project_to_bounds`); returns both."""
        estimated = self._estimated
        bounds = np.array([math.inf] * 3 + [limit] + [bound for *_, bound in estimated])
        if self.estimator.bias_gain > 0.0:
            bounds[3] = math.inf  # b outside the filter: clipped afterwards as before
        current = np.concatenate([x, b[:, None], st[:, [slot for slot, *_ in estimated]]], axis=1)
        projected, P_projected, clipped = project_to_bounds(current + dx, P, -bounds, bounds)
        clipped &= ~fresh
        dx = np.where(clipped[:, None], projected - current, dx)
        P = np.where(clipped[:, None, None], P_projected, P)
        return dx, P

    def _linearise(self, st, x, ph, a0, sg, forcing0, eps0, alpha0=None):
        """The interval map's mean velocity ``vbar`` and end amplitude ``a_end`` at the start
        state ``x`` (row 0) and its forward-difference perturbations, and the Jacobians ``H``
        (measurements) and ``F`` (the state over the interval) of the filter's state."""
        n, ns = st.shape[0], self.n_state
        estimated = self._estimated
        # the interval map at x, at x + FD_STEP e_j (j = V, c, d) and at each estimated
        # parameter's theta + FD_THETA
        copies = [x] + [x + FD_STEP * np.eye(3)[j] for j in range(3)]
        forcing = None if forcing0 is None else [forcing0] * 4
        eps_scale = None if eps0 is None else [eps0] * 4
        alpha_scale = None if alpha0 is None else [alpha0] * 4
        for slot, kind, *_ in estimated:
            copies.append(x)
            bumped = np.exp(st[:, slot] + FD_THETA)
            if forcing is not None:
                forcing.append(bumped if kind == "forcing" else forcing0)
            if eps_scale is not None:
                eps_scale.append(bumped if kind == "eps" else eps0)
            if alpha_scale is not None:
                alpha_scale.append(bumped if kind == "alpha" else alpha0)
        forcing = None if forcing is None else np.concatenate(forcing)
        eps_scale = None if eps_scale is None else np.concatenate(eps_scale)
        alpha_scale = None if alpha_scale is None else np.concatenate(alpha_scale)
        m = len(copies)
        xs = np.concatenate(copies, axis=0)
        tile = (np.tile(ph, m), np.tile(a0, m), np.tile(sg, m))
        Ve, ce, de, _, vbar = self._advance(
            xs[:, 0], xs[:, 1], xs[:, 2], *tile, forcing, eps_scale, alpha_scale
        )
        vbar, a_end = vbar.reshape(m, n), np.hypot(ce, de).reshape(m, n)
        ends = np.stack([Ve, ce, de], axis=1).reshape(m, n, 3)
        H = np.zeros((n, 2, ns))
        H[:, 0, :3] = ((vbar[1:4] - vbar[0]) / FD_STEP).T
        H[:, 0, 3] = 1.0
        H[:, 1, :3] = ((a_end[1:4] - a_end[0]) / FD_STEP).T
        F = np.zeros((n, ns, ns))
        F[:, :3, :3] = np.transpose((ends[1:4] - ends[0]) / FD_STEP, (1, 2, 0))
        F[:, 3, 3] = 1.0
        for k in range(len(estimated)):
            H[:, 0, 4 + k] = (vbar[4 + k] - vbar[0]) / FD_THETA
            H[:, 1, 4 + k] = (a_end[4 + k] - a_end[0]) / FD_THETA
            F[:, :3, 4 + k] = (ends[4 + k] - ends[0]) / FD_THETA
            F[:, 4 + k, 4 + k] = 1.0
        return vbar, a_end, H, F

    def _update_amplitude_ratio(self, st, a_meas, a0, sg, forcing_new, unsettled, fresh) -> None:
        """The online amplitude ratio ``g`` (module docstring; in place)."""
        # held in the averaged MPC's amplitude-offset slot
        g = st[:, S_AMP_OFFSET]
        a_model = self.model_steady_amplitude(0.5 * (a0 + 1.0) * math.pi, sg)
        if self.estimator.forcing_walk > 0.0:
            a_model = a_model * forcing_new
        steady = ~unsettled & (st[:, PLAN_COST] < 0.01) & (a_model > 0.5) & (a_meas > 0.5)
        ratio = np.clip(a_meas / np.where(steady, a_model, 1.0), RATIO_LIMITS[0], RATIO_LIMITS[1])
        g = np.where(steady, g + self.estimator.amplitude_ratio_gain * (ratio - g), g)
        st[:, S_AMP_OFFSET] = np.where(fresh, 1.0, g)

    def _update_integral(self, st, obs, v_meas, unsettled, fresh) -> None:
        """The integral action's state (``integral_gain`` > 0; in place)."""
        # the integral of the settled error against the target of the last interval; a
        # step of the target resets it
        shown = st[:, S_LAST_TARGET]
        target = obs[:, OBS_TARGET_VELOCITY] * self.v_top
        stepped = np.abs(target - shown) > self.estimator.ramp_limit * self.v_top
        integral = np.where(
            unsettled, st[:, S_INTEGRAL], st[:, S_INTEGRAL] + self.estimator.integral_gain * (shown - v_meas)
        )
        bound = self.estimator.integral_limit * self.v_top
        integral = np.clip(integral, -bound, bound)
        st[:, S_INTEGRAL] = np.where(fresh | stepped, 0.0, integral)

    def model_steady_amplitude(self, phi0, sign) -> NDArray[np.float64]:
        """The corrected model's steady amplitude at ``(phi0, sign)`` (arrays; phi0 folded to
        [0, pi]; interpolated on the cached branch table, NaN-free: 0 where it has no node)."""
        phi = np.abs(np.mod(np.asarray(phi0, dtype=np.float64) + math.pi, TWO_PI) - math.pi)
        out = np.zeros(np.shape(phi))
        for r, sgn in enumerate((1.0, -1.0)):
            grid, amp = self._steady_amplitude_table[r]
            m = np.asarray(sign) == sgn
            if grid.size and np.any(m):
                out[m] = np.interp(phi[m], grid, amp)
        return out

    def target_path(
        self, state: NDArray[np.float64], target: NDArray[np.float64], fresh: NDArray[np.bool_]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The plan cost's targets ``(n, 1)`` or ``(n, H)`` for the shown targets ``target``
        ``(n,)`` (velocity units) in carried states ``state``, and the new carried state (the
        target history updated); ``fresh`` marks copies whose episode starts now."""
        st = np.array(state, dtype=np.float64, copy=True)
        path = self._target_path(st, np.asarray(target, dtype=np.float64), np.asarray(fresh, dtype=np.bool_))
        return path, st

    def _target_path(self, st, target, fresh):
        """The shown target, its recent slope extrapolated (``extrapolation_steps``) or its
        fitted sinusoid continued (``target_model="sine"``), plus the integral action ``I``."""
        last = st[:, S_LAST_TARGET].copy()
        st[:, S_LAST_TARGET] = target
        history = None
        if self.estimator.target_model == "sine":
            history = st[:, S_TARGET_HISTORY : S_TARGET_HISTORY + 3].copy()
            count = np.where(fresh, 0.0, st[:, S_TARGET_COUNT])
            st[:, S_TARGET_HISTORY] = np.where(fresh, target, last)
            st[:, S_TARGET_HISTORY + 1 : S_TARGET_HISTORY + 3] = np.where(
                fresh[:, None], target[:, None], history[:, :2]
            )
            st[:, S_TARGET_COUNT] = np.minimum(count + 1.0, 8.0)
        if self.estimator.extrapolation_steps == 0 and history is None:
            path = target[:, None]
        else:
            slope = np.where(fresh, 0.0, target - last)
            slope = np.where(np.abs(slope) <= self.estimator.ramp_limit * self.v_top, slope, 0.0)
            k = np.minimum(np.arange(self.horizon), self.estimator.extrapolation_steps)
            lo, hi = self._velocity_range
            path = target[:, None] + slope[:, None] * k[None, :]
            if history is not None:
                sine = self._sine_path(target, last, history, count)
                path = np.where(np.isnan(sine[:, :1]), path, sine)
            path = np.clip(path, lo, hi)
        if self.estimator.integral_gain > 0.0:
            path = path + st[:, S_INTEGRAL][:, None]
        return path

    def _sine_path(self, target, last, history, count):
        """The target continued over the horizon by the recurrence of a sinusoid with an
        offset fitted to the last five shown targets (``target_model``); rows where the fit
        does not hold are NaN."""
        r = np.concatenate([target[:, None], last[:, None], history], axis=1)  # r_k ... r_{k-4}
        d = r[:, :-1] - r[:, 1:]  # d_k, d_{k-1}, d_{k-2}, d_{k-3}
        den = d[:, 1] ** 2 + d[:, 2] ** 2
        ok = (count >= 4.0) & (den > (1e-3 * self.v_top) ** 2)
        ok &= np.all(np.abs(d) <= self.estimator.ramp_limit * self.v_top, axis=1)
        w = (d[:, 1] * (d[:, 0] + d[:, 2]) + d[:, 2] * (d[:, 1] + d[:, 3])) / np.where(ok, den, 1.0)
        residual = np.abs(d[:, 0] + d[:, 2] - w * d[:, 1]) + np.abs(d[:, 1] + d[:, 3] - w * d[:, 2])
        ok &= residual <= SINE_FIT_TOLERANCE * self.v_top
        ok &= (w >= 2.0 * math.cos(TWO_PI / SINE_MIN_PERIOD)) & (w <= 2.0 - SINE_MIN_CURVATURE)
        path = np.full((target.size, self.horizon), np.nan)
        value, d_now, d_prev = target.copy(), d[:, 0].copy(), d[:, 1].copy()
        path[ok, 0] = value[ok]
        for j in range(1, self.horizon):
            if j <= self.sine_steps:
                d_now, d_prev = w * d_now - d_prev, d_now
                value = value + d_now
            path[ok, j] = value[ok]
        return path

    def _supervise(self, obs, st, fresh):
        """The envelope brake on a runaway (see ``brake_growth``): updates ``st[:, S_BRAKING]``
        and returns which copies brake (phi0 = 0, their sign kept, until the measured
        amplitude is at or below ``release_amplitude``)."""
        a_meas = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        growth = np.where(fresh, 0.0, a_meas - st[:, S_LAST_AMPLITUDE])
        st[:, S_LAST_AMPLITUDE] = a_meas
        lookahead = np.full(a_meas.shape, self.estimator.brake_lookahead)
        if self.estimator.brake_lookahead and self.estimator.lookahead_sign_hold > 0:
            lookahead &= st[:, PLAN_SIGN_HELD] < self.estimator.lookahead_sign_hold
        level = np.where(lookahead, a_meas + growth, a_meas)
        start = (level >= self.brake_amplitude) & (growth >= self.estimator.brake_growth)
        braking = st[:, S_BRAKING] > 0.0
        braking = ~fresh & np.where(braking, a_meas > self.release_amplitude, start)
        st[:, S_BRAKING] = braking.astype(np.float64)
        return braking

    def _amplitude_excess(self, st, owners, amplitudes):
        """Predicted amplitudes scaled by the online ratio ``g`` above ``max_amplitude``."""
        if self.estimator.ratio_forcing:
            return np.maximum(amplitudes - self.max_amplitude, 0.0).sum(axis=1)
        g = st[owners, S_AMP_OFFSET]
        return np.maximum(amplitudes * g[:, None] - self.max_amplitude, 0.0).sum(axis=1)

    def __repr__(self) -> str:
        return f"CorrectedMPCController({self.params!r}, v_top={self.v_top:.6g}, settings={self.settings!r})"
