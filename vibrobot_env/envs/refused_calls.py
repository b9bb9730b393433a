"""A refused ``reset`` or ``step`` through ``gym.make`` leaves the running episode as it was.

The env itself refuses bad input without changing anything (:class:`VibroBotEnv`), but
``gym.make`` puts Gymnasium's own wrappers around it, and they change their state *before*
they pass the call on:

* ``TimeLimit.reset`` zeroes its step count, so after a refused reset at step 15 of a 20-step
  episode the running episode would be truncated at step 35;
* ``OrderEnforcing.reset`` marks the env as reset, so a ``step`` after a refused *first*
  reset would reach an env that was never reset;
* ``PassiveEnvChecker.reset`` marks its reset check as done before the check runs, so after a
  refused first reset its first step check fails with a ``TypeError`` inside Gymnasium, on
  that step and on every step after it, even after a successful reset.

The unwrapped env cannot learn the episode length and undo the count itself: ``gym.make``
sets ``env.unwrapped.spec`` with ``max_episode_steps=None`` and passes an override
``max_episode_steps=N`` to the ``TimeLimit`` only.  So VibroBot's registration adds
:class:`RefusedCallGuard` as its one ``additional_wrappers`` entry, which ``gym.make``
applies right above ``TimeLimit``: it snapshots the attributes of the wrappers below it
that ``gym.make`` adds (:data:`GUARDED_WRAPPERS`) and puts them back when the call raises.
After a refused first reset, ``step`` then raises Gymnasium's ``ResetNeeded`` (the env
was never reset) and the checker checks the first reset that succeeds.  A refused call
through a ``TimeLimit`` the user builds by hand is not guarded.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import OrderEnforcing, PassiveEnvChecker, TimeLimit

__all__ = ["GUARDED_WRAPPERS", "RefusedCallGuard"]

#: The wrappers ``gym.make`` puts below the guard, whose attributes a refused call restores.
GUARDED_WRAPPERS = (TimeLimit, OrderEnforcing, PassiveEnvChecker)


class RefusedCallGuard(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Restores the :data:`GUARDED_WRAPPERS` below it when ``reset`` or ``step`` raises
    (module docstring).  A successful call passes through unchanged; once a step has
    succeeded, steps pass through without a snapshot (the checker's one-time step check
    is done by then, and ``TimeLimit`` counts a step only after it succeeded)."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._guarded: list[gym.Wrapper] = []
        inner: Any = env
        while isinstance(inner, gym.Wrapper):
            if type(inner) in GUARDED_WRAPPERS:
                self._guarded.append(inner)
            inner = inner.env
        self._stepped = False

    def _snapshot(self) -> list[dict[str, Any]]:
        return [dict(vars(wrapper)) for wrapper in self._guarded]

    def _restore(self, saved: list[dict[str, Any]]) -> None:
        for wrapper, attributes in zip(self._guarded, saved, strict=True):
            vars(wrapper).clear()
            vars(wrapper).update(attributes)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        saved = self._snapshot()
        try:
            return self.env.reset(seed=seed, options=options)
        except BaseException:
            self._restore(saved)
            raise

    def step(self, action: Any):
        if self._stepped:
            return self.env.step(action)
        saved = self._snapshot()
        try:
            result = self.env.step(action)
        except BaseException:
            self._restore(saved)
            raise
        self._stepped = True
        return result
