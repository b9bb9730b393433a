"""Tracking scenarios (constant targets, step changes with reversals) and the seed ranges.

Seed ranges are disjoint so that nothing is tuned or trained on the benchmark:

=========================  ==================  =================================================
use                        seeds               where
=========================  ==================  =================================================
PPO training               ``seed + i``        ``vibrobot train --seed`` (default 0), i < n_envs
PPO evaluation callback    1_000_000 + i       :data:`EVAL_SEED`
feedback tuning            2_000_000 + i       :data:`TUNING_SEED`, :mod:`agents.controllers.tuning`
benchmark suite            9_000_000 + i       :data:`BENCHMARK_SEED`, :mod:`agents.evaluation.suite`
=========================  ==================  =================================================

(An env copy seeded with ``s`` draws all its episodes from one generator seeded with ``s``,
so training with seeds 0..n_envs-1 never sees a benchmark episode.)
"""

from __future__ import annotations

import numpy as np

from agents.evaluation.rollout import Episode
from vibrobot_env.envs.targets import random_step_values

EVAL_SEED = 1_000_000
TUNING_SEED = 2_000_000
BENCHMARK_SEED = 9_000_000

__all__ = ["BENCHMARK_SEED", "EVAL_SEED", "TUNING_SEED", "constant_episodes", "step_episodes"]


def constant_episodes(targets, seed: int, label: str = "constant") -> list[Episode]:
    """One episode per constant target; episode ``j`` is reset with ``seed + j``."""
    return [Episode(float(v), seed + j, label=f"{label} {float(v):+.2f}") for j, v in enumerate(targets)]


def step_episodes(
    n: int,
    seed: int,
    v_range: tuple[float, float],
    steps: int,
    n_changes: int = 3,
    reversal_probability: float = 0.5,
    min_hold: int | None = None,
    fixed: list[list[float]] | None = None,
    label: str = "steps",
) -> list[Episode]:
    """``n`` piecewise-constant schedules of ``n_changes + 1`` equal holds.

    The first ``len(fixed)`` schedules are the given value lists (e.g. full speed forwards ->
    full speed backwards); the others are drawn from ``default_rng(seed)``: a uniform first
    target in ``v_range``, then at each change the direction flips with
    ``reversal_probability`` and the new value is uniform on that side of 0 (at least
    ``0.15 (v_hi - v_lo)`` away from the previous value, so that every change is a real step).
    Episode ``j`` is reset with ``seed + j``.
    """
    lo, hi = float(v_range[0]), float(v_range[1])
    hold = steps // (n_changes + 1) if min_hold is None else int(min_hold)
    if hold < 1:
        raise ValueError(f"{steps} steps cannot hold {n_changes + 1} targets")
    rng = np.random.default_rng(seed)
    gap = 0.15 * (hi - lo)
    out = []
    fixed = list(fixed or [])
    for j in range(n):
        if j < len(fixed):
            values = [float(x) for x in fixed[j]]
        else:
            values = random_step_values(rng, n_changes + 1, lo, hi, reversal_probability, min_gap=gap)
        sched = [(k * hold, v) for k, v in enumerate(values)]
        out.append(Episode(sched, seed + j, label=f"{label} " + " > ".join(f"{v:+.2f}" for v in values)))
    return out
