"""Reproduction of the paper's section 4 (numbers and Figs. 3-6) for the Ilmenau prototype.

Three sources are put side by side for every number printed in section 4:

* **paper** -- the value printed in the paper (read off its Figs. 3-6 or computed from its
  formulas, as stated there);
* **averaged model** -- this package's averaged theory (:mod:`vibrobot_env.averaged`: the
  steady state of (25)-(27) / (28)-(29) in the derived form, and the approximate system
  (31), (33), (35));
* **exact ODE** -- the exact stick-slip equations (6)-(8) integrated from rest
  (:func:`vibrobot_env.dynamics.simulate`, the paper's zero initial conditions), detuning
  Delta = +1 as in the paper's simulations.

Measuring the exact motion
--------------------------
The rotors turn at ``nu = sqrt(2) + eps Delta``; one excitation period is ``T = 2 pi / nu``.
The run from rest lasts ``n_periods`` whole periods and is sampled ``samples_per_period`` times
per period (the sampling is exact: the core is a closed-form solution, sampling does not change
the trajectory).

* **Period means.**  ``m_k = (X(t_{k+1}) - X(t_k)) / T`` with ``t_k = k T``: the mean velocity
  of the midpoint ``X = (x1 + x2)/2`` over period k.  Averaging over a whole rotor period removes
  the rotor-frequency ripple of ``X'`` (amplitude ``eps beta nu |cos(phi0/2)|`` from the rotor
  forces, plus O(eps) from friction).
* **Steady.**  A window of ``window`` consecutive period means is *steady* if its spread
  ``max m - min m`` is at most ``rtol`` times the absolute value of its mean.  The motion is
  steady from period ``k_s`` on if every window starting at ``k >= k_s`` (up to the end of the
  run) is steady; the spread test is stricter than comparing consecutive means, which can pass
  at a turning point of the slow oscillatory approach (the averaged model's eigenvalues at the prototype are
  ``-0.0075 +- 0.051 i``: a decaying oscillation of period ~120, i.e. ~28 excitation periods).
  The **steady window** is ``[k_s T, n_periods T]``; **velocity** is the mean over it,
  ``(X(end) - X(k_s T)) / (end - k_s T)``; the largest relative deviation of a period mean in the
  steady window from that velocity is reported as ``max_rel_deviation``.
* **Amplitude** (exact counterpart of ``a``, eq. 12: ``x2 - x1 = 2 a cos phi``), over the last
  ``window`` periods of the half deflection ``y = (x2 - x1)/2``:
  ``amplitude`` = half the peak-to-peak of y (what a plot shows), and
  ``amplitude_fundamental`` = the amplitude of its first harmonic at the rotor frequency,
  ``|c|`` with ``c = mean(2 y exp(-i theta))`` and ``theta = nu t + phi0/2`` the mean rotor
  phase ``(phi1 + phi2)/2``.  Since ``y = a cos(theta - psi)`` in the variables (12), (18), the
  steady phase is ``psi = -arg c`` and the offset of (30) is ``delta = psi - pi/2``.
* ``u = V / (sqrt(2) amplitude)`` (eq. 24), with the half peak-to-peak amplitude.
* Diagnostics: ``settle_time``, the end of the last period whose mean lies outside
  ``SETTLE_RTOL`` = 1 % of V (a coarse, visual settling time); ``velocity_ripple``, half the
  peak-to-peak of ``X' = (v1 + v2)/2`` over the last ``window`` periods; ``stuck_fraction`` and
  ``switches_per_period`` of each body over ``window`` further periods of the steady motion;
  ``chord_velocity = X(end) / end``, the mean velocity from rest including the start-up.

Everything here is computed; nothing is read back from a cache.  The whole computation takes a
few seconds.  Plotting functions import matplotlib lazily.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import brentq

from vibrobot_env.averaged import (
    AveragedTrajectory,
    amplitude_from_u,
    approximate_steady_state,
    gamma_squared_from_u,
    integrate_averaged,
    steady_state,
)
from vibrobot_env.dynamics import advance, simulate
from vibrobot_env.params import SQRT2, VibroParams

__all__ = [
    "DEFAULT_N_PERIODS",
    "PAPER",
    "ExactRun",
    "Reproduction",
    "amplitude_printed_29",
    "averaged_with_rotor_speed",
    "measure_exact",
    "reproduce",
    "steady_onset",
    "table_markdown",
    "write_figures",
    "write_outputs",
]

PI = math.pi

#: Length of each exact run from rest, in excitation periods (~1714 time units at Delta = +1).
DEFAULT_N_PERIODS = 400
#: Samples per excitation period of the exact runs.
DEFAULT_SAMPLES_PER_PERIOD = 128
#: Steady-state test: window length [periods] and relative spread tolerance.
DEFAULT_WINDOW = 20
DEFAULT_RTOL = 1e-4
#: Band around the steady velocity used for the (coarser, visual) settling time.
SETTLE_RTOL = 0.01

#: Every number printed in section 4 of the paper: key -> (label, paper value, as printed,
#: where it comes from).  The keys are those of ``numbers.json``.
PAPER: dict[str, tuple[str, float, str, str]] = {
    "eq36.eps": ("eq. (36): ε", 0.052, "0.052", "eq. (5) with (36)"),
    "eq36.alpha": ("eq. (36): α", 0.44, "0.44", "eq. (5) with (36)"),
    "eq36.beta": ("eq. (36): β", 4.41, "4.41", "eq. (5) with (36)"),
    "pi.u": ("φ0 = π, eqs. (28)-(29): u", 0.65, "≈ 0.65", "read off Fig. 3"),
    "pi.a": ("φ0 = π, eqs. (28)-(29): a", 3.1, "≈ 3.1", "read off Fig. 4"),
    "pi.V": ("φ0 = π, eqs. (28)-(29): V = √2 a u", 2.84, "≈ 2.84", "from the two readings"),
    "approx.u": ("φ0 = π, approximate system: u", 0.63, "≈ 0.63", "eq. (31)"),
    "approx.delta": ("φ0 = π, approximate system: δ", -0.10, "≈ −0.10", "eq. (33)"),
    "approx.a": ("φ0 = π, approximate system: a", 3.10, "≈ 3.10", "eq. (35)"),
    "approx.V": ("φ0 = π, approximate system: V = √2 a u", 2.76, "≈ 2.76", "from u, a"),
    "sim_pi.V": ("φ0 = π, simulation of (6): steady V", 3.0, "close to 3", "Fig. 5"),
    "half_pi.u": ("φ0 = π/2, eq. (28): u", 0.5, "0.5", "eq. (28), \"Eq. (3.15)\""),
    "half_pi.a": ("φ0 = π/2, eq. (29): a", 2.2, "≈ 2.2", "eq. (29)"),
    "half_pi.V": ("φ0 = π/2: V = √2 a u", 1.55, "≈ 1.55", "from u, a"),
    "sim_half_pi.V": ("φ0 = π/2, simulation of (6): steady V", 1.7, "about 1.7", "Fig. 6"),
}


# ================================================================================ helpers
def amplitude_printed_29(u: NDArray[np.float64], params: VibroParams, detuning: float) -> NDArray[np.float64]:
    """Eq. (29) *as printed* (garbled, see :mod:`vibrobot_env.averaged` erratum 6), for plots::

        a = 1/Delta * 1/(pi sqrt2 (1-u^2)) * {pi beta/(2 alpha) arcsin u
            - 2 alpha/(pi beta) [(2+u^2)(1-u^2) arcsin u + 2u(1-u^2) sqrt(1-u^2) arcsin^3 u]}
    """
    u = np.asarray(u, dtype=float)
    alpha, beta = params.alpha, params.beta
    p = np.arcsin(u)
    w2 = 1.0 - u * u
    bracket = (2.0 + u * u) * w2 * p + 2.0 * u * w2 * np.sqrt(w2) * p**3
    numer = PI * beta * p / (2.0 * alpha) - 2.0 * alpha / (PI * beta) * bracket
    return numer / (detuning * PI * SQRT2 * w2)


@dataclass(frozen=True)
class _AlphaBeta:
    """Duck-typed parameters for the closed forms (28)-(29), which use only alpha and beta."""

    alpha: float
    beta: float


def averaged_with_rotor_speed(params: VibroParams, phi0: float, detuning_sign: int) -> dict[str, float]:
    """Diagnostic: the steady state of (28)-(29) with the true ``nu^2`` instead of 2.

    First-order averaging replaces ``nu^2`` by 2 in the forcing ``eps beta nu^2 cos`` and in the
    normal force ``1 - alpha nu^2 sin``; evaluating (28)-(29) with ``alpha nu^2/2`` and
    ``beta nu^2/2`` in place of alpha and beta keeps the true rotor speed.  (Not a
    :class:`VibroParams`: the scaled alpha would fail its lift-off check, which is meant for the
    unscaled one.)  Returns ``u``, ``a``, ``velocity``.
    """
    nu = params.rotor_speed(detuning_sign)
    scale = 0.5 * nu * nu
    q = _AlphaBeta(params.alpha * scale, params.beta * scale)
    g2 = math.sin(0.5 * phi0) ** 2
    hi = 1.0 - 1e-12
    u = brentq(lambda x: float(gamma_squared_from_u(x, q)) - g2, 0.0, hi, xtol=1e-14)
    detuning = detuning_sign * params.delta
    a = float(amplitude_from_u(u, q, detuning))  # type: ignore[arg-type]
    if a < 0.0:
        u, a = -u, -a
    return {"u": u, "a": a, "velocity": SQRT2 * a * u, "nu": nu, "nu_squared": nu * nu}


# ============================================================================ exact runs
@dataclass(frozen=True)
class ExactRun:
    """The exact ODE from rest, measured as described in the module docstring.

    Arrays: ``t``, ``X``, ``y`` (half deflection) at the samples; ``period_end`` (t_{k+1}) and
    ``period_mean`` (m_k) per period.  Scalars: see the module docstring; ``steady_start`` /
    ``steady_end`` bound the steady window (``steady_start`` is NaN and ``velocity`` is the mean
    of the last ``window`` periods when the run never became steady).
    """

    phi0: float
    detuning_sign: int
    period: float
    t: NDArray[np.float64]
    X: NDArray[np.float64]
    y: NDArray[np.float64]
    period_end: NDArray[np.float64]
    period_mean: NDArray[np.float64]
    window: int
    rtol: float
    steady: bool
    steady_start: float
    steady_end: float
    steady_periods: int
    velocity: float
    max_rel_deviation: float
    amplitude: float
    amplitude_fundamental: float
    psi: float
    delta: float
    u: float
    chord_velocity: float
    n_switches: int
    settle_time: float
    velocity_ripple: float
    stuck_fraction: tuple[float, float]
    switches_per_period: float

    def summary(self) -> dict[str, Any]:
        """The scalar results, JSON-ready."""
        keys = ("phi0", "detuning_sign", "period", "window", "rtol", "steady", "steady_start",
                "steady_end", "steady_periods", "velocity", "max_rel_deviation", "amplitude",
                "amplitude_fundamental", "psi", "delta", "u", "chord_velocity", "n_switches",
                "settle_time", "velocity_ripple", "switches_per_period")
        out = {k: getattr(self, k) for k in keys}
        out["stuck_fraction"] = list(self.stuck_fraction)
        out["horizon"] = float(self.t[-1])
        return out


def steady_onset(means: NDArray[np.float64], window: int, rtol: float) -> int | None:
    """First period k_s such that every ``window``-long run of period means starting at
    k >= k_s has spread <= rtol |its mean|; None if the last window is not steady."""
    n = means.size
    if n < window:
        return None
    view = np.lib.stride_tricks.sliding_window_view(means, window)
    spread = view.max(axis=1) - view.min(axis=1)
    ok = spread <= rtol * np.abs(view.mean(axis=1))
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1]) + 1


def measure_exact(
    params: VibroParams,
    phi0: float,
    detuning_sign: int = 1,
    n_periods: int = DEFAULT_N_PERIODS,
    samples_per_period: int = DEFAULT_SAMPLES_PER_PERIOD,
    window: int = DEFAULT_WINDOW,
    rtol: float = DEFAULT_RTOL,
) -> ExactRun:
    """Integrate (6)-(8) from rest for ``n_periods`` whole excitation periods and measure the
    steady velocity, amplitude, phase and u (module docstring)."""
    if n_periods < window or window < 2 or samples_per_period < 8:
        raise ValueError(
            f"need n_periods >= window >= 2 and samples_per_period >= 8, got n_periods={n_periods}, "
            f"window={window}, samples_per_period={samples_per_period}"
        )
    nu = params.rotor_speed(detuning_sign)
    period = 2.0 * PI / nu
    spp = int(samples_per_period)
    t = np.arange(n_periods * spp + 1) * (period / spp)
    traj = simulate(params, phi0, detuning_sign, t)
    X = traj.X
    y = 0.5 * (traj.x2 - traj.x1)
    Xp = X[::spp]
    means = np.diff(Xp) / period
    period_end = t[::spp][1:]
    k_s = steady_onset(means, window, rtol)
    steady = k_s is not None
    k0 = k_s if steady else n_periods - window
    t0, t1 = float(k0 * period), float(t[-1])
    velocity = float((X[-1] - Xp[k0]) / (t1 - t0))
    max_dev = float(np.max(np.abs(means[k0:] - velocity)) / abs(velocity))
    # amplitude and phase over the last `window` periods
    i0 = (n_periods - window) * spp
    y_last = y[i0:]
    amplitude = 0.5 * float(y_last.max() - y_last.min())
    theta = nu * t[i0:-1] + 0.5 * phi0
    c = 2.0 * np.mean(y[i0:-1] * np.exp(-1j * theta))
    psi = float(-np.angle(c))
    delta = math.remainder(psi - 0.5 * PI, 2.0 * PI)
    xdot = 0.5 * (traj.v1[i0:] + traj.v2[i0:])
    ripple = 0.5 * float(xdot.max() - xdot.min())
    outside = np.flatnonzero(np.abs(means - velocity) > SETTLE_RTOL * abs(velocity))
    settle = float(period_end[outside[-1]]) if outside.size else 0.0
    # contact statistics of the steady motion: continue exactly for `window` more periods
    more = advance(params, traj.final_state, (nu, nu), window * period)
    return ExactRun(
        phi0=float(phi0), detuning_sign=int(detuning_sign), period=period, t=t, X=X, y=y,
        period_end=period_end, period_mean=means, window=int(window), rtol=float(rtol),
        steady=steady, steady_start=t0 if steady else math.nan, steady_end=t1,
        steady_periods=(n_periods - k0) if steady else 0, velocity=velocity,
        max_rel_deviation=max_dev, amplitude=amplitude, amplitude_fundamental=float(abs(c)),
        psi=psi, delta=delta, u=velocity / (SQRT2 * amplitude),
        chord_velocity=float(X[-1] / t[-1]), n_switches=int(traj.n_switches),
        settle_time=settle, velocity_ripple=ripple,
        stuck_fraction=(float(more.stuck_fraction[0]), float(more.stuck_fraction[1])),
        switches_per_period=more.n_switches / window,
    )


# ========================================================================== reproduction
@dataclass(frozen=True)
class Reproduction:
    """All numbers and curves of the reproduction (see :func:`reproduce`)."""

    params: VibroParams
    rows: list[dict[str, Any]]
    averaged: dict[str, dict[str, float]]
    approximate: dict[str, float]
    nu_corrected: dict[str, dict[str, float]]
    exact: dict[str, ExactRun]
    exact_rounded: dict[str, float]
    transients: dict[str, AveragedTrajectory] = field(repr=False)

    def numbers(self) -> dict[str, Any]:
        """The JSON document written to ``numbers.json``."""
        p = self.params
        nu = p.rotor_speed(+1)
        return {
            "description": "Section 4 of the paper: paper value vs this code's averaged model and "
            "exact ODE (detuning +1). See table.md for the notes and vibrobot_env/reproduce.py for "
            "the definitions.",
            "params": {"eps": p.eps, "alpha": p.alpha, "beta": p.beta, "delta": p.delta,
                       "detuning_sign": 1, "nu": nu, "nu_squared": nu * nu,
                       "eps_beta": p.mass_ratio, "excitation_period": 2 * PI / nu},
            "rows": self.rows,
            "averaged": self.averaged,
            "approximate": self.approximate,
            "averaged_with_true_nu_squared": self.nu_corrected,
            "exact": {k: r.summary() for k, r in self.exact.items()},
            "exact_velocity_rounded_params": self.exact_rounded,
            "printed_29": self.printed_29,
        }

    @property
    def printed_29(self) -> dict[str, float]:
        """a from (29) printed vs derived at the paper's u = 0.63 and 0.5 (erratum 6)."""
        p = self.params
        return {f"{form}_at_u_{u:g}": float(f(u, p, p.delta))
                for u in (0.63, 0.5)
                for form, f in (("printed", amplitude_printed_29), ("derived", amplitude_from_u))}


