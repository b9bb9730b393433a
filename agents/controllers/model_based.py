"""Model-based open-loop controllers: the target mapped through an inverse steady-state model.

Design notes and rationale: docs/agents_design.md, section ``agents/controllers/model_based.py``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controllers.base import BasePolicy, default_v_top, env_core
from vibrobot_env.averaged import controls_for_velocity
from vibrobot_env.averaged_corrected import corrected_branch, corrected_controls_for_velocity
from vibrobot_env.envs.data_contract import OBS_TARGET_VELOCITY
from vibrobot_env.envs.vibrobot import controls_to_action
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.params import VibroParams

__all__ = [
    "AveragedModelController",
    "CorrectedAveragedController",
    "ExactMapController",
    "InverseModelPolicy",
    "TabulatedInverse",
]


class InverseModelPolicy(BasePolicy):
    """Shared set-up of the model-based controllers: parameters, ``v_top`` and an inverse model
    ``inverse(v) -> (phi0, detuning_sign)``; subclasses implement :meth:`inverse`."""

    def __init__(self, params: VibroParams | None = None, v_top: float | None = None):
        self.params = VibroParams.prototype() if params is None else params
        self.v_top = default_v_top(self.params) if v_top is None else float(v_top)
        if not (math.isfinite(self.v_top) and self.v_top > 0.0):
            raise ValueError(f"v_top must be finite and > 0, got {v_top!r}")

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any):
        """Build for ``env``: its nominal parameters and its velocity normaliser."""
        core = env_core(env)
        return cls(core.params, v_top=core.scales.velocity, **kwargs)

    def targets(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Target velocities of a batch of observations, ``obs[:, 1] * v_top``."""
        return obs[:, OBS_TARGET_VELOCITY] * self.v_top

    def inverse(self, v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """(phi0, detuning_sign) whose model steady velocity is ``v``."""
        raise NotImplementedError

    def _act(self, obs, state, deterministic):
        phi0, sign = self.inverse(self.targets(obs))
        return controls_to_action(phi0, sign), None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, v_top={self.v_top:.6g})"


class AveragedModelController(InverseModelPolicy):
    """Open-loop reference: the averaged theory's inverse, :func:`controls_for_velocity`.

    For every observation the target ``obs[1] * v_top`` is mapped to the (phi0, detuning sign)
    whose steady velocity the averaged model (eqs. 28-29) predicts to be the target.  It has no
    feedback, so it keeps the averaged model's error (up to ~25 % of the speed at the
    prototype, where the exact motion is faster forwards and slower backwards than predicted).
    """

    name = "averaged"

    def inverse(self, v):
        c = controls_for_velocity(self.params, v)
        return np.asarray(c.phi0, dtype=np.float64), np.asarray(c.detuning_sign)


class CorrectedAveragedController(InverseModelPolicy):
    """Open loop with the corrected averaged theory's inverse
    (:func:`vibrobot_env.averaged_corrected.corrected_controls_for_velocity`, issue 23): the
    analytic controller rebuilt on the model derived again with the true rotor frequency, a
    finite mass ratio and the drift term (docs/averaged_model.md).  Like
    :class:`AveragedModelController` it measures nothing; unlike it, its steady velocity on
    the nominal plant is within about 0.01 v_top of the target.  The inverse is tabulated once
    (:class:`TabulatedInverse`) over the corrected model's reachable velocities.
    """

    name = "corrected"

    def __init__(self, params: VibroParams | None = None, v_top: float | None = None):
        super().__init__(params, v_top)
        velocities = corrected_branch(self.params).velocity
        self._inverse = TabulatedInverse(
            lambda v: corrected_controls_for_velocity(self.params, v),
            float(np.nanmin(velocities)),
            float(np.nanmax(velocities)),
        )

    def inverse(self, v):
        return self._inverse(v)


class ExactMapController(InverseModelPolicy):
    """Open loop with the exact steady-state map, :meth:`VelocityMap.controls_for`.

    Its steady velocity on the nominal plant is the target (up to the map's interpolation
    error) wherever the target is reachable; it does nothing about transients or about a
    plant whose parameters differ from ``params``.  ``velocity_map`` defaults to
    :func:`vibrobot_env.exact_map.exact_velocity_map` of ``params``.
    """

    name = "exact_map"

    def __init__(
        self, params: VibroParams | None = None, v_top: float | None = None, velocity_map: Any = None
    ):
        super().__init__(params, v_top)
        if velocity_map is None:
            velocity_map = exact_velocity_map(self.params)
        self.velocity_map = velocity_map

    def inverse(self, v):
        c = self.velocity_map.controls_for(v)
        return np.asarray(c.phi0, dtype=np.float64), np.asarray(c.detuning_sign)


class TabulatedInverse:
    """Fast vectorized inverse of a steady-state model: ``controls(v)`` tabulated once on
    ``n`` velocities in ``[v_lo, v_hi]`` and interpolated linearly within a table cell unless
    the cell straddles a change of detuning sign or a jump of phi0 (a change of branch), where
    the nearer node is taken.  Targets outside the table are clamped to its ends.

    With the default 8193 nodes the controls reach the target velocity within 1e-4 v_top
    (``tests/test_env_options.py``; measured at most 7.3e-5 over 20 000 targets).  The phase
    itself can differ from the exact inverse's by up to about 0.006 rad where the map is flat
    (many phases give nearly the same velocity), and by more in a cell that straddles a change
    of branch.  A feedback controller evaluates its inverse every step on every env copy, and
    the exact inverse (bisection on the PCHIP map) would dominate its cost.
    """

    def __init__(self, controls: Any, v_lo: float, v_hi: float, n: int = 8193, jump: float = 0.05):
        self.v = np.linspace(float(v_lo), float(v_hi), int(n))
        c = controls(self.v)
        self.phi = np.asarray(c.phi0, dtype=np.float64)
        self.sign = np.asarray(c.detuning_sign, dtype=np.int64)
        self.smooth = (np.abs(np.diff(self.phi)) <= jump) & (np.diff(self.sign) == 0)

    def __call__(self, v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        q = np.clip(np.asarray(v, dtype=np.float64), self.v[0], self.v[-1])
        j = np.clip(np.searchsorted(self.v, q, side="right") - 1, 0, self.v.size - 2)
        w = (q - self.v[j]) / (self.v[j + 1] - self.v[j])
        near = np.where(w < 0.5, j, j + 1)
        lin = self.phi[j] + w * (self.phi[j + 1] - self.phi[j])
        ok = self.smooth[j]
        phi = np.where(ok, lin, self.phi[near])
        sign = np.where(ok, self.sign[j], self.sign[near])
        return phi, sign
