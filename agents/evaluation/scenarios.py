"""Tracking scenarios (constant targets, step changes with reversals, ramps, sinusoids) and
the seed ranges.

Design notes and rationale: docs/agents_design.md, section ``agents/evaluation/scenarios.py``.
"""

from __future__ import annotations

import math

import numpy as np

from agents.evaluation.rollout import Episode
from vibrobot_env.envs.targets import random_step_values

EVAL_SEED = 1_000_000
TUNING_SEED = 2_000_000
BENCHMARK_SEED = 9_000_000
#: The ramps' durations (three rates: the same change of speed in 20, 50 or 100 steps), and
#: the hold before them, in control steps.
RAMP_STEPS = (20, 50, 100)
RAMP_HOLD = 30
#: The sinusoids' periods in control steps (three rates).
SINE_PERIODS = (40, 80, 160)
#: Seeds of the benchmark's perturbation replicates (their observation noise and perturbation).
REPLICATE_SEED = 9_500_000

__all__ = [
    "BENCHMARK_SEED",
    "EVAL_SEED",
    "RAMP_HOLD",
    "RAMP_STEPS",
    "REPLICATE_SEED",
    "SINE_PERIODS",
    "TUNING_SEED",
    "constant_episodes",
    "ramp_episodes",
    "sine_episodes",
    "step_episodes",
]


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


def ramp_episodes(
    n: int,
    seed: int,
    v_range: tuple[float, float],
    steps: int,
    ramp_steps: tuple[int, ...] = RAMP_STEPS,
    hold: int = RAMP_HOLD,
    label: str = "ramp",
) -> list[Episode]:
    """``n`` ramps: hold ``v_a`` for ``hold`` steps, move linearly to ``v_b`` over ``D`` steps,
    hold ``v_b`` to the end.  Episode ``j`` ramps over ``D = ramp_steps[j % len(ramp_steps)]``
    steps (several rates); ``v_a`` and ``v_b`` are drawn from ``default_rng(seed)``, uniform in
    ``v_range`` and at least ``0.3 (v_hi - v_lo)`` apart (so some ramps reverse).  The target
    of step ``k`` of the ramp is ``v_a + (v_b - v_a) (k + 1) / D``.  Episode ``j`` is reset with
    ``seed + j``."""
    lo, hi = float(v_range[0]), float(v_range[1])
    rates = tuple(int(d) for d in ramp_steps)
    if not rates or min(rates) < 1 or hold < 1 or hold + max(rates) >= steps:
        raise ValueError(
            f"ramps need hold >= 1 and hold + ramp_steps < steps: hold {hold}, ramp_steps "
            f"{list(rates)}, steps {steps}"
        )
    rng = np.random.default_rng(seed)
    out = []
    for j in range(n):
        d = rates[j % len(rates)]
        v_a = float(rng.uniform(lo, hi))
        v_b = v_a
        while abs(v_b - v_a) < 0.3 * (hi - lo):
            v_b = float(rng.uniform(lo, hi))
        ramp = v_a + (v_b - v_a) * np.arange(1, d + 1) / d
        targets = np.concatenate([np.full(hold, v_a), ramp, np.full(steps - hold - d, v_b)])
        out.append(Episode(targets.tolist(), seed + j, label=f"{label} {v_a:+.2f} > {v_b:+.2f} in {d}"))
    return out


def sine_episodes(
    n: int,
    seed: int,
    v_range: tuple[float, float],
    steps: int,
    periods: tuple[int, ...] = SINE_PERIODS,
    label: str = "sine",
) -> list[Episode]:
    """``n`` sinusoids ``r_k = c + A sin(2 pi k / P + theta)``.  Episode ``j`` has the period
    ``P = periods[j % len(periods)]`` steps (several rates); the amplitude ``A`` is uniform in
    ``[0.15, 0.5] (v_hi - v_lo)``, the centre ``c`` uniform where ``c +- A`` stays in
    ``v_range``, the phase ``theta`` uniform in [0, 2 pi), all drawn from
    ``default_rng(seed)``.  Episode ``j`` is reset with ``seed + j``."""
    lo, hi = float(v_range[0]), float(v_range[1])
    cycle = tuple(int(p) for p in periods)
    if not cycle or min(cycle) < 2:
        raise ValueError(f"sine periods must be at least 2 steps, got {list(cycle)}")
    rng = np.random.default_rng(seed)
    out = []
    for j in range(n):
        period = cycle[j % len(cycle)]
        amp = float(rng.uniform(0.15, 0.5)) * (hi - lo)
        centre = float(rng.uniform(lo + amp, hi - amp))
        theta = float(rng.uniform(0.0, 2.0 * np.pi))
        # math.sin (the C library's, as the plant's), not numpy's vectorised sin, whose last
        # bit depends on the CPU's instruction set
        targets = [centre + amp * math.sin(2.0 * math.pi * k / period + theta) for k in range(steps)]
        out.append(Episode(targets, seed + j, label=f"{label} {centre:+.2f} +- {amp:.2f}, period {period}"))
    return out