CASES = (("pi", PI), ("half_pi", 0.5 * PI))
#: The prototype with eps, alpha, beta rounded as printed in section 4.
ROUNDED = VibroParams(eps=0.052, alpha=0.44, beta=4.41, delta=1.0)


def reproduce(
    params: VibroParams | None = None,
    n_periods: int = DEFAULT_N_PERIODS,
    samples_per_period: int = DEFAULT_SAMPLES_PER_PERIOD,
    window: int = DEFAULT_WINDOW,
    rtol: float = DEFAULT_RTOL,
) -> Reproduction:
    """Compute every number of section 4 with the averaged model and the exact ODE."""
    p = VibroParams.prototype() if params is None else params
    sign = +1
    averaged: dict[str, dict[str, float]] = {}
    exact: dict[str, ExactRun] = {}
    transients: dict[str, AveragedTrajectory] = {}
    nu_corr: dict[str, dict[str, float]] = {}
    rounded: dict[str, float] = {}
    for key, phi0 in CASES:
        s = steady_state(p, phi0, sign)
        averaged[key] = {"phi0": phi0, "u": s.u, "a": s.a, "velocity": s.velocity, "psi": s.psi,
                         "delta": math.remainder(s.psi - 0.5 * PI, 2 * PI)}
        run = measure_exact(p, phi0, sign, n_periods, samples_per_period, window, rtol)
        exact[key] = run
        t_avg = np.linspace(0.0, float(run.t[-1]), 2001)
        transients[key] = integrate_averaged(p, phi0, sign, t_avg)
        nu_corr[key] = averaged_with_rotor_speed(p, phi0, sign)
        # the same measurement with the parameters rounded as printed in section 4
        rounded[key] = measure_exact(ROUNDED, phi0, sign, n_periods, 16, window, rtol).velocity
    ap = approximate_steady_state(p, sign)
    approximate = {"u": ap.u, "delta": ap.psi_offset, "a": ap.a, "velocity": ap.velocity,
                   "psi": ap.psi}
    ep, eh = exact["pi"], exact["half_pi"]
    av, ah = averaged["pi"], averaged["half_pi"]
    values: dict[str, tuple[float | None, float | None]] = {
        "eq36.eps": (p.eps, p.eps),
        "eq36.alpha": (p.alpha, p.alpha),
        "eq36.beta": (p.beta, p.beta),
        "pi.u": (av["u"], ep.u),
        "pi.a": (av["a"], ep.amplitude),
        "pi.V": (av["velocity"], ep.velocity),
        "approx.u": (ap.u, ep.u),
        "approx.delta": (ap.psi_offset, ep.delta),
        "approx.a": (ap.a, ep.amplitude),
        "approx.V": (ap.velocity, ep.velocity),
        "sim_pi.V": (None, ep.velocity),
        "half_pi.u": (ah["u"], eh.u),
        "half_pi.a": (ah["a"], eh.amplitude),
        "half_pi.V": (ah["velocity"], eh.velocity),
        "sim_half_pi.V": (None, eh.velocity),
    }
    rows = [
        {"key": key, "quantity": label, "paper": paper, "paper_printed": printed,
         "paper_source": source, "averaged": values[key][0], "exact": values[key][1]}
        for key, (label, paper, printed, source) in PAPER.items()
    ]
    return Reproduction(p, rows, averaged, approximate, nu_corr, exact, rounded, transients)


