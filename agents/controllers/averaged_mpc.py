"""A deployable MPC: the paper's averaged ODE (19)-(22) as the prediction model, fed only by
what the robot measures.

:class:`AveragedMPCController` uses the same horizon, cost and plan search as the oracle
(:mod:`agents.controllers.mpc_common`, :mod:`agents.controllers.mpc_oracle`), but predicts
with the averaged theory of :mod:`vibrobot_env.averaged` (the derived forms of (19)-(22), see
the errata there) for the env's *nominal* parameters, and its slow state is estimated from the
observation alone.  It is the analytic theory used for control beyond its steady inverse
(which is what :class:`~agents.controllers.AveragedModelController` uses).

Prediction model
----------------
Slow state ``(V, a, psi)`` in the Cartesian amplitude coordinates ``p = a cos psi``,
``q = a sin psi`` (bounded at ``a = 0``, where psi is undefined; the right-hand side is the
env's :func:`vibrobot_env.averaged_ode.averaged_rhs_cartesian`), plus ``chi = c / 2`` from the
unfolded rotor phase difference ``c = phi2 - phi1``.  Per control interval the rotors slew the
phase shift to the command by the env's own actuator plan
(:func:`vibrobot_env.envs.kernel.plan_slews`): rotor 2 runs ``rate`` faster for ``t_slew``, so
``chi' = rate / 2`` and the mean detuning in psi' gains ``rate / 2`` (eq. 22 with
``Delta_2 - Delta_1 = rate / eps``), then both rotors turn at ``nu = sqrt(2) + sign eps delta``.
Each piece is integrated with ``substeps`` classical Runge-Kutta steps, together with
``X' = V``, so the model predicts the interval's mean velocity, the quantity the benchmark
scores.  The interval lasts ``periods_per_step 2 pi / nu``.  The plan search predicts all
its candidates with the compiled :func:`predict_plans` (the same arithmetic as the numpy
:meth:`AveragedMPCController.predict_interval`, in the same order, one candidate at a time:
about 10x faster on the benchmark than the numpy version, and equal to it to the last bit on
the machines tried).

``forcing_correction=True`` evaluates the averaged equations with ``alpha nu^2 / 2`` and
``beta nu^2 / 2`` in place of alpha and beta (the rotor speed's true ``nu^2`` instead of
averaging's 2; :mod:`vibrobot_env.averaged`, "Limits of the theory", shows that it closes most
of the theory's +-Delta asymmetry error).  Off by default: the model is then the paper's.

Observer
--------
After every interval the model is advanced from the last estimate with the action actually
applied, and corrected by the measurements in the observation:

* the unfolded phase ``c`` is re-synchronised to the measured folded phase shift (of ``f`` and
  ``2 pi - f``, the one nearer to the prediction);
* a velocity offset ``d`` (an output disturbance: what the averaged model gets wrong in
  steady state, about 10 % of v_top at the prototype) integrates the innovation
  ``v_meas - d - Vbar_pred`` with gain ``offset_gain`` while the velocity has settled, and
  ``V`` moves by ``velocity_gain`` times the innovation.  The controller then tracks
  ``r - d`` on the model, which makes it offset-free (no steady-state error wherever the
  model's steady map is monotone), as an integrator does for the feedback controller.  On a
  target change ``d`` is rescaled by ``|r_new / r_old|`` (at most 2; the model's error grows
  with the speed in both directions);
* psi, the spring mode's phase relative to the rotors, is not measured; before the updates
  above it is corrected by one Gauss-Newton step that explains the velocity and amplitude
  innovations of the last interval by a change of the interval's starting psi (sensitivity
  by a finite difference of the model; ``psi_gain``).  Without it psi drifts from the truth
  and the model's predictions of how the forcing pumps or damps the amplitude turn wrong;
* the amplitude likewise, with its own offset ``d_a`` (``amplitude_offset_gain``) and gain
  ``amplitude_gain``.

Envelope
--------
The model does not hold the spring amplitude at large amplitudes (psi is not measured, and a
phase slew puts the forcing on the spring's resonance), so three rules act on the *measured*
amplitude (the parameters ``brake_fraction``, ``release_fraction``,
``amplitude_change_weight``): a supervisor that brakes (phi0 = 0) from 0.64 of the half
envelope until 0.2 of it, and a move suppression that grows with the amplitude above a steady
one.  ``docs/mpc.md`` has the measurements behind the levels.

The plan search is the oracle's (:func:`~agents.controllers.mpc_common.search_plans`), with
the hold centre the model's steady inverse (:func:`vibrobot_env.averaged.controls_for_velocity`)
of ``r - d``, and the cost the benchmark metric of the predicted ``Vbar + d``.
"""

