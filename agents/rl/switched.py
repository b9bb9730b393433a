"""A learned policy for the transients, the feedback controller for the steady state.

:class:`SwitchedPolicy` acts with a learned policy (a DAgger student of the MPC oracle,
:mod:`agents.rl.dagger`) for the first ``transient_steps`` control intervals after every
jump of the target (a change of at least ``jump`` v_top from one interval to the next) and
after the start, and with the feedback controller
(:class:`agents.controllers.feedback.FeedbackController`) otherwise.  The student copies the
oracle's boost and brake plans, where the feedback controller's hand-set brake is slow; the
feedback controller's integrator removes the steady-state bias the student keeps (its labels
never show how: docs/rl_study.md, "Precision and chatter").  The feedback controller runs on
every step, so its integrator and brake state are current when it takes over.

**Bumpless handover** (``bumpless=True``): when the feedback controller takes over, its
integral correction is set so that its first command is the velocity of the student's last
command on the nominal exact map (``v_cmd = r + I + kp e``, so ``I = v_student - r - kp e``,
clipped to ``i_max``), the textbook bumpless transfer between two controllers.  On a
randomised plant the student's command already holds what it has inferred of the plant; the
feedback controller's own integrator, which does not run during a transient, would start from
its last steady value instead.  A transient cut short by a moving target is handed over
plainly: the student's command is then a transient's, not a steady state.

**Amplitude guard** (``amplitude_guard``, in the units of the observation's
``spring_amplitude``): a measured spring amplitude above it ends the student's transient at
once and hands over plainly, and the student does not act again until the amplitude is below
it at a jump.  The student copies an oracle that predicts the spring exactly; where its
imitation pumps the spring instead (seed 3's student on one randomised plant went from 7 to
12.6 l in four intervals and collided), the feedback controller, which never drives the spring
that far, takes over.  Off (``inf``) by default; the benchmark's row uses the largest amplitude
the feedback controller itself reaches on the tuning scenarios (``scripts/switched_student.py``).

Both parts see only the deployable observation (the student its history as well): the
switched policy is deployable.  ``transient_steps`` is a setting of the composition, chosen
on the tuning scenarios (``scripts/switched_student.py``), never on the suite.  ``jump``
(default :data:`JUMP`) tells a step of the target from a slope: the student was trained on
piecewise-constant targets, so ramps and sinusoids, whose target moves a little every
interval, stay with the feedback controller: a change of the target smaller than a jump ends
the student's transient at once (so a ramp or a sinusoid from the start of an episode is the
feedback controller's after its first interval).  The suite's steps jump by at least 0.24
v_top, its ramps and sinusoids move by at most 0.125 v_top per interval; 0.2 lies between.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import BasePolicy
from agents.controllers.feedback import FB_INTEGRAL, FeedbackController
from vibrobot_env.envs.data_contract import (
    ACTION_DIRECTION,
    ACTION_PHASE,
    OBS_LAYOUT,
    OBS_MEAN_VELOCITY,
    OBS_SPRING_AMPLITUDE,
    OBS_TARGET_VELOCITY,
)
from vibrobot_env.errors import UserInputError

__all__ = [
    "JUMP",
    "SELECTED_AMPLITUDE_GUARD",
    "SELECTED_BUMPLESS",
    "SELECTED_DISTILLED",
    "SELECTED_ENSEMBLE",
    "SELECTED_TRANSIENT_STEPS",
    "SwitchedPolicy",
]

#: ``transient_steps`` of the benchmark's ``switched`` row: the choice of
#: ``scripts/switched_student.py`` on the tuning scenarios (docs/rl_study/switched/selection.json;
#: tests/test_switched.py checks that they agree).
SELECTED_TRANSIENT_STEPS = 20
#: ... and its handover (the same selection).
SELECTED_BUMPLESS = True
#: ... and its amplitude guard (the same script's rule: the feedback controller's largest
#: observed spring amplitude on the tuning scenarios).
SELECTED_AMPLITUDE_GUARD = 3.2331943181336125
#: The benchmark's ``switched_ensemble`` row (an ensemble of students,
#: :class:`agents.rl.ensemble.EnsemblePolicy`): the same script's choice for the ensembles of
#: the study (docs/rl_study/switched_ensemble4/selection.json; tests/test_switched.py).
SELECTED_ENSEMBLE = {"transient_steps": 20, "bumpless": True, "amplitude_guard": SELECTED_AMPLITUDE_GUARD}
#: The benchmark's ``switched_distilled`` row (one student distilled from the packaged
#: ensemble): the same script's choice for the distilled students
#: (docs/rl_study/switched_distilled/selection.json; tests/test_switched.py).
SELECTED_DISTILLED = {"transient_steps": 20, "bumpless": True, "amplitude_guard": SELECTED_AMPLITUDE_GUARD}
#: The smallest change of the target (units of v_top, from one interval to the next) that
#: counts as a jump.
JUMP = 0.2


class SwitchedPolicy(BasePolicy):
    """``student`` for ``transient_steps`` intervals after each jump of the target, ``base`` (the
    feedback controller by default) otherwise.  State per env copy: the base's state, the
    student's last action (both components), the intervals since the last target change and
    that target.  ``bumpless``: hand over without a bump (module
    docstring); it needs a base with the exact-map feedforward.  ``amplitude_guard``: the
    measured spring amplitude above which the feedback controller acts (module docstring)."""

    name = "switched"

    def __init__(
        self,
        student: Any,
        transient_steps: int,
        base: FeedbackController | None = None,
        jump: float = JUMP,
        bumpless: bool = False,
        amplitude_guard: float = float("inf"),
    ):
        if not isinstance(transient_steps, int | np.integer) or isinstance(transient_steps, bool):
            raise UserInputError(f"transient_steps must be an integer >= 0, got {transient_steps!r}")
        if transient_steps < 0:
            raise UserInputError(f"transient_steps must be an integer >= 0, got {transient_steps!r}")
        if not isinstance(jump, int | float) or isinstance(jump, bool) or not 0.0 < jump <= 2.0:
            raise UserInputError(f"jump must be a number in (0, 2] (units of v_top), got {jump!r}")
        if not isinstance(bumpless, bool | np.bool_):
            raise UserInputError(f"bumpless must be True or False, got {bumpless!r}")
        if (
            not isinstance(amplitude_guard, int | float | np.floating | np.integer)
            or isinstance(amplitude_guard, bool)
            or not amplitude_guard > 0.0
        ):
            raise UserInputError(f"amplitude_guard must be a number > 0 (inf: off), got {amplitude_guard!r}")
        self.amplitude_guard = float(amplitude_guard)
        self.jump = float(jump)
        self.student = student
        self.base = FeedbackController() if base is None else base
        self.bumpless = bool(bumpless)
        if self.bumpless and getattr(self.base, "velocity_map", None) is None:
            raise UserInputError(
                f"bumpless handover needs a base controller with the exact-map feedforward, got {self.base!r}"
            )
        self.transient_steps = int(transient_steps)
        self.obs_sizes = tuple(getattr(student, "obs_sizes", BasePolicy.obs_sizes))
        self.state_size = self.base.state_size + 4

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The student's (its observation options)."""
        return getattr(self.student, "env_overrides", {})

    def initial_state(self, n: int) -> NDArray[np.float64]:
        state = np.zeros((n, self.state_size))
        state[:, : self.base.state_size] = self.base.initial_state(n)
        state[:, -2] = np.inf  # no target yet: the first step counts as a change
        return state

    def _handover(self, obs: NDArray[np.float64], base_state: NDArray[np.float64], student_action) -> None:
        """Set the base's integral so that its next command is the nominal-map velocity of
        ``student_action`` (rows of the env's actions; in place)."""
        phi0 = 0.5 * (np.clip(student_action[:, ACTION_PHASE], -1.0, 1.0) + 1.0) * np.pi
        sign = np.where(student_action[:, ACTION_DIRECTION] >= 0.0, 1, -1)
        student_velocity = self.base.velocity_map.velocity(phi0, sign) / self.base.v_top
        g = self.base.gains.as_arrays(obs.shape[0])
        r = obs[:, OBS_TARGET_VELOCITY]
        e = r - obs[:, OBS_MEAN_VELOCITY]
        integral = np.clip(student_velocity - r - g["kp"] * e, -g["i_max"], g["i_max"])
        base_state[:, FB_INTEGRAL] = integral

    def _act(self, obs: NDArray[np.float64], state: NDArray[np.float64], deterministic: bool):
        k = self.base.state_size
        target = obs[:, OBS_TARGET_VELOCITY]
        changed = ~(np.abs(target - state[:, -1]) < self.jump) | ~np.isfinite(state[:, -2])
        since = np.where(changed, 0.0, state[:, -2] + 1.0)
        # a target that moves by less than a jump (a ramp, a sinusoid: never in the student's
        # training) ends the student's transient now
        moving = ~changed & (target != state[:, -1])
        # so does a spring amplitude above the guard (the student hands over plainly)
        ended = moving | (obs[:, OBS_SPRING_AMPLITUDE] > self.amplitude_guard)
        cut_short = ended & (since < self.transient_steps)
        since = np.where(ended, np.maximum(since, float(self.transient_steps)), since)
        base_in = state[:, :k].copy()
        if self.bumpless and self.transient_steps > 0:
            # a transient cut short (a moving target, the amplitude guard) hands over plainly:
            # the student's command is a transient's (a boost), not a steady state to continue from
            handover = (since == self.transient_steps) & ~cut_short
            if handover.any():
                sub = base_in[handover]
                self._handover(obs[handover], sub, state[handover, -4:-2])
                base_in[handover] = sub
        base_actions, base_state = self.base.predict(obs[:, : len(OBS_LAYOUT)], state=base_in)
        actions = np.asarray(base_actions, dtype=np.float32).copy()
        learned = since < self.transient_steps
        if learned.any():
            student_actions, _ = self.student.predict(obs[learned], deterministic=deterministic)
            actions[learned] = np.asarray(student_actions, dtype=np.float32).reshape(-1, actions.shape[1])
        new_state = np.empty_like(state)
        new_state[:, :k] = base_state
        new_state[:, -4:-2] = state[:, -4:-2]
        new_state[learned, -4:-2] = actions[learned]
        new_state[:, -2] = since
        new_state[:, -1] = target
        return actions, new_state

    def __repr__(self) -> str:
        return (
            f"SwitchedPolicy({self.student!r}, transient_steps={self.transient_steps}, "
            f"jump={self.jump:g}, {'bumpless=True, ' if self.bumpless else ''}"
            f"{f'amplitude_guard={self.amplitude_guard:g}, ' if np.isfinite(self.amplitude_guard) else ''}"
            f"base={self.base!r})"
        )