# ================================================================================ table
def _fmt(key: str, value: float | None) -> str:
    if value is None:
        return "—"
    digits = 4 if key.startswith("eq36.eps") else 3
    return f"{value:.{digits}f}"


def table_markdown(rep: Reproduction) -> str:
    """The Markdown table with the notes below it (the content of ``table.md``)."""
    p = rep.params
    ep, eh = rep.exact["pi"], rep.exact["half_pi"]
    av = rep.averaged["pi"]
    nu = p.rotor_speed(+1)
    nc = rep.nu_corrected
    lines = [
        "# Section 4 of the paper, reproduced",
        "",
        "Prototype of eq. (36), detuning Δ = +1 (rotor speed ν = √2 + εΔ). Dimensionless units of "
        "eq. (5) (length l, time √((M+m)/c)).",
        "",
        "| quantity | paper | averaged model (this code) | exact ODE (this code) |",
        "|---|---|---|---|",
    ]
    for row in rep.rows:
        lines.append(
            f"| {row['quantity']} | {row['paper_printed']} "
            f"({row['paper_source']}) | {_fmt(row['key'], row['averaged'])} | "
            f"{_fmt(row['key'], row['exact'])} |"
        )

    def window(run: ExactRun) -> str:
        if not run.steady:
            return (f"**not steady** within t ≤ {run.steady_end:.0f} (mean of the last {run.window} "
                    "periods shown)")
        return (f"steady from t = {run.steady_start:.1f} (period {round(run.steady_start / run.period)}) "
                f"to {run.steady_end:.1f}, {run.steady_periods} periods; period means within "
                f"{run.max_rel_deviation:.1e} (relative) of V")

    pr = rep.printed_29
    rd = rep.exact_rounded
    rd_change = max(abs(rd["pi"] / ep.velocity - 1.0), abs(rd["half_pi"] / eh.velocity - 1.0))
    stuck = max(max(ep.stuck_fraction), max(eh.stuck_fraction))
    lines += [
        "",
        "## Notes",
        "",
        "**Averaged column.** The steady state of (25)-(27), i.e. u from (28) and a from (29) in "
        "the *derived* form (`vibrobot_env.averaged`, erratum 6 in its docstring). The printed (29) "
        f"is garbled: at the paper's u = 0.63 / 0.5 it gives a = {pr['printed_at_u_0.63']:.2f} / "
        f"{pr['printed_at_u_0.5']:.2f}, the derived form {pr['derived_at_u_0.63']:.2f} / "
        f"{pr['derived_at_u_0.5']:.2f}, the paper 3.1 / 2.2 (Fig. 4 shows both forms). The "
        "approximate-system rows are (31), (33), (35) (`approximate_steady_state`). \"Eq. (3.15)\" "
        "in the paper is (28) (per-section numbering).",
        "",
        "**u ≈ 0.65 at φ0 = π is a plot-reading error of the paper.** With γ = 1, (25) requires "
        f"arcsin u ≤ 2α√(1−u²), i.e. u ≤ {rep.approximate['u']:.4f} (the root of (31)); the root "
        f"of (28) is u = {av['u']:.4f}. The paper's V ≈ 2.84 inherits the error; the consistent "
        f"value is {av['velocity']:.3f}, in line with its own approximate system (2.76). The "
        "paper's approximate V = 2.76 is √2 · 0.63 · 3.10 from the *rounded* u and a "
        f"(unrounded: {rep.approximate['velocity']:.4f}).",
        "",
        "**Exact column.** Eqs. (6)-(8) with the full Coulomb law (stick-slip allowed, no "
        "smoothing), from rest (x = ẋ = 0, φ1(0) = 0, φ2(0) = φ0), Δ = +1, "
        f"{len(ep.period_mean)} excitation periods 2π/ν = {ep.period:.4f} (t ≤ {ep.steady_end:.0f}). "
        "V = mean velocity of X = (x1+x2)/2 over the steady window. *Steady*: every window of "
        f"{ep.window} consecutive period means has spread ≤ {ep.rtol:g} × |mean| from the window "
        "start to the end of the run. a = half the peak-to-peak of the half spring deflection "
        f"(x2−x1)/2 over the last {ep.window} periods; u = V/(√2 a); δ = ψ − π/2 with ψ the phase "
        "of the first harmonic of (x2−x1)/2 relative to the mean rotor phase (eqs. 12, 18, 30). "
        "The approximate-system rows repeat the exact φ0 = π values (same physical quantities).",
        f"- φ0 = π: {window(ep)}; within 1 % of V from t = {ep.settle_time:.0f}.",
        f"- φ0 = π/2: {window(eh)}; within 1 % of V from t = {eh.settle_time:.0f}.",
        f"- Steady motion: {ep.switches_per_period:g} / {eh.switches_per_period:g} contact switches "
        f"per period, largest stuck fraction of a body {stuck:.2g}. "
        f"First-harmonic amplitude of (x2−x1)/2: {ep.amplitude_fundamental:.3f} / "
        f"{eh.amplitude_fundamental:.3f} (≈ the half peak-to-peak: the deflection is nearly "
        f"harmonic). Ripple of X' (half peak-to-peak): {ep.velocity_ripple:.3f} / "
        f"{eh.velocity_ripple:.3f} (the rotor forces on X cancel at φ0 = π).",
        "",
        "**Why the exact ODE differs from the averaged model** (`vibrobot_env.averaged`, "
        "\"Limits of the theory\"):",
        "- First-order averaging sets ν² = 2, but the rotors turn at ν = √2 + εΔ, "
        f"ν² = 2 + 2√2εΔ + ε²Δ² = {nu * nu:.4f}: {100 * (nu * nu / 2 - 1):+.1f} % rotor forcing "
        f"εβν² and normal-force modulation αν² for Δ = +1 "
        f"({100 * (p.rotor_speed(-1) ** 2 / 2 - 1):+.1f} % for Δ = −1). "
        f"Re-evaluating (28)-(29) with αν²/2, βν²/2 (a diagnostic) gives u, a, V = "
        f"{nc['pi']['u']:.3f}, {nc['pi']['a']:.3f}, {nc['pi']['velocity']:.3f} (φ0 = π) and "
        f"{nc['half_pi']['u']:.3f}, {nc['half_pi']['a']:.3f}, {nc['half_pi']['velocity']:.3f} "
        "(φ0 = π/2), most of the gap to the exact values. This is also why the exact motion is "
        "not symmetric under Δ → −Δ although (28)-(29) are.",
        f"- εβ = m/(M+m) = {p.mass_ratio:.3f} is assumed O(ε) (= {p.eps:.3f}) by the first-order "
        f"theory but is {p.mass_ratio / p.eps:.1f} ε: neglected higher-order terms of size "
        f"(εβ)² ≈ {p.mass_ratio**2:.2f} are not small, and the non-resonant rotor-frequency "
        "response (the ripple above) is ignored.",
        "- Sticking, which the averaged model ignores, does not occur in the steady exact motion "
        "here (see above), so it is not the cause." if stuck == 0.0 else
        f"- Sticking, which the averaged model ignores: the steady exact motion is stuck a "
        f"fraction {stuck:.2g} of the time.",
        "",
        "**The paper's simulated values (\"close to 3\", \"about 1.7\").** The steady exact slopes "
        f"are {ep.velocity:.3f} ({100 * (ep.velocity / 3.0 - 1):+.0f} %) and {eh.velocity:.3f} "
        f"({100 * (eh.velocity / 1.7 - 1):+.0f} %); the latter is outside what rounds to 1.7. The "
        "paper does not say over which time it read the slope of X(t) in Figs. 5-6. The chord "
        f"X(t_end)/t_end from rest, which includes the start-up, is {ep.chord_velocity:.3f} / "
        f"{eh.chord_velocity:.3f} at t_end = {ep.steady_end:.0f}: one possible reading, not a "
        "claim. Rounding the parameters to the printed 0.052 / 0.44 / 4.41 changes the exact "
        f"steady V by at most {100 * rd_change:.1f} % ({rd['pi']:.3f} / {rd['half_pi']:.3f}).",
        "",
        "**Eq. (36).** ε, α, β follow from (5) with ω = 25 1/s read as the frequency scale "
        "√(c/(M+m)) (c = (M+m)ω², see `vibrobot_env.params`); the code uses the unrounded values "
        "in both columns.",
    ]
    return "\n".join(lines) + "\n"


