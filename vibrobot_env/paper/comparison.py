"""The exact ODE against the averaged theory: where and why the first-order theory is off.

* :func:`compare_with_averaged` -- the exact steady-state map
  (:mod:`vibrobot_env.exact_map`) against the steady state of the averaged equations
  (25)-(29) (:func:`vibrobot_env.averaged.steady_state`), velocity and amplitude, both
  detuning signs;
* :func:`averaged_with_rotor_speed` -- a diagnostic: (28)-(29) evaluated with the true
  ``nu^2`` instead of the 2 of first-order averaging, which explains most of the gap.

The tables and the plot of these comparisons are in :mod:`vibrobot_env.paper.report` and
:mod:`vibrobot_env.paper.figures`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import brentq

from vibrobot_env.averaged import amplitude_from_u, gamma_squared_from_u, steady_state
from vibrobot_env.exact_map import SIGNS, VelocityMap, exact_velocity_map
from vibrobot_env.params import SQRT2, VibroParams

__all__ = ["averaged_steady_or_nan", "averaged_with_rotor_speed", "compare_with_averaged"]


def averaged_steady_or_nan(params: VibroParams, phi0: float, sign: int) -> tuple[float, float]:
    """``(velocity, a)`` of the averaged steady state (:func:`vibrobot_env.averaged.steady_state`,
    eqs. 28-29), or ``(nan, nan)`` where it has none."""
    try:
        st = steady_state(params, float(phi0), sign)
    except ValueError:
        return math.nan, math.nan
    return float(st.velocity), float(st.a)


def compare_with_averaged(
    vmap: VelocityMap | None = None,
    phi0s: ArrayLike = (math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi),
) -> list[dict[str, float]]:
    """Exact vs averaged steady velocity and amplitude at some phase shifts, both signs.

    Rows: ``phi0, sign, v_exact, v_averaged, v_error = v_averaged - v_exact, v_rel_error =
    v_error / v_exact`` (positive: the averaged model predicts a larger speed in the same
    direction; below -100 %: the opposite direction), ``a_exact, a_averaged, a_rel_error``;
    NaN where the averaged model has no steady state
    (:func:`vibrobot_env.averaged.steady_state` raises).
    """
    vmap = exact_velocity_map() if vmap is None else vmap
    rows = []
    for s in SIGNS:
        for f in np.atleast_1d(np.asarray(phi0s, dtype=np.float64)):
            ve, ae = vmap.velocity(f, s), vmap.amplitude(f, s)
            va, aa = averaged_steady_or_nan(vmap.params, f, s)
            rows.append(
                {
                    "phi0": float(f),
                    "sign": s,
                    "v_exact": ve,
                    "v_averaged": va,
                    "v_error": va - ve,
                    "v_rel_error": (va - ve) / ve if ve else math.nan,
                    "a_exact": ae,
                    "a_averaged": aa,
                    "a_rel_error": (aa - ae) / ae if ae else math.nan,
                }
            )
    return rows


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
