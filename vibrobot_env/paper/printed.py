"""What the paper prints in section 4: its numbers, its cases and the printed form of eq. (29).

* :data:`PAPER` -- every number printed in section 4 (read off Figs. 3-6 or computed from its
  formulas, as stated there), with its label and source;
* :data:`CASES` -- the two phase shifts of section 4 (phi0 = pi and pi/2, detuning +1);
* :data:`ROUNDED` -- the prototype with eps, alpha, beta rounded as printed in eq. (36);
* :func:`amplitude_printed_29` -- eq. (29) *as printed*, which is garbled (erratum 6 of
  :mod:`vibrobot_env.averaged`; the code uses the derived form
  :func:`vibrobot_env.averaged.amplitude_from_u`), kept only to show the difference.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from vibrobot_env.params import SQRT2, VibroParams

__all__ = ["CASES", "PAPER", "ROUNDED", "amplitude_printed_29"]

PI = math.pi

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
    "half_pi.u": ("φ0 = π/2, eq. (28): u", 0.5, "0.5", 'eq. (28), "Eq. (3.15)"'),
    "half_pi.a": ("φ0 = π/2, eq. (29): a", 2.2, "≈ 2.2", "eq. (29)"),
    "half_pi.V": ("φ0 = π/2: V = √2 a u", 1.55, "≈ 1.55", "from u, a"),
    "sim_half_pi.V": ("φ0 = π/2, simulation of (6): steady V", 1.7, "about 1.7", "Fig. 6"),
}


#: The phase shifts of section 4: key (as in ``numbers.json``) -> phi0.
CASES = (("pi", PI), ("half_pi", 0.5 * PI))
#: The prototype with eps, alpha, beta rounded as printed in section 4.
ROUNDED = VibroParams(eps=0.052, alpha=0.44, beta=4.41, delta=1.0)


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
