"""The feedback controller: feedforward through an inverse steady-state model plus feedback.

:class:`FeedbackGains` holds its tuning; the defaults are the tuned gains (the result of
:mod:`agents.controllers.tuning`, logged in agents/feedback_tuning.json).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controllers.model_based import InverseModelPolicy, TabulatedInverse
from vibrobot_env.averaged import controls_for_velocity, max_velocity
from vibrobot_env.envs.data_contract import (
    OBS_MEAN_VELOCITY,
    OBS_PREVIOUS_MEAN_VELOCITY,
    OBS_TARGET_VELOCITY,
)
from vibrobot_env.envs.vibrobot import controls_to_action
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.params import VibroParams

__all__ = ["MAX_RESCALE", "TUNED_GAINS", "FeedbackController", "FeedbackGains"]


@dataclass(frozen=True)
class FeedbackGains:
    """Tuning of :class:`FeedbackController`.  Velocities are in units of ``v_top``.

    The defaults are the tuned gains: the result of ``python -m agents.controllers.tuning``
    (coordinate search on the training scenarios from
    :data:`agents.controllers.tuning.TUNING_START`; the search log is
    agents/feedback_tuning.json).  The boost did not help and is off.  So
    ``FeedbackGains(ki=0.3)`` is the tuned controller with another integral gain.

    Each field may also be an array of N values (one per env copy of a batch); that is how
    :mod:`agents.controllers.tuning` evaluates a whole grid of gains in one batched simulation.

    Attributes
    ----------
    ki: integral gain: the correction grows by ``ki * error`` per settled control step.
    kp: proportional gain on the velocity error (added to the commanded velocity).
    kd: damping gain on the measured acceleration ``v - v_prev`` (subtracted).
    settle_band: the integrator only runs when ``|v - v_prev| <= settle_band`` (the velocity
        has settled, so the error is a steady-state error and not a transient).
    int_band: ... and when ``|error| <= int_band`` (conditional integration).
    i_max: the integral correction is clipped to ``[-i_max, i_max]``.
    keep: fraction of the integral correction kept when the target changes (it is rescaled by
        ``target_new / target_old`` when the direction is kept, and dropped on a reversal).
    brake_on: start braking when the robot is faster than the target in its direction of
        motion by more than ``brake_on`` (``inf``: never brake).
    brake_off: stop braking when the predicted velocity ``v + lead (v - v_prev)`` is within
        ``brake_off`` of the target.
    lead: prediction horizon of the brake release, in control steps.
    brake_phase: phase shift [rad] applied while braking when the target lies in the
        direction of motion (a deceleration) ...
    brake_sign: ... with the detuning sign ``brake_sign * direction of motion`` (-1: against
        the motion, +1: along it).
    rev_phase, rev_sign: the same for a reversal (target against the direction of motion).
    boost_on: accelerate with ``boost_phase`` (and the target's detuning sign) while the
        robot is slower than the target in the target's direction by more than ``boost_on``
        (``inf``: never) ...
    boost_off: ... until the predicted velocity ``v + lead (v - v_prev)`` is within
        ``boost_off`` of the target.
    boost_phase: phase shift [rad] while boosting.
    """

    ki: Any = 0.2
    kp: Any = 0.25
    kd: Any = 0.0
    settle_band: Any = 0.02
    int_band: Any = 0.3
    i_max: Any = 0.4
    keep: Any = 1.0
    brake_on: Any = 0.5
    brake_off: Any = 0.1
    lead: Any = 1.0
    brake_phase: Any = 0.0
    brake_sign: Any = -1.0
    rev_phase: Any = math.pi
    rev_sign: Any = -1.0
    boost_on: Any = math.inf
    boost_off: Any = 0.1
    boost_phase: Any = math.pi

    def as_arrays(self, n: int) -> dict[str, NDArray[np.float64]]:
        """Every gain broadcast to shape (n,)."""
        out = {}
        for f in fields(self):
            arr = np.asarray(getattr(self, f.name), dtype=np.float64)
            if arr.ndim > 1 or (arr.ndim == 1 and arr.size not in (1, n)):
                raise ValueError(f"gain {f.name} must be a scalar or have {n} entries, got shape {arr.shape}")
            out[f.name] = np.broadcast_to(arr.reshape(-1) if arr.ndim else arr, (n,))
        return out

    def to_dict(self) -> dict[str, Any]:
        def plain(x: Any) -> Any:
            arr = np.asarray(x, dtype=np.float64)
            return float(arr) if arr.ndim == 0 else arr.tolist()

        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> FeedbackGains:
        """Inverse of :meth:`to_dict`, also after a JSON round trip (which writes ``inf`` as
        the string ``"inf"``); ``ValueError`` names an unknown gain or a value that is not a
        number."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown feedback gain(s) {unknown}; known: {sorted(known)}")
        out = {}
        for name, value in values.items():
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise ValueError(f"feedback gain {name} must be a number, got {value!r}") from None
            if np.isnan(arr).any():
                raise ValueError(f"feedback gain {name} must be a number, got {value!r}")
            out[name] = float(arr) if arr.ndim == 0 else arr.tolist()
        return cls(**out)


