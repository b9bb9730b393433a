"""The paper's section 4 recomputed: every printed number from the averaged model and the exact ODE.

:func:`reproduce` puts three sources side by side for every number of :data:`PAPER`:

* **paper** -- the value printed in section 4 (:mod:`vibrobot_env.paper.printed`);
* **averaged model** -- this package's averaged theory (:mod:`vibrobot_env.averaged`): the
  steady state of (25)-(27) / (28)-(29) in the derived form, and the approximate system
  (31), (33), (35);
* **exact ODE** -- eqs. (6)-(8) from rest, detuning Delta = +1 as in the paper's simulations,
  measured by :func:`~vibrobot_env.paper.exact_runs.measure_exact`.

Beside it, :attr:`Reproduction.velocity_models` puts the paper's model, the corrected averaged
model and the exact map side by side over phi0, both detuning signs
(:mod:`vibrobot_env.paper.velocity_models`).

Everything is computed (nothing is read back from a cache), in a few seconds.  The result,
:class:`Reproduction`, is written out by :mod:`vibrobot_env.paper.report` and
:mod:`vibrobot_env.paper.figures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vibrobot_env.averaged import (
    AveragedTrajectory,
    amplitude_from_u,
    approximate_steady_state,
    integrate_averaged,
    steady_state,
)
from vibrobot_env.paper.comparison import averaged_with_rotor_speed
from vibrobot_env.paper.exact_runs import (
    DEFAULT_N_PERIODS,
    DEFAULT_RTOL,
    DEFAULT_SAMPLES_PER_PERIOD,
    DEFAULT_WINDOW,
    ExactRun,
    measure_exact,
)
from vibrobot_env.paper.printed import CASES, PAPER, ROUNDED, amplitude_printed_29
from vibrobot_env.paper.velocity_models import VelocityModels, compare_velocity_models
from vibrobot_env.params import VibroParams

__all__ = ["Reproduction", "reproduce"]

PI = math.pi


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
    velocity_models: VelocityModels = field(repr=False)

    def numbers(self) -> dict[str, Any]:
        """The JSON document written to ``numbers.json``."""
        p = self.params
        nu = p.rotor_speed(+1)
        return {
            "description": "Section 4 of the paper: paper value vs this code's averaged model and "
            "exact ODE (detuning +1). See table.md for the notes and vibrobot_env/paper/exact_runs.py "
            "for the definitions.",
            "params": {
                "eps": p.eps,
                "alpha": p.alpha,
                "beta": p.beta,
                "delta": p.delta,
                "detuning_sign": 1,
                "nu": nu,
                "nu_squared": nu * nu,
                "eps_beta": p.mass_ratio,
                "excitation_period": 2 * PI / nu,
            },
            "rows": self.rows,
            "averaged": self.averaged,
            "approximate": self.approximate,
            "averaged_with_true_nu_squared": self.nu_corrected,
            "exact": {k: r.summary() for k, r in self.exact.items()},
            "exact_velocity_rounded_params": self.exact_rounded,
            "printed_29": self.printed_29,
            "velocity_models": self.velocity_models.summary(),
        }

    @property
    def printed_29(self) -> dict[str, float]:
        """a from (29) printed vs derived at the paper's u = 0.63 and 0.5 (erratum 6)."""
        p = self.params
        return {
            f"{form}_at_u_{u:g}": float(f(u, p, p.delta))
            for u in (0.63, 0.5)
            for form, f in (("printed", amplitude_printed_29), ("derived", amplitude_from_u))
        }


def reproduce(
    params: VibroParams | None = None,
    n_periods: int = DEFAULT_N_PERIODS,
    samples_per_period: int = DEFAULT_SAMPLES_PER_PERIOD,
    window: int = DEFAULT_WINDOW,
    rtol: float = DEFAULT_RTOL,
) -> Reproduction:
    """Compute every number of section 4 with the averaged model and the exact ODE, and the
    three velocity models side by side (:func:`compare_velocity_models`)."""
    p = VibroParams.prototype() if params is None else params
    sign = +1
    averaged: dict[str, dict[str, float]] = {}
    exact: dict[str, ExactRun] = {}
    transients: dict[str, AveragedTrajectory] = {}
    nu_corr: dict[str, dict[str, float]] = {}
    rounded: dict[str, float] = {}
    for key, phi0 in CASES:
        s = steady_state(p, phi0, sign)
        averaged[key] = {
            "phi0": phi0,
            "u": s.u,
            "a": s.a,
            "velocity": s.velocity,
            "psi": s.psi,
            "delta": math.remainder(s.psi - 0.5 * PI, 2 * PI),
        }
        run = measure_exact(p, phi0, sign, n_periods, samples_per_period, window, rtol)
        exact[key] = run
        t_avg = np.linspace(0.0, float(run.t[-1]), 2001)
        transients[key] = integrate_averaged(p, phi0, sign, t_avg)
        nu_corr[key] = averaged_with_rotor_speed(p, phi0, sign)
        # the same measurement with the parameters rounded as printed in section 4
        rounded[key] = measure_exact(ROUNDED, phi0, sign, n_periods, 16, window, rtol).velocity
    ap = approximate_steady_state(p, sign)
    approximate = {"u": ap.u, "delta": ap.psi_offset, "a": ap.a, "velocity": ap.velocity, "psi": ap.psi}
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
        {
            "key": key,
            "quantity": label,
            "paper": paper,
            "paper_printed": printed,
            "paper_source": source,
            "averaged": values[key][0],
            "exact": values[key][1],
        }
        for key, (label, paper, printed, source) in PAPER.items()
    ]
    models = compare_velocity_models(p)
    return Reproduction(p, rows, averaged, approximate, nu_corr, exact, rounded, transients, models)
