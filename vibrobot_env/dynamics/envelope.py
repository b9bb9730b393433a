"""The spring envelope: limits of the deflection ``x2 - x1`` located as events of the core.

In the paper's coordinates (eq. 5 and the text before (1)) the positions are displacements in
units of the rotor arm ``l``, shifted by the undeformed spring length, so ``d = x2 - x1`` is
the spring's deflection.  The model (6)-(8) has no contact between the bodies: when the
compression reaches the rest length (``d = -rest_length``, particle model: the bodies are
points) they collide, and past ``d = +max_stretch`` the spring leaves its linear range.  Both
are outside the model, so the exact core stops there: between switches ``d`` has a closed form,
and its crossing is located with the same safeguarded root finder (rigorous bound on ``d''``,
Newton finish) and precision as a stick/slip switch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from vibrobot_env.dynamics.state_layout import (
    ENVELOPE_COLLISION,
    ENVELOPE_NONE,
    ENVELOPE_OVER_STRETCH,
)

__all__ = ["ENVELOPE_EVENTS", "SpringEnvelope", "deflection_limits", "envelope_event_name"]

#: Names of the envelope events by code (``out[OUT_ENVELOPE_EVENT]``).
ENVELOPE_EVENTS = {
    ENVELOPE_NONE: None,
    ENVELOPE_COLLISION: "collision",
    ENVELOPE_OVER_STRETCH: "over_stretch",
}


@dataclass(frozen=True)
class SpringEnvelope:
    """Limits of the spring deflection ``d = x2 - x1`` (dimensionless, units of the rotor arm l).

    Attributes
    ----------
    rest_length: length of the undeformed spring; the bodies collide when ``d`` reaches
        ``-rest_length`` (particle model).
    max_stretch: end of the spring's linear range; over-stretch when ``d`` reaches
        ``+max_stretch``.

    Both must be finite and > 0.  Use ``envelope=None`` for no envelope.
    """

    rest_length: float
    max_stretch: float

    def __post_init__(self) -> None:
        for name in ("rest_length", "max_stretch"):
            value = getattr(self, name)
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a real number, got {value!r}") from None
            if not math.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
            object.__setattr__(self, name, value)

    @classmethod
    def from_physical(cls, rest_length: float, max_stretch: float, l: float) -> SpringEnvelope:
        """From lengths in metres: ``rest_length`` and ``max_stretch`` divided by the rotor
        arm ``l`` [m], the length unit of eq. (5) (as in :meth:`VibroParams.from_physical`)."""
        try:
            arm = float(l)
        except (TypeError, ValueError):
            raise ValueError(f"l must be a real number [m], got {l!r}") from None
        if not math.isfinite(arm) or arm <= 0.0:
            raise ValueError(f"l must be finite and > 0 [m], got {l!r}")
        return cls(float(rest_length) / arm, float(max_stretch) / arm)

    @property
    def d_min(self) -> float:
        """Lower limit of ``x2 - x1``: ``-rest_length`` (collision)."""
        return -self.rest_length

    @property
    def d_max(self) -> float:
        """Upper limit of ``x2 - x1``: ``max_stretch`` (over-stretch)."""
        return self.max_stretch


def deflection_limits(envelope: SpringEnvelope | None) -> tuple[float, float]:
    """``(d_min, d_max)`` for :func:`~vibrobot_env.dynamics.advance_in_place`; ``(-inf, inf)``
    (off) for ``None``.  Raises ``TypeError`` for anything else."""
    if envelope is None:
        return -math.inf, math.inf
    if not isinstance(envelope, SpringEnvelope):
        raise TypeError(f"envelope must be a SpringEnvelope or None, got {envelope!r}")
    return envelope.d_min, envelope.d_max


def envelope_event_name(code: float) -> str | None:
    """``'collision'``, ``'over_stretch'`` or None for an ``out[OUT_ENVELOPE_EVENT]`` code."""
    return ENVELOPE_EVENTS[int(code)]