# ============================================================================== figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _pi_ticks(ax: Any) -> None:
    ticks = [0, PI / 4, PI / 2, 3 * PI / 4, PI]
    ax.set_yticks(ticks)
    ax.set_yticklabels(["0", "π/4", "π/2", "3π/4", "π"])


def _fig3(rep: Reproduction, path: Path) -> None:
    plt = _plt()
    p = rep.params
    av, ah = rep.averaged["pi"], rep.averaged["half_pi"]
    u_max = av["u"]
    u = u_max * np.sin(np.linspace(0.0, 0.5 * PI, 800))
    g2 = np.minimum(gamma_squared_from_u(u, p), 1.0)
    phi0 = 2.0 * np.arcsin(np.sqrt(g2))
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.plot(u, phi0, color="C0", lw=2, label="eq. (28), γ = sin(φ0/2) (this code)")
    ax.plot([av["u"], ah["u"]], [PI, 0.5 * PI], "o", color="C0", ms=7,
            label=f"this code: u = {av['u']:.3f} (π), {ah['u']:.3f} (π/2)")
    ax.plot([0.65, 0.5], [PI, 0.5 * PI], "x", color="C3", ms=9, mew=2,
            label="paper: u ≈ 0.65 (π), 0.5 (π/2)")
    ax.axvline(rep.approximate["u"], color="0.5", ls=":", lw=1)
    ax.annotate(f"root of (31)\nu = {rep.approximate['u']:.3f}\n(max u for φ0 ≤ π)",
                (rep.approximate["u"], 0.9), xytext=(0.40, 0.55), fontsize=8,
                arrowprops={"arrowstyle": "->", "color": "0.5"})
    ax.annotate(f"threshold φ0 = {phi0[0]:.2f}\n(no motion below)", (0.0, phi0[0]),
                xytext=(0.05, 1.2), fontsize=8, arrowprops={"arrowstyle": "->", "color": "0.5"})
    _pi_ticks(ax)
    ax.set_xlim(0.0, 0.7)
    ax.set_ylim(0.0, PI * 1.05)
    ax.set_xlabel("u = V / (√2 a)")
    ax.set_ylabel("phase shift φ0")
    ax.set_title("Fig. 3: phase shift φ0 as a function of u (prototype)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fig4(rep: Reproduction, path: Path) -> None:
    plt = _plt()
    p = rep.params
    av, ah = rep.averaged["pi"], rep.averaged["half_pi"]
    u = np.linspace(0.0, 0.75, 600)
    a = amplitude_from_u(u, p, p.delta)
    a_pr = amplitude_printed_29(u, p, p.delta)
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    ax.axvspan(av["u"], 0.75, color="0.9", label="u > u(φ0 = π): no steady state")
    ax.plot(u, a, color="C0", lw=2, label="eq. (29), derived form (used)")
    ax.plot(u, a_pr, color="C1", lw=1.5, ls="--", label="eq. (29) as printed (erratum)")
    ax.plot([av["u"], ah["u"]], [av["a"], ah["a"]], "o", color="C0", ms=7,
            label=f"this code: a = {av['a']:.2f} (π), {ah['a']:.2f} (π/2)")
    ax.plot([0.65, 0.5], [3.1, 2.2], "x", color="C3", ms=9, mew=2,
            label="paper: a ≈ 3.1 (u ≈ 0.65), 2.2 (u = 0.5)")
    ax.plot([rep.approximate["u"]], [rep.approximate["a"]], "s", mfc="none", color="C2", ms=8,
            label=f"approximate system (35): a = {rep.approximate['a']:.2f}")
    ax.set_xlim(0.0, 0.75)
    ax.set_ylim(0.0, 5.0)
    ax.set_xlabel("u = V / (√2 a)")
    ax.set_ylabel("amplitude a")
    ax.set_title("Fig. 4: amplitude a as a function of u (Δ = 1)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fig_sim(rep: Reproduction, key: str, label: str, paper_v: float, fig_no: int, path: Path) -> None:
    plt = _plt()
    run = rep.exact[key]
    tr = rep.transients[key]
    v_avg = rep.averaged[key]["velocity"]
    X_avg = np.concatenate([[0.0], np.cumsum(0.5 * (tr.velocity[1:] + tr.velocity[:-1]) * np.diff(tr.t))])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7.2, 6.6), sharex=True,
                                   gridspec_kw={"height_ratios": [1, 1.2]})
    for ax in (ax1, ax2):
        if run.steady:
            ax.axvspan(run.steady_start, run.steady_end, color="C2", alpha=0.10)
            ax.axvline(run.steady_start, color="C2", lw=1, ls="--")
        ax.axvline(run.settle_time, color="0.4", lw=0.8, ls=":")
    ax1.plot(run.t, run.X, color="C0", lw=1, label="exact ODE (6)-(8), X = (x1+x2)/2")
    ax1.plot(tr.t, X_avg, color="C1", lw=1.3, ls="--", label="averaged model, ∫V dt (from rest)")
    ax1.set_ylabel("X (units of l)")
    ax1.legend(loc="upper left", fontsize=8)
    ax1.grid(alpha=0.3)
    ax1.set_title(f"Fig. {fig_no}: motion from rest, φ0 = {label}, Δ = +1 (prototype)")
    tm = run.period_end - 0.5 * run.period
    ax2.plot(tm, run.period_mean, ".", color="C0", ms=2.5,
             label="exact ODE: mean velocity over each period 2π/ν")
    ax2.plot(tr.t, tr.velocity, color="C1", lw=1.3, ls="--", label="averaged model: V(t) from rest")
    ax2.axhline(v_avg, color="C1", lw=1, label=f"averaged model: steady V = {v_avg:.3f}")
    ax2.axhline(paper_v, color="C3", lw=1, ls=":", label=f"paper, simulation: V ≈ {paper_v:g}")
    if run.steady:
        ax2.hlines(run.velocity, run.steady_start, run.steady_end, color="C2", lw=2.5,
                   label=f"exact ODE: steady V = {run.velocity:.3f}")
    ax2.set_xlabel("t (dimensionless, units of √((M+m)/c))")
    ax2.set_ylabel("velocity (l per time unit)")
    top = max(run.period_mean.max(), v_avg, paper_v)
    ax2.set_ylim(min(0.0, run.period_mean.min()) - 0.05, 1.15 * top)
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower right", fontsize=8)
    ax2.annotate(f"within 1 %\nfrom t = {run.settle_time:.0f}", (run.settle_time, 0.62 * run.velocity),
                 xytext=(-6, 0), textcoords="offset points", ha="right", fontsize=8, color="0.3")
    if run.steady:
        ax2.annotate(f"steady from t = {run.steady_start:.0f}:\n{run.window} consecutive period\n"
                     f"means agree within {run.rtol:g}\n(relative), up to the end",
                     (run.steady_start, 0.62 * run.velocity), xytext=(6, 0), textcoords="offset points",
                     fontsize=8, color="C2")
    else:
        ax2.text(0.5, 0.5, "NOT STEADY within the run", transform=ax2.transAxes, color="C3",
                 ha="center")
    ax2.set_xlim(0.0, run.t[-1])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


FIGURES = ("fig3_phi0_of_u.png", "fig4_a_of_u.png", "fig5_sim_phi0_pi.png", "fig6_sim_phi0_half_pi.png")


def write_figures(rep: Reproduction, out: Path) -> list[Path]:
    """Write Figs. 3-6 as PNG into ``out``; returns the paths (matplotlib imported here)."""
    paths = [out / name for name in FIGURES]
    _fig3(rep, paths[0])
    _fig4(rep, paths[1])
    _fig_sim(rep, "pi", "π", PAPER["sim_pi.V"][1], 5, paths[2])
    _fig_sim(rep, "half_pi", "π/2", PAPER["sim_half_pi.V"][1], 6, paths[3])
    return paths


def write_outputs(rep: Reproduction, out: Path, figures: bool = True) -> dict[str, Path]:
    """Write ``table.md``, ``numbers.json`` and (if ``figures``) the PNGs into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    table = out / "table.md"
    table.write_text(table_markdown(rep), encoding="utf-8")
    numbers = out / "numbers.json"
    numbers.write_text(json.dumps(rep.numbers(), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    paths = {"table": table, "numbers": numbers}
    if figures:
        for path in write_figures(rep, out):
            paths[path.stem] = path
    return paths
