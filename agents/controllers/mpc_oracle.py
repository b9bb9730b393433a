"""An oracle: receding-horizon MPC on the exact plant, with privileged access to everything.

**This is not a deployable controller.**  :class:`MPCOracle` predicts by cloning the true
plant state of each env copy (both bodies' positions and velocities, both rotor angles,
the contact modes) together with the episode's true parameters (eps, alpha, beta, delta
drawn by the domain randomization) and stepping the clones with the env's own compiled
step.  Its predictions are therefore bit-identical to what the plant will do.  No real
robot measures that state or knows those parameters; the observation shows none of it.  The
oracle is a *bound*: it says how small the benchmark error can be made by any controller
that sees the target only as the env shows it, and so how far a policy is from the best
achievable.  (It is not an exact bound: the optimisation over plans is approximate and the
horizon is finite, so a policy could in principle beat it somewhere; if one does, the
optimiser needs improving.)

What it sees and does not see
-----------------------------
* It sees the plant's full state and parameters (privileged).
* It does **not** see future target changes: over the whole horizon it assumes that the
  target stays at the value the observation shows for the coming interval.  That keeps it a
  bound for policies that see what the env shows; a preview of the schedule would make it a
  bound for a different problem.

Optimiser (per decision, for all env copies at once)
----------------------------------------------------
Plans, candidate family and cost: :mod:`agents.controllers.mpc_common`.

1. When the target changed by more than ``REPLAN_TARGET_CHANGE`` v_top since the last
   re-plan (and at an episode's start): the structured plans (boost/brake
   prefix of 1-8 intervals with full forcing of either detuning sign or phi0 = 0, then the
   hold action, whose phase is the exact steady-state map's inverse of the target for the
   env's *nominal* plant, offset by a grid), plus the warm start; then ``refine_passes``
   passes of random perturbations around the best (cross-entropy style).
2. Otherwise: the warm start (the previous plan shifted by one interval) and its local
   variants (hold phase moved by 0.005-0.15 rad, switch one interval earlier or later,
   first action nudged).  With an exact model and an unchanged target the shifted plan is
   nearly optimal already, so a small local search keeps it optimal and refines the hold
   phase to the plant's true steady state (which the nominal map misses on a randomized
   plant) within a few decisions.

Every candidate of every copy is stepped in one parallel compiled call per horizon interval
(:func:`vibrobot_env.envs.kernel.step_copies` on cloned records).

Feasibility: a candidate whose predicted future has a terminal event
(``outputs[O_TERMINAL_EVENT] != TERMINAL_NONE``, the physical envelope of VibroBot-v1: the
bodies collide or the spring is over-stretched) or a failed integration is *infeasible* and
never chosen, whatever its cost.  With ``deflection_limits = (lo, hi)`` a candidate is also
infeasible when at the end of any predicted interval the spring deflection's oscillation
envelope ``A = sqrt(d^2 + (d' / sqrt 2)^2)`` (``d = x2 - x1``, the relative mode's natural
frequency sqrt 2) leaves ``[lo, hi]`` (``A > hi`` or ``-A < lo``): a cheap guard that keeps the
plant away from the envelope with a margin, checked on interval ends only.  If every
candidate of a copy is infeasible (no plan in the family avoids the envelope) the one that
stays feasible longest is taken, and :attr:`MPCOracle.stats` counts it.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import BasePolicy, env_core
from agents.controllers.model_based import TabulatedInverse
from agents.controllers.mpc_common import (
    PLAN_COST,
    PLAN_SIGN_HELD,
    PLAN_STARTED,
    PLAN_TARGET,
    MPCSettings,
    PlanStateLayout,
    best_per_owner,
    horizon_weights,
    plan_cost,
    search_plans,
    shift_plans,
    target_changed,
)
from vibrobot_env.dynamics import V1, V2, X1, X2
from vibrobot_env.envs.data_contract import (
    N_OUTPUT,
    O_MEAN_VELOCITY,
    O_STATUS,
    O_TERMINAL_EVENT,
    OBS_TARGET_VELOCITY,
    R_OUTPUTS,
    R_STATE,
    TERMINAL_NONE,
)
from vibrobot_env.exact_map import exact_velocity_map

__all__ = ["MPCOracle"]

#: Natural frequency of the relative (spring) mode, used by the deflection guard.
SPRING_FREQUENCY = math.sqrt(2.0)
#: Score added per infeasible interval when no candidate of a copy is feasible.
INFEASIBLE_PENALTY = 1e6


class MPCOracle(BasePolicy):
    """Receding-horizon MPC on the exact plant of ``engine``'s copies (an oracle, see the module
    docstring).

    Row ``i`` of the observation batch given to :meth:`predict` belongs to engine copy ``i``:
    the oracle reads that copy's record (true state, parameters, memory) at every call, so it
    must be called on the engine's current observations (``obs`` of ``engine.step_all``).

    Parameters
    ----------
    engine: the :class:`~vibrobot_env.envs.VibroBotEngine` whose copies it controls.
    settings: horizon, cost and candidate family (:class:`~.mpc_common.MPCSettings`).
    deflection_limits: ``(lo, hi)`` bounds on the spring deflection ``x2 - x1`` for the guard,
        or None (only the env's terminal event makes a candidate infeasible).
    candidates: optional fixed candidate set, an array ``(K, H, 2)`` of action sequences in the
        env's action units; every copy then evaluates exactly these ``K`` plans each decision
        (exhaustive search, no warm start, no refinement).  For tests and small studies.
    seed: seed of the refinement's random perturbations (the oracle is deterministic given it).

    Attributes
    ----------
    stats: ``decisions`` (copies x calls), ``candidate_steps`` (plant intervals simulated),
        ``predict_time`` [s], ``fallbacks`` (decisions without a feasible candidate).
    """

    name = "oracle"

    def __init__(
        self,
        engine: Any,
        settings: MPCSettings | None = None,
        *,
        deflection_limits: tuple[float, float] | None = None,
        candidates: Any = None,
        seed: int = 0,
    ):
        self.engine = engine
        self.settings = MPCSettings() if settings is None else settings
        self.horizon = int(self.settings.horizon)
        if candidates is not None:
            cand = np.asarray(candidates, dtype=np.float64)
            if cand.ndim != 3 or cand.shape[2] != 2 or cand.shape[0] < 1:
                raise ValueError(f"candidates must have shape (K, H, 2), got {cand.shape}")
            self.horizon = cand.shape[1]
            cand = cand.copy()
            cand[..., 0] = np.clip(cand[..., 0], -1.0, 1.0).astype(np.float32)
            cand[..., 1] = np.where(cand[..., 1] >= 0.0, 1.0, -1.0)
            self.candidates = cand
        else:
            self.candidates = None
        if deflection_limits is not None:
            lo, hi = (float(x) for x in deflection_limits)
            if not (lo < 0.0 < hi):
                raise ValueError(f"deflection_limits must be (lo < 0, hi > 0), got {deflection_limits!r}")
            deflection_limits = (lo, hi)
        self.deflection_limits = deflection_limits
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.v_top = float(engine.scales.velocity)
        self.layout = PlanStateLayout(self.horizon)
        self.state_size = self.layout.size
        self.weights = horizon_weights(self.horizon, self.settings.terminal_weight)

        vmap = exact_velocity_map(engine.params)
        self._hold = TabulatedInverse(vmap.controls_for, vmap.v_min, vmap.v_max)
        self.stats = {"decisions": 0, "candidate_steps": 0, "predict_time": 0.0, "fallbacks": 0}

    @classmethod
    def from_engine(cls, engine: Any, **kwargs: Any) -> MPCOracle:
        """Bind to ``engine`` (a :class:`~vibrobot_env.envs.VibroBotEngine`)."""
        return cls(engine, **kwargs)

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> MPCOracle:
        """Bind to the engine behind ``env`` (single env, vector env, SB3 adapter)."""
        return cls(env_core(env), **kwargs)

    # ------------------------------------------------------------------ prediction
    def evaluate(
        self,
        owners: NDArray[np.int64],
        a0: NDArray[np.float64],
        sign: NDArray[np.float64],
        target: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.int64]]:
        """Simulate plans on clones of the engine's copies.

        ``owners`` (K,) are engine copy indices, ``a0`` / ``sign`` (K, H) the plans and
        ``target`` (K,) the target held over the horizon.  Returns the per-interval errors
        ``|v_k - r| / v_top`` (K, H) (0 after a candidate became infeasible), whether each
        candidate stayed feasible over the whole horizon, and how many intervals it stayed
        feasible.  All candidates advance in one parallel compiled call per interval.
        """
        k_count, h = a0.shape
        records = self.engine.records[owners]  # clones (a copy)
        targets = np.zeros((k_count, 1))
        obs = np.zeros((k_count, self.engine.obs.shape[1]), dtype=np.float32)  # the engine's layout
        outputs = records[:, R_OUTPUTS : R_OUTPUTS + N_OUTPUT]
        state = records[:, R_STATE:]
        active = np.ones(k_count, dtype=np.bool_)
        errors = np.zeros((k_count, h))
        steps_ok = np.zeros(k_count, dtype=np.int64)
        actions = np.empty((k_count, 2))
        for j in range(h):
            actions[:, 0] = a0[:, j]
            actions[:, 1] = sign[:, j]
            self.engine.step_records(records, actions, targets, obs, active)
            ok = active & (outputs[:, O_STATUS] == 0) & (outputs[:, O_TERMINAL_EVENT] == TERMINAL_NONE)
            if self.deflection_limits is not None:
                ok &= self.within_limits(state)
            errors[:, j] = np.where(ok, np.abs(outputs[:, O_MEAN_VELOCITY] - target), 0.0)
            steps_ok += ok
            self.stats["candidate_steps"] += int(active.sum())
            active = ok
        return errors / self.v_top, active, steps_ok

    def within_limits(self, states: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Deflection guard on plant states (rows): the envelope of ``x2 - x1`` within limits."""
        lo, hi = self.deflection_limits
        d = states[:, X2] - states[:, X1]
        dv = states[:, V2] - states[:, V1]
        envelope = np.sqrt(d * d + (dv / SPRING_FREQUENCY) ** 2)
        return (envelope <= hi) & (-envelope >= lo)

    def score(
        self,
        owners: NDArray[np.int64],
        a0: NDArray[np.float64],
        sign: NDArray[np.float64],
        target: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        """Cost of plans (see :mod:`.mpc_common`); an infeasible plan scores
        ``INFEASIBLE_PENALTY`` per infeasible interval on top (never below a feasible one)."""
        errors, feasible, steps_ok = self.evaluate(owners, a0, sign, target)
        cost = plan_cost(errors, self.weights)
        return np.where(feasible, cost, INFEASIBLE_PENALTY * (self.horizon - steps_ok) + cost)

    # ------------------------------------------------------------------ the policy
    def restart(self) -> None:
        """A new rollout: the sampling generator starts again from ``seed``."""
        self.rng = np.random.default_rng(self.seed)

    def _act(self, obs, state, deterministic):
        t0 = time.perf_counter()
        n = obs.shape[0]
        if n != self.engine.n:
            raise ValueError(
                f"the oracle controls {self.engine.n} engine copies; got {n} "
                "observations (row i must belong to engine copy i)"
            )
        lay = self.layout
        target = obs[:, OBS_TARGET_VELOCITY] * self.v_top
        plan_a0, plan_s = state[:, lay.a0], state[:, lay.sign]
        fresh = state[:, PLAN_STARTED] == 0.0
        planned = state[:, PLAN_TARGET]
        changed = fresh | target_changed(target, planned, self.v_top)
        warm_a0, warm_s = shift_plans(plan_a0, plan_s)
        held = np.where(fresh, np.inf, state[:, PLAN_SIGN_HELD])

        def score(owners, a0, sg):
            return self.score(owners, a0, sg, target[owners])

        if self.candidates is not None:
            k_count = self.candidates.shape[0]
            owners = np.repeat(np.arange(n), k_count)
            a0 = np.tile(self.candidates[:, :, 0], (n, 1))
            sg = np.tile(self.candidates[:, :, 1], (n, 1))
            scores = score(owners, a0, sg)
            best = best_per_owner(owners, scores, n)
            best_a0, best_s, best_score = a0[best], sg[best], scores[best]
        else:
            hold_phase, hold_sign = self._hold(target)
            best_a0, best_s, best_score = search_plans(
                score,
                changed,
                fresh,
                warm_a0,
                warm_s,
                hold_phase,
                hold_sign,
                self.settings,
                self.rng,
                last_sign=plan_s[:, 0],
                held=held,
                previous_cost=np.where(fresh, np.inf, state[:, PLAN_COST]),
            )
        self.stats["fallbacks"] += int((best_score >= INFEASIBLE_PENALTY).sum())
        new_state = state.copy()
        new_state[:, PLAN_SIGN_HELD] = np.where(best_s[:, 0] == plan_s[:, 0], held + 1.0, 1.0)
        new_state[:, lay.a0] = best_a0
        new_state[:, lay.sign] = best_s
        new_state[:, PLAN_TARGET] = np.where(changed, target, planned)  # the target of the last re-plan
        new_state[:, PLAN_STARTED] = 1.0
        new_state[:, PLAN_COST] = best_score
        actions = np.stack([best_a0[:, 0], best_s[:, 0]], axis=1)
        self.stats["decisions"] += n
        self.stats["predict_time"] += time.perf_counter() - t0
        return actions, new_state

    def __repr__(self) -> str:
        return (
            f"MPCOracle(n={self.engine.n}, settings={self.settings!r}, "
            f"deflection_limits={self.deflection_limits!r}, seed={self.seed!r})"
        )