_INVERSES: dict[tuple[Any, ...], TabulatedInverse] = {}


def _cached_inverse(controls: Any, key: tuple[Any, ...], lo: float, hi: float) -> TabulatedInverse:
    if key not in _INVERSES:
        _INVERSES[key] = TabulatedInverse(controls, lo, hi)
    return _INVERSES[key]


#: Largest factor by which the integral correction is rescaled on a target change.
MAX_RESCALE = 2.0

#: Columns of the :class:`FeedbackController` state.
FB_INTEGRAL, FB_LAST_TARGET, FB_BRAKING, FB_STARTED, FB_BOOST = range(5)


class FeedbackController(InverseModelPolicy):
    """Feedforward through an inverse steady-state model plus feedback on the measured velocity.

    Per control step, with ``r`` the coming target, ``v`` the measured mean velocity of the
    last interval and ``v_prev`` the one before (all from the observation)::

        e     = r - v
        I    += ki e        only if |v - v_prev| <= settle_band and |e| <= int_band and the
                            command is not saturated in the direction of e (anti-windup),
                            I clipped to +-i_max
        v_cmd = r + I + kp e - kd (v - v_prev)
        (phi0, sign) = inverse_model(v_cmd)

    * The integrator removes the steady-state error of the feedforward model (the averaged
      theory's ~10-25 %, or the exact map's error on a plant whose eps, alpha, beta, delta are
      off-nominal).  Because it integrates only once the velocity has settled, it never winds
      up during the slow transients (~300 time units from rest = ~14 steps); with the tuned
      ``ki = 0.2`` each settled step removes a fifth of the remaining steady error.
    * When the target changes, ``I`` is rescaled by ``r_new / r_old`` (at most
      :data:`MAX_RESCALE`; the model error of an off-nominal plant is roughly proportional to
      the speed) and multiplied by ``keep``; it is dropped on a reversal.
    * **Active brake.**  If the robot moves faster than the target in its direction of
      motion by more than ``brake_on`` (a large deceleration, or a reversal), the detuning sign
      is set against the motion (``brake_sign`` / ``rev_sign`` = -1) with phase
      ``brake_phase`` (deceleration) or ``rev_phase`` (reversal).  Braking ends when the
      velocity predicted ``lead`` steps ahead is within ``brake_off`` of the target, and the
      feedforward takes over.
    * **Boost** (optional, ``boost_on``): symmetrically, full forcing (``boost_phase``) while
      the robot lags far behind a target in the target's direction.

    Gains: :class:`FeedbackGains` (defaults: the result of :mod:`agents.controllers.tuning`,
    see ``agents/README.md``).  ``feedforward`` is ``"exact"`` (the exact map, default) or
    ``"averaged"`` (the averaged theory).  State per env copy (:attr:`state_size` = 5):
    ``[I, last target, brake direction (0: not braking), started flag, boosting flag]``.
    """

    name = "feedback"
    state_size = 5

    def __init__(
        self,
        params: VibroParams | None = None,
        v_top: float | None = None,
        gains: FeedbackGains | None = None,
        feedforward: str = "exact",
        velocity_map: Any = None,
    ):
        super().__init__(params, v_top)
        self.gains = TUNED_GAINS if gains is None else gains
        if feedforward not in ("exact", "averaged"):
            raise ValueError(f"feedforward must be 'exact' or 'averaged', got {feedforward!r}")
        self.feedforward = feedforward
        if feedforward == "exact":
            if velocity_map is None:
                velocity_map = exact_velocity_map(self.params)
            self.velocity_map = velocity_map
            self.v_lo, self.v_hi = float(velocity_map.v_min), float(velocity_map.v_max)
            controls = velocity_map.controls_for
        else:
            self.velocity_map = None
            vmax = float(max_velocity(self.params))
            self.v_lo, self.v_hi = -vmax, vmax

            def controls(v):
                return controls_for_velocity(self.params, v)

        token = (feedforward, id(self.velocity_map), self.params, self.v_lo, self.v_hi)
        self._inverse = _cached_inverse(controls, token, self.v_lo, self.v_hi)

    def inverse(self, v):
        return self._inverse(v)

    def _act(self, obs, state, deterministic):
        n = obs.shape[0]
        g = self.gains.as_arrays(n)
        vt = self.v_top
        r = obs[:, OBS_TARGET_VELOCITY]  # all in units of v_top
        v = obs[:, OBS_MEAN_VELOCITY]
        dv = v - obs[:, OBS_PREVIOUS_MEAN_VELOCITY]
        st = state.copy()
        fresh = st[:, FB_STARTED] == 0.0
        integral = st[:, FB_INTEGRAL]
        last = np.where(fresh, r, st[:, FB_LAST_TARGET])
        brake_dir = st[:, FB_BRAKING]

        # target change: rescale / drop the integral correction
        changed = ~fresh & (np.abs(r - last) > 1e-9)
        same_dir = (r * last) > 0.0
        ratio = np.where(same_dir, r / np.where(last == 0.0, 1.0, last), 0.0)
        ratio = np.clip(ratio, 0.0, MAX_RESCALE)
        integral = np.where(changed, integral * ratio * g["keep"], integral)

        e = r - v
        # the first step of an episode has no measurement yet (obs[0] = 0 at rest)
        measured = ~fresh
        settled = measured & (np.abs(dv) <= g["settle_band"]) & ~changed
        v_ff = r + integral
        lo, hi = self.v_lo / vt, self.v_hi / vt
        push_up = (v_ff >= hi) & (e > 0.0)
        push_down = (v_ff <= lo) & (e < 0.0)
        integrate = settled & (np.abs(e) <= g["int_band"]) & ~push_up & ~push_down & (brake_dir == 0.0)
        integral = np.where(integrate, integral + g["ki"] * e, integral)
        integral = np.clip(integral, -g["i_max"], g["i_max"])
        v_cmd = r + integral + np.where(measured, g["kp"] * e - g["kd"] * dv, 0.0)

        phi0, sign = self.inverse(v_cmd * vt)
        phi0 = np.asarray(phi0, dtype=np.float64).copy()
        sign = np.asarray(sign, dtype=np.float64).copy()

        # active brake against the direction of motion (remembered while it lasts)
        direction = np.sign(v)
        over = direction * (v - r)  # > 0: faster than wanted along the motion
        start = measured & (brake_dir == 0.0) & (direction != 0.0) & (over > g["brake_on"])
        brake_dir = np.where(start, direction, brake_dir)
        predicted = v + g["lead"] * dv
        release = brake_dir * (predicted - r) < g["brake_off"]
        brake_dir = np.where(release | ~measured, 0.0, brake_dir)
        braking = brake_dir != 0.0
        reversal = brake_dir * r < 0.0
        phi0 = np.where(braking, np.where(reversal, g["rev_phase"], g["brake_phase"]), phi0)
        sign = np.where(braking, np.where(reversal, g["rev_sign"], g["brake_sign"]) * brake_dir, sign)

        # boost: full forcing towards a target far ahead in its own direction
        r_dir = np.sign(r)
        behind = r_dir * (r - v)
        boost = st[:, FB_BOOST] != 0.0
        boost = measured & ~braking & (r_dir != 0.0) & (boost | (behind > g["boost_on"]))
        boost &= r_dir * (r - predicted) > g["boost_off"]
        _, boost_sign = self.inverse(np.where(r_dir > 0, self.v_hi, self.v_lo))
        phi0 = np.where(boost, np.maximum(g["boost_phase"], 0.0), phi0)
        sign = np.where(boost, boost_sign, sign)

        st[:, FB_INTEGRAL] = integral
        st[:, FB_BOOST] = boost.astype(np.float64)
        st[:, FB_LAST_TARGET] = r
        st[:, FB_BRAKING] = brake_dir
        st[:, FB_STARTED] = 1.0
        return controls_to_action(np.clip(phi0, 0.0, math.pi), sign), st

    def __repr__(self) -> str:
        return (
            f"FeedbackController({self.params!r}, v_top={self.v_top:.6g}, "
            f"feedforward={self.feedforward!r}, gains={self.gains.to_dict()!r})"
        )


#: Default gains of :class:`FeedbackController`: ``FeedbackGains()``, the tuned values.
TUNED_GAINS = FeedbackGains()