from __future__ import annotations

import math
from typing import Any

import numba as nb
import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import BasePolicy, default_v_top, env_core
from agents.controllers.model_based import TabulatedInverse
from agents.controllers.mpc_common import (
    N_PLAN_COMMON,
    PLAN_COST,
    PLAN_SIGN_HELD,
    PLAN_STARTED,
    PLAN_TARGET,
    MPCSettings,
    PlanStateLayout,
    horizon_weights,
    plan_cost,
    search_plans,
    shift_plans,
    target_changed,
)
from vibrobot_env.averaged import controls_for_velocity, max_velocity
from vibrobot_env.averaged_ode import TINY_AMPLITUDE, averaged_rhs_cartesian, averaged_rhs_cartesian_one
from vibrobot_env.envs.data_contract import (
    OBS_MEAN_VELOCITY,
    OBS_PHASE_SHIFT,
    OBS_PREVIOUS_MEAN_VELOCITY,
    OBS_SPRING_AMPLITUDE,
    OBS_TARGET_VELOCITY,
)
from vibrobot_env.envs.kernel import plan_slews, slew_rates, slew_to_phase
from vibrobot_env.params import VibroParams

__all__ = ["DEFAULT_SETTINGS", "AveragedMPCController", "predict_plans", "unfold_phase"]

SQRT2 = math.sqrt(2.0)
TWO_PI = 2.0 * math.pi
PI = math.pi
#: Largest factor by which the velocity offset is rescaled on a target change.
MAX_RESCALE = 2.0
#: Default search settings: the oracle's, with a sign dwell of 3 intervals (without it the
#: model walks into sign toggling that pumps the plant's spring to amplitudes of 30-90; the
#: averaged model does not predict that growth).
DEFAULT_SETTINGS = MPCSettings(min_sign_hold=3)
#: Finite-difference step [rad], damping and largest step [rad] of the psi correction.
PSI_STEP, PSI_DAMPING, PSI_MAX_STEP = 0.05, 1e-3, 0.5
#: Cost per unit of predicted amplitude above ``max_amplitude`` (makes such plans lose to any
#: plan that stays below it).
AMPLITUDE_PENALTY = 100.0

#: The controller's own slots of the carried state (:class:`~.mpc_common.PlanStateLayout`):
#: the slow-state estimate ``V, p, q, c``, the velocity and amplitude offsets, and whether the
#: envelope supervisor brakes.
S_V, S_P, S_Q, S_C, S_OFFSET, S_AMP_OFFSET, S_BRAKING = range(N_PLAN_COMMON, N_PLAN_COMMON + 7)
N_OWN_SLOTS = 7


# ---------------------------------------------------------------------- compiled prediction
# The same arithmetic as AveragedMPCController.predict_interval (numpy, the reference), one
# candidate at a time: the same operations in the same order (numba does not reassociate or
# contract floating-point operations without fastmath), so the two agree to the last bit
# wherever numpy's and the C library's sin / asin / hypot do (tests/test_mpc.py checks it).


@nb.njit(cache=True)
def _integrate_piece_one(V, p, q, X, duration, substeps, chi0, chi_rate, mean_detuning, eps, alpha, beta):
    """Classical RK4 over one piece of constant rotor speeds (``X' = V`` alongside).  A piece
    of zero duration (no slew) leaves the state as it is; at a constant chi (``chi_rate``
    0) sin(chi) is evaluated once."""
    if duration == 0.0:
        return V, p, q, X
    dt = duration / substeps
    h = 0.5 * dt
    w6 = dt / 6.0
    fixed_chi = chi_rate == 0.0
    s_fixed = math.sin(chi0 + chi_rate * 0.0)
    t = 0.0
    for _ in range(substeps):
        t2 = t + 0.5 * dt
        t4 = t + dt
        s1 = s_fixed if fixed_chi else math.sin(chi0 + chi_rate * t)
        s2 = s_fixed if fixed_chi else math.sin(chi0 + chi_rate * t2)
        s4 = s_fixed if fixed_chi else math.sin(chi0 + chi_rate * t4)
        k1v, k1p, k1q = averaged_rhs_cartesian_one(V, p, q, s1, mean_detuning, eps, alpha, beta)
        v2, p2, q2 = V + h * k1v, p + h * k1p, q + h * k1q
        k2v, k2p, k2q = averaged_rhs_cartesian_one(v2, p2, q2, s2, mean_detuning, eps, alpha, beta)
        v3, p3, q3 = V + h * k2v, p + h * k2p, q + h * k2q
        k3v, k3p, k3q = averaged_rhs_cartesian_one(v3, p3, q3, s2, mean_detuning, eps, alpha, beta)
        v4, p4, q4 = V + dt * k3v, p + dt * k3p, q + dt * k3q
        k4v, k4p, k4q = averaged_rhs_cartesian_one(v4, p4, q4, s4, mean_detuning, eps, alpha, beta)
        X = X + w6 * (V + 2.0 * v2 + 2.0 * v3 + v4)
        V = V + w6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        p = p + w6 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p)
        q = q + w6 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        t = t4
    return V, p, q, X


