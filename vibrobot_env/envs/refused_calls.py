"""A refused ``reset`` or ``step`` through ``gym.make`` leaves the running episode as it was.

The env refuses bad input without changing anything (:class:`VibroBotEnv`), but ``gym.make``
puts Gymnasium's wrappers around it, and they change their own state *before* they pass the
call on:

* ``TimeLimit.reset`` zeroes its step count, so after a refused reset at step 15 of a 20-step
  episode the running episode would be truncated at step 35;
* ``OrderEnforcing.reset`` marks the env as reset, so a ``step`` after a refused *first*
  reset would reach an env that was never reset;
* ``PassiveEnvChecker`` marks its reset (step) check as done before the check runs, so after a
  refused first reset its first step fails with a ``TypeError`` inside Gymnasium, on every
  step after it too, even after a successful reset.

Why the env puts them back itself (:func:`restore_callers`, called only on a refusal):

* the unwrapped env cannot learn the episode length and truncate itself: ``gym.make`` sets
  ``env.unwrapped.spec`` with ``max_episode_steps=None`` and gives an override
  ``max_episode_steps=N`` to the ``TimeLimit`` only (Gymnasium 1.4, ``envs/registration.py``);
* the only place ``gym.make`` offers above ``TimeLimit`` is the spec's
  ``additional_wrappers``, and ``gym.make_vec(..., vectorization_mode="vector_entry_point")``
  refuses any spec that has one, so a guard wrapper there would cost the native vector env.

So the refused call walks up its own call stack and, for each wrapper of
:data:`RESTORED_WRAPPERS` in the chain of wrappers that passed the call down to this env,
puts back what it changed: ``TimeLimit``'s count (the steps this env took since its last
reset), ``OrderEnforcing``'s reset flag and the checker's one-time check flags (while the env
was never reset, or never stepped).  A ``step`` after a refused first reset then raises
Gymnasium's ``ResetNeeded`` (the env was never reset), and the checker checks the first
reset and the first step that succeed.  A count is right when every step of the episode went
through that ``TimeLimit`` (stepping ``env.unwrapped`` past it makes the two differ anyway).
"""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

__all__ = ["RESTORED_WRAPPERS", "calling_wrappers", "restore_callers"]

#: The wrappers of ``gym.make`` whose state a refused call puts back.
RESTORED_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


def calling_wrappers(env: gym.Env, depth: int = 2) -> list[gym.Wrapper]:
    """The wrappers on the call stack (above the frame ``depth`` levels up) that passed the
    running call down to ``env``, innermost first: each wraps the one before it."""
    chain: list[gym.Wrapper] = []
    inner: Any = env
    frame = sys._getframe(depth)
    while frame is not None:
        caller = frame.f_locals.get("self")
        if isinstance(caller, gym.Wrapper) and caller.env is inner:
            chain.append(caller)
            inner = caller
        frame = frame.f_back
    return chain


def restore_callers(
    env: gym.Env, *, steps: int | None, was_reset: bool, was_stepped: bool, reset: bool
) -> None:
    """Put back the :data:`RESTORED_WRAPPERS` that passed a refused call down to ``env``
    (called by the env's ``reset`` or, ``reset=False``, ``step``): ``steps`` is what
    ``TimeLimit`` counted before a reset (the env's steps since its last reset, None if it
    was never reset; a step is counted only after it succeeded, so a refused step leaves the
    count alone), ``was_reset`` / ``was_stepped`` whether the env had ever been reset /
    stepped successfully."""
    for wrapper in calling_wrappers(env, depth=3):
        if type(wrapper) is TimeLimit and reset:
            wrapper._elapsed_steps = steps
        elif type(wrapper) is OrderEnforcing:
            wrapper._has_reset = was_reset
        elif type(wrapper) is PassiveEnvChecker:
            if not was_reset:
                wrapper.checked_reset = False
                wrapper._previous_data = None
            if not was_stepped:
                wrapper.checked_step = False
