"""The rotor settings that a model prescribes for a target steady velocity.

:class:`Controls` is the result type of both inverse models: the averaged theory's
:func:`vibrobot_env.averaged.controls_for_velocity` (eqs. 28-29) and the exact steady-state
map's :meth:`vibrobot_env.exact_map.VelocityMap.controls_for`.  It imports nothing from the
package, so both take it from here and the exact map does not depend on the averaged theory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Controls"]


@dataclass(frozen=True)
class Controls:
    """Rotor settings for a target steady velocity ``v_target``, as prescribed by a model.

    Python scalars for a scalar target, arrays of the target's shape otherwise.

    Attributes
    ----------
    phi0: phase shift(s) ``phi2 - phi1`` between the rotors [rad], in [0, pi].
    detuning_sign: sign(s) of the detuning Delta, in {-1, +1}: both rotors turn at
        ``sqrt(2) + detuning_sign * eps * delta`` (:meth:`VibroParams.rotor_speed`).
    saturated: True where ``v_target`` is at or beyond the limit of what the model reaches;
        the settings are then those of the nearest velocity it does reach.  Averaged theory:
        ``|v_target| >= max_velocity``, phi0 = pi, steady velocity ``+-max_velocity``.  Exact
        map: ``v_target`` outside the velocity range of its branches, the settings of the
        nearest node (``v_max`` above, ``v_min`` below).
    """

    phi0: NDArray[np.float64] | float
    detuning_sign: NDArray[np.int64] | int
    saturated: NDArray[np.bool_] | bool
