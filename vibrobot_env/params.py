"""Dimensionless plant parameters of the two-body vibration-driven robot.

The paper's dimensionless variables, eq. (5), are::

    x* = x / l,      t* = t * sqrt(c / (M + m)),      nu_i = omega_i * sqrt((M + m) / c),
    eps = (M + m) k g / (c l),    alpha = m c l / ((M + m)^2 g),    beta = alpha / k,

so that ``eps * beta = m / (M + m)`` is the rotor-to-body mass ratio.  The rotors turn at
``nu = sqrt(2) + eps * Delta_i`` (eq. 11): close to the natural frequency sqrt(2) of the
two bodies oscillating against each other on the spring.

What the paper's ``omega = 25 1/s`` stands for
----------------------------------------------
Eq. (36) lists M, m, l, omega and k but no spring stiffness c.  The printed dimensionless
numbers (eps = 0.052, alpha = 0.44, beta = 4.41) follow from (5) if and only if omega is the
frequency scale of the dimensionless time, ``omega = sqrt(c / (M + m))``, i.e.
``c = (M + m) omega^2 = 81.25 N/m``.  Then ``eps = k g / (omega^2 l) = 0.0523`` and
``alpha = m omega^2 l / ((M + m) g) = 0.441``.  (Reading omega as the rotor speed instead
gives nu = 1, far from the resonance (11) the paper studies, and no value of c reproduces
all three numbers.)  The rotors therefore turn at about ``sqrt(2) * 25 = 35.4 rad/s``
(338 rpm) and one dimensionless time unit is ``1/25 s = 40 ms``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SQRT2 = math.sqrt(2.0)

#: Smallest allowed distance between a rotor speed and a natural frequency (1 or sqrt(2)) of
#: a contact mode.  At exact resonance the closed-form segment solution is singular.
RESONANCE_GAP = 1e-6


def _check_finite_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if allow_zero:
        if value < 0.0:
            raise ValueError(f"{name} must be >= 0, got {value!r}")
    elif value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


@dataclass(frozen=True)
class VibroParams:
    """Dimensionless parameters of eqs. (6)-(8) and (11).

    Attributes
    ----------
    eps:
        epsilon, the friction scale ``(M + m) k g / (c l)`` (eq. 5).  Friction force on body i
        is ``eps * n_i`` with the normal force ``n_i = 1 - alpha nu_i^2 sin(phi_i)`` (eq. 8).
    alpha:
        alpha, ``m c l / ((M + m)^2 g)``: rotor centrifugal force over weight, per nu^2.
    beta:
        beta = alpha / k.  ``eps * beta = m / (M + m)`` scales the horizontal forcing.
    delta:
        Magnitude of the detuning Delta > 0 of eq. (11); the rotors turn at
        ``nu = sqrt(2) + detuning_sign * eps * delta``.

    Raises
    ------
    ValueError
        If a value is not finite or not positive, or if the bodies would lift off the plane,
        i.e. the no-lift-off condition (9) ``alpha * nu^2 <= 1`` fails at the faster nominal
        rotor speed ``nu = sqrt(2) + eps * delta``.
    """

    eps: float
    alpha: float
    beta: float
    delta: float = 1.0

    def __post_init__(self) -> None:
        for name in ("eps", "alpha", "beta", "delta"):
            object.__setattr__(self, name, _check_finite_positive(name, getattr(self, name)))
        if self.eps * self.delta < RESONANCE_GAP:
            raise ValueError(
                f"eps*delta = {self.eps * self.delta!r} must be >= {RESONANCE_GAP}: the rotors "
                "would run at the resonance sqrt(2), where no steady state exists"
            )
        self.check_rotor_speed(self.rotor_speed(+1), "nominal rotor speed sqrt(2)+eps*delta")
        self.check_rotor_speed(self.rotor_speed(-1), "nominal rotor speed sqrt(2)-eps*delta")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def prototype(cls) -> VibroParams:
        """The Ilmenau prototype of the paper, eq. (36): eps ~ 0.052, alpha ~ 0.44, beta ~ 4.41."""
        return cls.from_physical(M=0.1, m=0.03, l=0.03, omega=25.0, k=0.1, g=9.81, delta=1.0)

    @classmethod
    def from_physical(
        cls,
        M: float,
        m: float,
        l: float,
        omega: float,
        k: float,
        g: float = 9.81,
        delta: float = 1.0,
    ) -> VibroParams:
        """Convert SI values by eq. (5).

        Parameters
        ----------
        M: mass of each body [kg].
        m: mass of each unbalance rotor [kg].
        l: eccentricity of the rotor's centre of mass [m].
        omega: frequency scale ``sqrt(c / (M + m))`` [1/s]; the spring stiffness is
            ``c = (M + m) omega^2`` (see the module docstring for why this is the paper's 25 1/s).
        k: Coulomb friction coefficient [-].
        g: gravitational acceleration [m/s^2].
        delta: detuning magnitude Delta of eq. (11) [-].
        """
        values = {"M": M, "m": m, "l": l, "omega": omega, "k": k, "g": g}
        for name, value in values.items():
            values[name] = _check_finite_positive(name, value)
        M, m, l, omega, k, g = (values[n] for n in ("M", "m", "l", "omega", "k", "g"))
        c = (M + m) * omega**2
        eps = (M + m) * k * g / (c * l)
        alpha = m * c * l / ((M + m) ** 2 * g)
        return cls(eps=eps, alpha=alpha, beta=alpha / k, delta=delta)

    # ------------------------------------------------------------------ derived quantities
    @property
    def mass_ratio(self) -> float:
        """``eps * beta = m / (M + m)``."""
        return self.eps * self.beta

    @property
    def friction_coefficient(self) -> float:
        """Coulomb coefficient ``k = alpha / beta``."""
        return self.alpha / self.beta

    @property
    def max_rotor_speed(self) -> float:
        """Largest rotor speed allowed by the no-lift-off condition (9): ``1 / sqrt(alpha)``."""
        return 1.0 / math.sqrt(self.alpha)

    def rotor_speed(self, detuning_sign: int) -> float:
        """Nominal rotor speed ``nu = sqrt(2) + detuning_sign * eps * delta`` (eq. 11)."""
        return SQRT2 + check_detuning_sign(detuning_sign) * self.eps * self.delta

    def excitation_period(self, detuning_sign: int) -> float:
        """One rotor revolution at the nominal speed, ``2 pi / nu`` (dimensionless time)."""
        return 2.0 * math.pi / self.rotor_speed(detuning_sign)

    def check_rotor_speed(self, nu: float, what: str = "rotor speed") -> None:
        """Raise ``ValueError`` unless ``nu`` keeps both bodies on the plane (eq. 9) and is not
        resonant with a natural frequency (1 or sqrt(2)) of the friction-mode dynamics."""
        nu = float(nu)
        if not math.isfinite(nu) or nu <= 0.0:
            raise ValueError(f"{what} must be finite and > 0, got {nu!r}")
        if self.alpha * nu * nu > 1.0:
            raise ValueError(
                f"{what} nu = {nu:.6g} violates the no-lift-off condition (9): "
                f"alpha*nu^2 = {self.alpha * nu * nu:.6g} > 1 (alpha = {self.alpha:.6g}, "
                f"so nu must be <= {self.max_rotor_speed:.6g})"
            )
        for natural in (1.0, SQRT2):
            if abs(nu - natural) < RESONANCE_GAP:
                raise ValueError(
                    f"{what} nu = {nu!r} is within {RESONANCE_GAP} of the natural frequency "
                    f"{natural:.6g}; the closed-form solution is singular there"
                )

    def replace(self, **changes: float) -> VibroParams:
        """A copy with some fields changed (validated)."""
        fields = {"eps": self.eps, "alpha": self.alpha, "beta": self.beta, "delta": self.delta}
        unknown = set(changes) - set(fields)
        if unknown:
            raise ValueError(f"unknown VibroParams field(s) {sorted(unknown)}; known: {sorted(fields)}")
        fields.update(changes)
        return VibroParams(**fields)


def check_detuning_sign(detuning_sign: object) -> int:
    """Return ``detuning_sign`` as the int +1 or -1, or raise ``ValueError`` naming it."""
    try:
        value = float(detuning_sign)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"detuning_sign must be +1 or -1, got {detuning_sign!r}") from None
    if value not in (1.0, -1.0):
        raise ValueError(f"detuning_sign must be +1 or -1, got {detuning_sign!r}")
    return int(value)


def check_detuning_signs(detuning_sign: object, name: str = "detuning_sign") -> np.ndarray:
    """Array form of :func:`check_detuning_sign`: every entry +1 or -1, returned as an int64
    array of the input's shape; ``ValueError`` naming the first bad value otherwise."""
    try:
        values = np.asarray(detuning_sign, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be +1 or -1, got {detuning_sign!r}") from None
    bad = (values != 1.0) & (values != -1.0)
    if bad.any():
        first = np.asarray(detuning_sign)[bad].flat[0]
        first = first.item() if isinstance(first, np.generic) else first
        raise ValueError(f"{name} must be +1 or -1, got {first!r}")
    return values.astype(np.int64)


def check_phase_shift(phi0: object, name: str = "phi0") -> float:
    """Return ``phi0`` as a finite float (radians), or raise ``ValueError`` naming it."""
    try:
        value = float(phi0)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number (radians), got {phi0!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {phi0!r}")
    return value
