"""The paper's simulations (Figs. 5-6): the exact ODE from rest, and when its motion is steady.

The exact stick-slip equations (6)-(8) are integrated from rest
(:func:`vibrobot_env.dynamics.simulate`, the paper's zero initial conditions).  The rotors turn
at ``nu = sqrt(2) + eps Delta``; one excitation period is ``T = 2 pi / nu``.  A run lasts
``n_periods`` whole periods, sampled ``samples_per_period`` times per period (the core is a
closed-form solution: sampling does not change the trajectory).  :func:`measure_exact` reports:

* **Period means** ``m_k = (X(t_{k+1}) - X(t_k)) / T`` of the midpoint ``X = (x1 + x2)/2``
  (a whole period removes the rotor-frequency ripple of ``X'``).
* **Steady** (:func:`steady_onset`): a window of ``window`` consecutive period means is steady
  if its spread ``max m - min m`` is at most ``rtol`` times the absolute value of its mean; the
  motion is steady from period ``k_s`` on if every window starting at ``k >= k_s`` is.  (Stricter
  than comparing consecutive means, which can pass at a turning point of the slow oscillatory
  approach: the averaged model's eigenvalues at the prototype are ``-0.0075 +- 0.051 i``.)  The
  **steady window** is ``[k_s T, n_periods T]``; **velocity** is the mean over it;
  ``max_rel_deviation`` the largest relative deviation of a period mean in it.
* **Amplitude** (counterpart of ``a``, eq. 12: ``x2 - x1 = 2 a cos phi``) over the last
  ``window`` periods of ``y = (x2 - x1)/2``: ``amplitude`` = half its peak-to-peak,
  ``amplitude_fundamental`` = ``|c|``, ``c = mean(2 y exp(-i theta))``, ``theta = nu t + phi0/2``
  the mean rotor phase.  The steady phase is ``psi = -arg c`` (variables 12, 18) and the offset
  of (30) ``delta = psi - pi/2``; ``u = V / (sqrt(2) amplitude)`` (eq. 24).
* Diagnostics: ``settle_time`` (end of the last period whose mean is outside
  :data:`SETTLE_RTOL` = 1 % of V), ``velocity_ripple`` (half the peak-to-peak of ``X'`` over the
  last ``window`` periods), ``stuck_fraction`` and ``switches_per_period`` over ``window``
  further periods, ``chord_velocity = X(end) / end`` (including the start-up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vibrobot_env.dynamics import advance, simulate
from vibrobot_env.params import SQRT2, VibroParams

__all__ = [
    "DEFAULT_N_PERIODS",
    "DEFAULT_RTOL",
    "DEFAULT_SAMPLES_PER_PERIOD",
    "DEFAULT_WINDOW",
    "SETTLE_RTOL",
    "ExactRun",
    "measure_exact",
    "steady_onset",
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
        keys = (
            "phi0",
            "detuning_sign",
            "period",
            "window",
            "rtol",
            "steady",
            "steady_start",
            "steady_end",
            "steady_periods",
            "velocity",
            "max_rel_deviation",
            "amplitude",
            "amplitude_fundamental",
            "psi",
            "delta",
            "u",
            "chord_velocity",
            "n_switches",
            "settle_time",
            "velocity_ripple",
            "switches_per_period",
        )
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
        phi0=float(phi0),
        detuning_sign=int(detuning_sign),
        period=period,
        t=t,
        X=X,
        y=y,
        period_end=period_end,
        period_mean=means,
        window=int(window),
        rtol=float(rtol),
        steady=steady,
        steady_start=t0 if steady else math.nan,
        steady_end=t1,
        steady_periods=(n_periods - k0) if steady else 0,
        velocity=velocity,
        max_rel_deviation=max_dev,
        amplitude=amplitude,
        amplitude_fundamental=float(abs(c)),
        psi=psi,
        delta=delta,
        u=velocity / (SQRT2 * amplitude),
        chord_velocity=float(X[-1] / t[-1]),
        n_switches=int(traj.n_switches),
        settle_time=settle,
        velocity_ripple=ripple,
        stuck_fraction=(float(more.stuck_fraction[0]), float(more.stuck_fraction[1])),
        switches_per_period=more.n_switches / window,
    )