@nb.njit(cache=True)
def predict_plans(
    V0,
    p0,
    q0,
    c0,
    a0,
    sign,
    eps,
    alpha,
    beta,
    delta,
    periods_per_step,
    phase_slew,
    substeps,
    forcing_correction,
):
    """The averaged model over plans: :meth:`AveragedMPCController.predict_means` compiled.

    ``V0, p0, q0, c0`` (K,) are the slow states, ``a0, sign`` (K, H) the plans, ``eps, alpha,
    beta, delta`` the nominal plant.  Returns ``(means, amplitudes, V, p, q, c)``: the
    interval-mean velocities and end amplitudes ``a = hypot(p, q)`` (K, H) and the states
    (K,) at the end of the horizon.
    """
    k_count, h_count = a0.shape
    means = np.empty((k_count, h_count))
    amplitudes = np.empty((k_count, h_count))
    V_end = np.empty(k_count)
    p_end = np.empty(k_count)
    q_end = np.empty(k_count)
    c_end = np.empty(k_count)
    for i in range(k_count):
        V, p, q, c = V0[i], p0[i], q0[i], c0[i]
        for j in range(h_count):
            sg = sign[i, j]
            phase_target = 0.5 * (min(max(a0[i, j], -1.0), 1.0) + 1.0) * math.pi
            nu = SQRT2 + sg * eps * delta
            duration = periods_per_step * TWO_PI / nu
            up, down = slew_rates(alpha, nu, phase_slew)
            rate, t_slew = slew_to_phase(c % TWO_PI, phase_target, up, down)
            t_slew = min(t_slew, duration)
            m_alpha, m_beta = alpha, beta
            if forcing_correction:
                nu2 = (SQRT2 + sg * eps * delta) ** 2
                m_alpha = alpha * nu2 / 2.0
                m_beta = beta * nu2 / 2.0
            detuning = sg * eps * delta
            V, p, q, X = _integrate_piece_one(
                V,
                p,
                q,
                0.0,
                t_slew,
                substeps,
                0.5 * c,
                0.5 * rate,
                detuning + 0.5 * rate,
                eps,
                m_alpha,
                m_beta,
            )
            c = (c + rate * t_slew) % TWO_PI
            V, p, q, X = _integrate_piece_one(
                V, p, q, X, duration - t_slew, substeps, 0.5 * c, 0.0, detuning, eps, m_alpha, m_beta
            )
            means[i, j] = X / duration
            amplitudes[i, j] = math.hypot(p, q)
        V_end[i], p_end[i], q_end[i], c_end[i] = V, p, q, c
    return means, amplitudes, V_end, p_end, q_end, c_end


def unfold_phase(folded: NDArray[np.float64], predicted: NDArray[np.float64]) -> NDArray[np.float64]:
    """The unfolded phase difference ``c = phi2 - phi1`` (mod 2 pi) from the measured folded
    phase shift ``folded`` in [0, pi]: of ``folded`` and ``2 pi - folded``, the one nearer the
    ``predicted`` c."""
    alt = TWO_PI - folded
    dist = np.abs(np.mod(folded - predicted + math.pi, TWO_PI) - math.pi)
    dist_alt = np.abs(np.mod(alt - predicted + math.pi, TWO_PI) - math.pi)
    return np.where(dist <= dist_alt, folded, alt)


class AveragedMPCController(BasePolicy):
    """Observation-only MPC on the averaged model (see the module docstring).

    Parameters
    ----------
    params: the *nominal* plant (the model's parameters; a randomized episode differs).
    v_top, amplitude_scale: the env's velocity and amplitude normalisers.
    periods_per_step, phase_slew: the env's interval length and the actuator's slew limit.
    settings: horizon, cost and plan search (:class:`~.mpc_common.MPCSettings`).
    substeps: Runge-Kutta steps per piece (slew and hold) of an interval.
    forcing_correction: use ``alpha nu^2/2``, ``beta nu^2/2`` (see the module docstring).
    offset_gain, velocity_gain, amplitude_offset_gain, amplitude_gain: observer gains.
    offset_limit: the velocity offset is clipped to ``+-offset_limit v_top`` (the averaged
        model's steady error is below 0.12 v_top at the prototype; a larger offset means the
        plant is in a regime the model does not describe, e.g. stick-slip near zero speed).
    offset_settle_band: the velocity offset integrates only while the measured velocity has
        settled, ``|v - v_prev| <=`` this (units of v_top): it stands for the model's steady
        error, and a transient's mismatch goes into ``V`` instead.
    amplitude_offset_limit: the amplitude offset is clipped to this (the model's steady
        amplitude error is about 0.2 at the prototype).
    psi_gain: gain of the psi correction (0: psi from the model alone; 1: a full Gauss-Newton
        step).
    max_amplitude: plans whose predicted spring amplitude ``a`` (half the deflection) exceeds
        this lose to every plan that does not (the controller's own envelope, on what it
        measures; the exact plant's steady ``a`` is at most 3.25, the transient from rest
        overshoots to about 5.75).  At 6 the model, which overestimates the growth from rest,
        braked in the middle of ordinary starts and re-pumped the spring to a = 12; 8 keeps
        starts clean and still forbids the runaway.
    deflection_limit: the spring envelope ``|x2 - x1|`` [l] the supervisor keeps away from
        (``from_env`` reads the smaller of the env's ``envelope`` lengths; None, e.g. on
        VibroBot-v0: no supervisor).  Its half, ``a_env``, is the limit of the amplitude ``a``
        of the half deflection, which the observation's ``spring_amplitude`` measures.
    brake_fraction, release_fraction: the envelope supervisor (:meth:`_supervise`).  A
        *measured* amplitude at or above ``brake_fraction a_env`` (8 at the prototype's
        25 l, the plan's own cap ``max_amplitude``: the plant has left what the model
        predicted) makes the controller brake (phi0 = 0, which pumps no spring oscillation,
        so friction damps it) until the measured amplitude is at or below
        ``release_fraction a_env`` (2.5: a steady amplitude; with a larger residual
        oscillation, whose phase psi the observer does not know, the MPC's next boost
        re-pumped the spring within 1-2 intervals, and a brake started from a = 9 overshot
        to the envelope).
    amplitude_change_weight, steady_fraction: move suppression that grows with the measured
        amplitude above a steady one: each plan costs ``amplitude_change_weight *
        max(a_meas - steady_fraction a_env, 0)`` per unit of mean ``|change of a0|``.  At a
        large amplitude the MPC otherwise commands large back-and-forth phase slews; a slew
        moves the rotors' mean speed by ``rate / 2`` onto the spring's resonance, and the
        model, which does not know psi, predicts damping where the plant is pumped.
    change_weight: cost per unit of mean |change of a0| between consecutive intervals of a
        plan (move suppression; 0: none).
    seed: seed of the cross-entropy sampling (deterministic given it).
    """

    name = "averaged_mpc"
    #: Whether the velocity offset is rescaled by ``|r_new / r_old|`` on a target change.
    rescale_offset_on_change = True

    def __init__(
        self,
        params: VibroParams | None = None,
        v_top: float | None = None,
        *,
        amplitude_scale: float | None = None,
        periods_per_step: int = 5,
        phase_slew: float = 0.1,
        settings: MPCSettings | None = None,
        substeps: int = 4,
        forcing_correction: bool = False,
        offset_gain: float = 0.5,
        velocity_gain: float = 0.3,
        amplitude_offset_gain: float = 0.5,
        amplitude_gain: float = 0.5,
        offset_limit: float = 0.15,
        offset_settle_band: float = 0.04,
        amplitude_offset_limit: float = 0.5,
        psi_gain: float = 0.25,
        max_amplitude: float = 8.0,
        deflection_limit: float | None = 25.0,
        amplitude_change_weight: float = 0.03,
        steady_fraction: float = 0.25,
        brake_fraction: float = 0.64,
        release_fraction: float = 0.2,
        change_weight: float = 0.0,
        seed: int = 0,
    ):
        self.params = VibroParams.prototype() if params is None else params
        prm = self.params
        self.v_top = default_v_top(prm) if v_top is None else float(v_top)
        self.amplitude_scale = (
            prm.beta / (SQRT2 * prm.delta) if amplitude_scale is None else float(amplitude_scale)
        )
        self.periods_per_step = int(periods_per_step)
        self.phase_slew = float(phase_slew)
        self.settings = DEFAULT_SETTINGS if settings is None else settings
        self.horizon = int(self.settings.horizon)
        self.substeps = int(substeps)
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps!r}")
        self.forcing_correction = bool(forcing_correction)
        self.gains = (
            float(offset_gain),
            float(velocity_gain),
            float(amplitude_offset_gain),
            float(amplitude_gain),
        )
        self.offset_limit = float(offset_limit)
        self.offset_settle_band = float(offset_settle_band)
        self.max_amplitude = float(max_amplitude)
        self.amplitude_offset_limit = float(amplitude_offset_limit)
        self.psi_gain = float(psi_gain)
        self.change_weight = float(change_weight)
        half = math.inf if deflection_limit is None else 0.5 * float(deflection_limit)
        if not 0.0 < release_fraction <= brake_fraction:
            raise ValueError(
                f"need 0 < release_fraction <= brake_fraction, got {release_fraction!r}, {brake_fraction!r}"
            )
        self.deflection_limit = None if deflection_limit is None else float(deflection_limit)
        self.amplitude_change_weight = float(amplitude_change_weight)
        self.steady_amplitude = steady_fraction * half if math.isfinite(half) else 3.25
        self.brake_amplitude = brake_fraction * half
        self.release_amplitude = min(release_fraction * half, self.brake_amplitude)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.layout = PlanStateLayout(self.horizon, N_OWN_SLOTS)
        self.state_size = self.layout.size
        self.weights = horizon_weights(self.horizon, self.settings.terminal_weight)
        self._inverse = self._steady_inverse()

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> AveragedMPCController:
        """Build for ``env``: its nominal parameters, normalisers, interval and slew limit."""
        core = env_core(env)
        envelope = core.config.get("envelope") or {}
        limits = [float(v) for v in envelope.values() if v is not None]
        if "deflection_limit" not in kwargs:
            kwargs["deflection_limit"] = min(limits) if limits else None
        return cls(
            core.params,
            v_top=core.scales.velocity,
            amplitude_scale=core.scales.amplitude,
            periods_per_step=core.config["periods_per_step"],
            phase_slew=core.config["phase_slew"],
            **kwargs,
        )

    # ------------------------------------------------------------------ the model
    def model_params(self, sign: Any) -> tuple[Any, Any, Any]:
        """``(eps, alpha, beta)`` of the averaged equations for detuning ``sign`` (arrays)."""
        prm = self.params
        sign = np.asarray(sign, dtype=np.float64)
        if not self.forcing_correction:
            return prm.eps, prm.alpha, prm.beta
        nu2 = (SQRT2 + sign * prm.eps * prm.delta) ** 2
        return prm.eps, prm.alpha * nu2 / 2.0, prm.beta * nu2 / 2.0

    def _steady_inverse(self) -> TabulatedInverse:
        """The paper model's steady inverse (also the hold centre with ``forcing_correction``:
        the corrected alpha can violate eq. (9) as a plant, so it has no
        :class:`VibroParams`; the search's hold offsets absorb the difference)."""
        prm = self.params
        vmax = float(max_velocity(prm))

        def controls(v):
            return controls_for_velocity(prm, v)

        return TabulatedInverse(controls, -vmax, vmax)

    def _integrate_piece(self, y, duration, chi0, chi_rate, mean_detuning, eps, alpha, beta):
        """RK4 over one piece of constant rotor speeds; ``y = [V, p, q, X]`` (arrays)."""
        dt = duration / self.substeps

        def f(state, t):
            V, p, q, _ = state
            dV, dp, dq = averaged_rhs_cartesian(V, p, q, chi0 + chi_rate * t, mean_detuning, eps, alpha, beta)
            return (dV, dp, dq, V)

        t = np.zeros_like(duration)
        for _ in range(self.substeps):
            k1 = f(y, t)
            k2 = f([y[i] + 0.5 * dt * k1[i] for i in range(4)], t + 0.5 * dt)
            k3 = f([y[i] + 0.5 * dt * k2[i] for i in range(4)], t + 0.5 * dt)
            k4 = f([y[i] + dt * k3[i] for i in range(4)], t + dt)
            y = [y[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4)]
            t = t + dt
        return y

    def predict_interval(self, V, p, q, c, a0, sign):
        """Advance the model one control interval under action ``(a0, sign)`` (arrays).

        Returns ``(V, p, q, c, mean_velocity)`` at the interval's end.
        """
        prm = self.params
        sign = np.asarray(sign, dtype=np.float64)
        phase_target = 0.5 * (np.clip(a0, -1.0, 1.0) + 1.0) * math.pi
        nu = SQRT2 + sign * prm.eps * prm.delta
        duration = self.periods_per_step * TWO_PI / nu
        rate, t_slew = plan_slews(
            np.asarray(c, dtype=np.float64), phase_target, nu, prm.alpha, self.phase_slew
        )
        t_slew = np.minimum(t_slew, duration)
        eps, alpha, beta = self.model_params(sign)
        detuning = sign * prm.eps * prm.delta
        y = [
            np.asarray(V, dtype=np.float64),
            np.asarray(p, dtype=np.float64),
            np.asarray(q, dtype=np.float64),
            np.zeros(np.shape(V)),
        ]
        y = self._integrate_piece(y, t_slew, 0.5 * c, 0.5 * rate, detuning + 0.5 * rate, eps, alpha, beta)
        c_end = np.mod(c + rate * t_slew, TWO_PI)
        y = self._integrate_piece(y, duration - t_slew, 0.5 * c_end, 0.0, detuning, eps, alpha, beta)
        return y[0], y[1], y[2], c_end, y[3] / duration

    def predict_means(self, V, p, q, c, a0, sign) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Model interval-mean velocities and end amplitudes ``(K, H)`` of plans ``a0``,
        ``sign`` ``(K, H)`` from slow states ``V, p, q, c`` ``(K,)`` (no offset added): the
        compiled :func:`predict_plans`, which repeats :meth:`predict_interval` interval by
        interval."""
        means, amplitudes, *_ = self._predict_plans(V, p, q, c, a0, sign)
        return means, amplitudes

    def _plan_means(self, st, owners, a0, sign):
        """:meth:`predict_means` of plans ``a0, sign`` ``(K, H)`` from the slow states of the
        copies ``owners`` ``(K,)`` in the carried state ``st`` (a subclass whose model has
        per-copy parameters reads them from ``st``)."""
        return self.predict_means(
            st[owners, S_V], st[owners, S_P], st[owners, S_Q], st[owners, S_C], a0, sign
        )

    def _hold_controls(self, st, velocity):
        """The steady controls ``(phase, sign)`` for the velocities ``velocity`` ``(n,)`` of
        the model (the hold centre of the structured plans; ``st`` the carried state)."""
        return self._inverse(velocity)

    def _plan_model(self) -> tuple[Any, tuple[Any, ...]]:
        """The compiled prediction over plans and its arguments after the common ones (a
        subclass with another model returns its own)."""
        return predict_plans, (self.forcing_correction,)

    def _predict_plans(self, V, p, q, c, a0, sign):
        kernel, extra = self._plan_model()
        prm = self.params
        arrays = (np.ascontiguousarray(x, dtype=np.float64) for x in (V, p, q, c, a0, sign))
        return kernel(
            *arrays,
            float(prm.eps),
            float(prm.alpha),
            float(prm.beta),
            float(prm.delta),
            float(self.periods_per_step),
            self.phase_slew,
            self.substeps,
            *extra,
        )

    def _advance(self, V, p, q, c, a0, sign):
        """:meth:`predict_interval` of one interval per copy, compiled: ``(V, p, q, c, mean)``."""
        means, _, V, p, q, c = self._predict_plans(
            V, p, q, c, np.reshape(a0, (-1, 1)), np.reshape(sign, (-1, 1))
        )
        return V, p, q, c, means[:, 0]

    # ------------------------------------------------------------------ the observer
    def _predict_with_psi_correction(self, st, v_meas, a_meas):
        """Advance the estimate over the last interval and correct psi (not measured) by one
        Gauss-Newton step on the velocity and amplitude innovations, with the sensitivity of
        the prediction to the start psi taken by a finite difference of the model."""
        args = (st[:, S_C], st[:, self.layout.a0.start], st[:, self.layout.sign.start])
        V, p, q, c, vbar = self._advance(st[:, S_V], st[:, S_P], st[:, S_Q], *args)
        a_pred = np.hypot(p, q)
        if self.psi_gain <= 0.0:
            return V, p, q, c, vbar, a_pred
        h = PSI_STEP
        p0, q0 = st[:, S_P], st[:, S_Q]
        p1 = p0 * math.cos(h) - q0 * math.sin(h)
        q1 = p0 * math.sin(h) + q0 * math.cos(h)
        V1, p1e, q1e, _, vbar1 = self._advance(st[:, S_V], p1, q1, *args)
        jac_v = (vbar1 - vbar) / (h * self.v_top)
        jac_a = (np.hypot(p1e, q1e) - a_pred) / (h * self.amplitude_scale)
        res_v = (v_meas - st[:, S_OFFSET] - vbar) / self.v_top
        res_a = (a_meas - st[:, S_AMP_OFFSET] - a_pred) / self.amplitude_scale
        step = self.psi_gain * (jac_v * res_v + jac_a * res_a) / (jac_v * jac_v + jac_a * jac_a + PSI_DAMPING)
        step = np.clip(step, -PSI_MAX_STEP, PSI_MAX_STEP)
        frac = step / h
        V = V + frac * (V1 - V)
        p = p + frac * (p1e - p)
        q = q + frac * (q1e - q)
        vbar = vbar + frac * (vbar1 - vbar)
        return V, p, q, c, vbar, np.hypot(p, q)

    def _observe(self, obs, st, fresh):
        """Update the filter columns of ``st`` from the observation (in place)."""
        g_off, g_v, g_aoff, g_a = self.gains
        v_meas = obs[:, OBS_MEAN_VELOCITY] * self.v_top
        a_meas = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        folded = 0.5 * (obs[:, OBS_PHASE_SHIFT] + 1.0) * math.pi
        V, p, q, c, vbar, a_pred = self._predict_with_psi_correction(st, v_meas, a_meas)
        c = unfold_phase(folded, c)
        limit = self.offset_limit * self.v_top
        v_prev = obs[:, OBS_PREVIOUS_MEAN_VELOCITY] * self.v_top
        settled = np.abs(v_meas - v_prev) <= self.offset_settle_band * self.v_top
        offset = np.where(
            settled, st[:, S_OFFSET] + g_off * (v_meas - st[:, S_OFFSET] - vbar), st[:, S_OFFSET]
        )
        offset = np.clip(offset, -limit, limit)
        V = V + g_v * (v_meas - offset - vbar)
        a_off = np.clip(
            st[:, S_AMP_OFFSET] + g_aoff * (a_meas - st[:, S_AMP_OFFSET] - a_pred),
            -self.amplitude_offset_limit,
            self.amplitude_offset_limit,
        )
        a_new = np.maximum(a_pred + g_a * (a_meas - a_off - a_pred), 0.0)
        big = a_pred > TINY_AMPLITUDE
        scale = np.where(big, a_new / np.where(big, a_pred, 1.0), 0.0)
        p, q = np.where(big, p * scale, a_new), np.where(big, q * scale, 0.0)
        # a fresh episode: the plant starts from the state the observation shows (at rest)
        st[:, S_V] = np.where(fresh, v_meas, V)
        st[:, S_P] = np.where(fresh, a_meas, p)
        st[:, S_Q] = np.where(fresh, 0.0, q)
        st[:, S_C] = np.where(fresh, folded, c)
        st[:, S_OFFSET] = np.where(fresh, 0.0, offset)
        st[:, S_AMP_OFFSET] = np.where(fresh, 0.0, a_off)

    def _target_path(self, st, target, fresh):
        """The targets ``(n, 1)`` or ``(n, H)`` the plan cost compares the horizon's predicted
        velocities with: here the target the observation shows, held constant (``st``, the
        carried state, may be updated in place by a subclass)."""
        return target[:, None]

    def _amplitude_excess(self, st, owners, amplitudes):
        """Sum over a plan's intervals of the predicted amplitude above ``max_amplitude``
        (``amplitudes`` (K, H) of the plans of copies ``owners``; ``st`` the carried state)."""
        return np.maximum(amplitudes - self.max_amplitude, 0.0).sum(axis=1)

    # ------------------------------------------------------------------ the supervisor
    def _supervise(self, obs, st, fresh):
        """The envelope supervisor (updates ``st[:, S_BRAKING]``; returns which copies brake).

        A *measured* amplitude at or above ``brake_amplitude`` starts braking (phi0 = 0, which
        pumps no spring oscillation, so friction damps it), and the copy brakes until the
        measured amplitude is back at or below ``release_amplitude`` (hysteresis: the MPC
        does not re-pump the spring at once)."""
        a_meas = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        braking = st[:, S_BRAKING] > 0.0
        braking = ~fresh & np.where(braking, a_meas > self.release_amplitude, a_meas >= self.brake_amplitude)
        st[:, S_BRAKING] = braking.astype(np.float64)
        return braking

    # ------------------------------------------------------------------ the policy
    def restart(self) -> None:
        """A new rollout: the sampling generator starts again from ``seed``."""
        self.rng = np.random.default_rng(self.seed)

    def _act(self, obs, state, deterministic):
        lay = self.layout
        st = state.copy()
        fresh = st[:, PLAN_STARTED] == 0.0
        self._observe(obs, st, fresh)
        target = obs[:, OBS_TARGET_VELOCITY] * self.v_top
        last = st[:, PLAN_TARGET]
        changed = fresh | target_changed(target, last, self.v_top)
        # a copy the supervisor has just released re-plans from the structured family (its
        # warm start is the coasting plan)
        a_now = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        changed |= (st[:, S_BRAKING] > 0.0) & (a_now <= self.release_amplitude)
        ratio = np.clip(np.abs(target / np.where(last == 0.0, 1.0, last)), 0.0, MAX_RESCALE)
        if self.rescale_offset_on_change:
            st[:, S_OFFSET] = np.where(changed & ~fresh, st[:, S_OFFSET] * ratio, st[:, S_OFFSET])
        offset = st[:, S_OFFSET]
        plan_a0, plan_s = st[:, lay.a0], st[:, lay.sign]
        last_a0, last_sign = plan_a0[:, 0].copy(), plan_s[:, 0].copy()  # the action applied last
        warm_a0, warm_s = shift_plans(plan_a0, plan_s)

        # move suppression that grows with the measured amplitude above a steady one: large
        # back-and-forth phase slews at a large amplitude pump the spring (the slew moves the
        # mean rotor speed onto the spring's resonance) in a way the model, not knowing psi,
        # misjudges
        a_obs = obs[:, OBS_SPRING_AMPLITUDE] * self.amplitude_scale
        excess = np.maximum(a_obs - self.steady_amplitude, 0.0)

        target_path = self._target_path(st, target, fresh)

        def score(owners, a0, sg):
            means, amps = self._plan_means(st, owners, a0, sg)
            over = self._amplitude_excess(st, owners, amps)
            errors = np.abs(means + offset[owners, None] - target_path[owners]) / self.v_top
            cost = plan_cost(errors, self.weights) + AMPLITUDE_PENALTY * over
            weight = self.change_weight + self.amplitude_change_weight * excess[owners]
            if np.any(weight > 0.0):
                prev = np.concatenate([last_a0[owners][:, None], a0[:, :-1]], axis=1)
                cost = cost + weight * np.abs(a0 - prev).mean(axis=1)
            return cost

        hold_phase, hold_sign = self._hold_controls(st, target - offset)
        # the local search keeps the plan's detuning sign: when the learnt offset has moved
        # the steady inverse of r - d to the other sign (e.g. a target near zero that the
        # plant misses at phi0 = 0), search the structured plans around it again
        changed |= ~fresh & (hold_sign != plan_s[:, -1])
        held = np.where(fresh, np.inf, st[:, PLAN_SIGN_HELD])
        best_a0, best_s, best_score = search_plans(
            score,
            changed,
            fresh,
            warm_a0,
            warm_s,
            hold_phase,
            hold_sign,
            self.settings,
            self.rng,
            last_sign=last_sign,
            held=held,
            previous_cost=np.where(fresh, np.inf, st[:, PLAN_COST]),
        )
        st[:, PLAN_COST] = best_score
        runaway = self._supervise(obs, st, fresh)
        best_a0[runaway] = -1.0
        best_s[runaway] = last_sign[runaway][:, None]
        st[:, PLAN_SIGN_HELD] = np.where(best_s[:, 0] == last_sign, held + 1.0, 1.0)
        st[:, lay.a0] = best_a0
        st[:, lay.sign] = best_s
        st[:, PLAN_TARGET] = np.where(changed, target, last)  # the target of the last re-plan
        st[:, PLAN_STARTED] = 1.0
        return np.stack([best_a0[:, 0], best_s[:, 0]], axis=1), st

    def __repr__(self) -> str:
        return (
            f"AveragedMPCController({self.params!r}, v_top={self.v_top:.6g}, "
            f"settings={self.settings!r}, forcing_correction={self.forcing_correction})"
        )
