"""Shared pieces of the two model-predictive controllers (:mod:`.mpc_oracle`, :mod:`.averaged_mpc`).

Plans
-----
A *plan* is a control sequence over the horizon of ``H`` control intervals, stored in the
env's action units: ``a0`` (``(H,)`` floats in [-1, 1], the phase command
``phi0 = (a0 + 1) pi / 2``) and ``sign`` (``(H,)`` of +-1, the detuning sign).  ``a0`` values
are rounded to float32, the precision in which ``predict`` hands actions to the env, so that
a plan evaluated on a cloned plant is bit-identical to what the real plant then does.

Both controllers search the same family of plans (:class:`MPCSettings`):

* **structured** plans, used when the target changes (and at the start of an episode): a
  *prefix* of ``k`` intervals of one boost/brake action (full forcing ``phi0 = pi`` with either
  detuning sign, or ``phi0 = 0``, which excites no spring oscillation and lets friction brake
  the robot), then the *hold* action (a steady-state controller's phase for the target,
  offset by a grid of phase offsets, with its detuning sign);
* **local** variants of the warm start (the previous plan shifted by one interval, its last
  action repeated): the hold phase moved by small offsets from the switch on, the switch one
  interval earlier or later, a nudge of the first action, and "hold at once".

Cost
----
The benchmark's metric over the horizon: ``mean_k |v_k - r| / v_top`` over the predicted
interval mean velocities ``v_k`` of the ``H`` coming intervals, plus ``terminal_weight``
times the last interval's error (a cheap stand-in for what happens after the horizon: a plan
that ends off target is penalised as if it stayed there a few more intervals), divided by
``1 + terminal_weight / H`` so that the cost stays on the metric's scale.  ``r`` is the target
the observation shows for the coming interval, held constant over the horizon: the
controllers get no preview of future target changes (neither does any policy of the env).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.evaluation.rollout import EngineBound, rollout

__all__ = [
    "N_PLAN_COMMON",
    "PLAN_COST",
    "PLAN_SIGN_HELD",
    "PLAN_STARTED",
    "PLAN_TARGET",
    "QUICK_SEARCH",
    "REPLAN_TARGET_CHANGE",
    "CrossEntropySampler",
    "MPCSettings",
    "PlanStateLayout",
    "best_per_owner",
    "cross_entropy_passes",
    "engine_rollout",
    "horizon_weights",
    "local_plans",
    "phase_to_a0",
    "plan_cost",
    "prefix_variants",
    "quick_settings",
    "round_a0",
    "search_plans",
    "shift_plans",
    "sign_dwell_ok",
    "structured_plans",
    "switch_index",
    "target_changed",
]

HALF_PI = 0.5 * math.pi


def phase_to_a0(phase: Any) -> NDArray[np.float64]:
    """Phase command [rad] -> action component 0, clipped to [-1, 1] and rounded to float32."""
    a0 = np.clip(np.asarray(phase, dtype=np.float64) / HALF_PI - 1.0, -1.0, 1.0)
    return a0.astype(np.float32).astype(np.float64)


def round_a0(a0: Any) -> NDArray[np.float64]:
    """``a0`` clipped to [-1, 1] and rounded to float32 (see the module docstring)."""
    return np.clip(np.asarray(a0, dtype=np.float64), -1.0, 1.0).astype(np.float32).astype(np.float64)


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, cost and candidate family of the MPC controllers (see the module docstring).

    Attributes
    ----------
    horizon: control intervals predicted (an interval is ``periods_per_step`` = 5 excitation
        periods; settling from rest takes about 14 intervals).
    terminal_weight: extra weight of the last interval's error.
    prefix_lengths: lengths ``k`` of the boost/brake prefix of the structured plans.
    prefix_actions: ``(phi0, detuning_sign)`` of the prefixes (literal signs).
    hold_offsets: phase offsets [rad] of the hold action around the steady controller's phase.
    local_offsets: phase offsets [rad] of the hold in the local variants of the warm start.
    first_offsets: phase offsets [rad] of the first action in the local variants.
    refine_samples: cross-entropy samples per pass and copy after a target change.
    refine_passes: cross-entropy passes after a target change.
    refine_sigma: initial spread [rad] of the per-interval phase commands.
    refine_elite: elite plans the sampler is refitted to.
    free_intervals: intervals of a sampled plan before its constant hold.
    sign_flip: probability of sampling the other detuning sign than the incumbent's (and the
        floor of the refitted sign probabilities).
    transient_cost: a copy whose warm start costs more than this (units of v_top) is still in
        a transient and gets ``transient_samples`` cross-entropy samples (one pass) on top of
        the local variants.
    transient_samples: see ``transient_cost``.
    steady_cost: a copy whose previous plan cost less than this (units of v_top) and whose
        target is unchanged is settled: it gets only the warm start, its hold moved by
        ``steady_offsets`` and coasting (a quarter of the local variants).
    steady_offsets: see ``steady_cost``.
    min_sign_hold: a plan may change the detuning sign only after the previous sign has been
        held for at least this many intervals (counting the intervals already applied).
        Flipping the sign every interval or two puts the mean rotor speed on the spring's
        resonance sqrt(2) and lets the amplitude grow without bound (the exploit that the
        v1 envelope ends); an MPC whose model misses that growth (the averaged one) would
        otherwise walk into it one decision at a time.  0 or 1: no constraint (the default,
        the oracle's: with an exact model it costs 6 % on the hardest step schedules;
        :class:`~agents.controllers.averaged_mpc.AveragedMPCController` uses 3).
    """

    horizon: int = 16
    terminal_weight: float = 2.0
    prefix_lengths: tuple[int, ...] = (1, 2, 3, 4, 6, 8)
    prefix_actions: tuple[tuple[float, int], ...] = ((math.pi, 1), (math.pi, -1), (0.0, 1))
    hold_offsets: tuple[float, ...] = (0.0, -0.05, 0.05, -0.15, 0.15, -0.35, 0.35)
    local_offsets: tuple[float, ...] = (-0.005, 0.005, -0.02, 0.02, -0.06, 0.06, -0.15, 0.15)
    first_offsets: tuple[float, ...] = (-0.1, 0.1, -0.3, 0.3)
    refine_samples: int = 128
    refine_passes: int = 3
    refine_sigma: float = 0.5
    refine_elite: int = 12
    free_intervals: int = 6
    sign_flip: float = 0.0
    transient_cost: float = 0.03
    transient_samples: int = 32
    min_sign_hold: int = 0
    steady_cost: float = 0.003
    steady_offsets: tuple[float, ...] = (-0.005, 0.005, -0.02, 0.02)

    def __post_init__(self) -> None:
        if int(self.horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {self.horizon!r}")
        if not (math.isfinite(self.terminal_weight) and self.terminal_weight >= 0.0):
            raise ValueError(f"terminal_weight must be finite and >= 0, got {self.terminal_weight!r}")
        if any(int(k) < 1 for k in self.prefix_lengths):
            raise ValueError(f"prefix_lengths must be >= 1, got {self.prefix_lengths!r}")
        if (
            min(self.refine_samples, self.refine_passes, self.refine_sigma, self.transient_samples) < 0
            or not 0.0 <= self.sign_flip <= 0.5
        ):
            raise ValueError(
                "refine_samples, refine_passes, refine_sigma, transient_samples "
                "must be >= 0 and sign_flip in [0, 0.5]"
            )
        if self.refine_elite < 1:
            raise ValueError(f"refine_elite must be >= 1, got {self.refine_elite!r}")


#: The lighter plan search of ``vibrobot benchmark --quick`` (:func:`quick_settings`): one
#: cross-entropy pass of 64 samples after a target change instead of 3 of 128, and 16 samples
#: in a transient instead of 32.  About a third less CPU time on the quick suite for both MPC
#: rows (most of it on the sinusoids, where the target moves enough to re-plan nearly every
#: step), at +2 % (oracle) and +4 % (averaged MPC) overall error there.
QUICK_SEARCH = {"refine_passes": 1, "refine_samples": 64, "transient_samples": 16}


def quick_settings(settings: MPCSettings) -> MPCSettings:
    """``settings`` with the lighter search :data:`QUICK_SEARCH`."""
    from dataclasses import replace

    return replace(settings, **QUICK_SEARCH)


#: The common slots of the carried state (see the module docstring), then their number.
PLAN_TARGET, PLAN_STARTED, PLAN_SIGN_HELD, PLAN_COST = range(4)
N_PLAN_COMMON = 4


@dataclass(frozen=True)
class PlanStateLayout:
    """Columns of the carried state: the ``N_PLAN_COMMON`` common slots, ``n_own`` slots of
    the controller (columns ``N_PLAN_COMMON ...``), then the plan (``H`` phases, ``H`` signs)."""

    horizon: int
    n_own: int = 0

    @property
    def size(self) -> int:
        """Length of a state row."""
        return N_PLAN_COMMON + self.n_own + 2 * self.horizon

    @property
    def a0(self) -> slice:
        """Columns of the plan's phases ``a0``."""
        start = N_PLAN_COMMON + self.n_own
        return slice(start, start + self.horizon)

    @property
    def sign(self) -> slice:
        """Columns of the plan's detuning signs."""
        start = N_PLAN_COMMON + self.n_own + self.horizon
        return slice(start, start + self.horizon)


def horizon_weights(horizon: int, terminal_weight: float) -> NDArray[np.float64]:
    """Weights of the per-interval errors in the cost (they sum to 1)."""
    w = np.ones(int(horizon))
    w[-1] += terminal_weight
    return w / w.sum()


def plan_cost(errors: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cost of plans from their per-interval errors ``(K, H)`` (``|v_k - r| / v_top``)."""
    return errors @ weights


def shift_plans(
    a0: NDArray[np.float64], sign: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Plans ``(N, H)`` shifted by one interval, the last action repeated (the warm start)."""
    a0s = np.concatenate([a0[:, 1:], a0[:, -1:]], axis=1)
    ss = np.concatenate([sign[:, 1:], sign[:, -1:]], axis=1)
    return a0s, ss


def switch_index(a0: NDArray[np.float64], sign: NDArray[np.float64]) -> int:
    """First interval from which a plan ``(H,)`` holds its last action to the end."""
    h = a0.size
    m = h - 1
    while m > 0 and a0[m - 1] == a0[-1] and sign[m - 1] == sign[-1]:
        m -= 1
    return m


def structured_plans(
    hold_phase: float, hold_sign: float, settings: MPCSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Structured plans ``(K, H)`` for one copy: prefix of a boost/brake action, then the hold
    (``hold_phase`` + each of ``settings.hold_offsets``, sign ``hold_sign``)."""
    h = settings.horizon
    holds = phase_to_a0(hold_phase + np.asarray(settings.hold_offsets, dtype=np.float64))
    a0_rows, sign_rows = [], []
    for ha in holds:
        a0_rows.append(np.full(h, ha))
        sign_rows.append(np.full(h, float(hold_sign)))
        for phase, psign in settings.prefix_actions:
            pa = float(phase_to_a0(phase))
            for k in settings.prefix_lengths:
                k = min(int(k), h)
                row = np.full(h, ha)
                row[:k] = pa
                srow = np.full(h, float(hold_sign))
                srow[:k] = float(psign)
                a0_rows.append(row)
                sign_rows.append(srow)
    a0 = np.array(a0_rows)
    sign = np.array(sign_rows)
    # drop duplicates (a prefix as long as the horizon repeats for every hold)
    _, keep = np.unique(np.concatenate([a0, sign], axis=1), axis=0, return_index=True)
    keep.sort()
    return a0[keep], sign[keep]


def local_plans(
    a0: NDArray[np.float64], sign: NDArray[np.float64], settings: MPCSettings, settled: bool = False
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local variants ``(K, H)`` of one warm-start plan ``(H,)``; row 0 is the plan itself.
    ``settled``: only the hold offsets ``settings.steady_offsets``."""
    h = a0.size
    m = switch_index(a0, sign)
    rows_a, rows_s = [a0.copy()], [sign.copy()]
    offsets = settings.steady_offsets if settled else settings.local_offsets
    for d in np.asarray(offsets, dtype=np.float64) / HALF_PI:
        ra = a0.copy()
        ra[m:] = round_a0(a0[m:] + d)
        rows_a.append(ra)
        rows_s.append(sign.copy())
    if settled:
        return np.array(rows_a), np.array(rows_s)
    if m > 0:
        # switch one interval earlier / later, and hold at once
        ra, rs = a0.copy(), sign.copy()
        ra[m - 1], rs[m - 1] = a0[m], sign[m]
        rows_a.append(ra)
        rows_s.append(rs)
        if m < h - 1:
            ra, rs = a0.copy(), sign.copy()
            ra[m], rs[m] = a0[m - 1], sign[m - 1]
            rows_a.append(ra)
            rows_s.append(rs)
        rows_a.append(np.full(h, a0[-1]))
        rows_s.append(np.full(h, sign[-1]))
    for d in np.asarray(settings.first_offsets, dtype=np.float64) / HALF_PI:
        ra = a0.copy()
        ra[0] = round_a0(a0[0] + d)
        rows_a.append(ra)
        rows_s.append(sign.copy())
    return np.array(rows_a), np.array(rows_s)


def prefix_variants(
    a0: NDArray[np.float64], sign: NDArray[np.float64], settings: MPCSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Variants of a plan ``(H,)`` whose first one or two intervals are replaced by each prefix
    action: a second segment before the plan's own prefix (e.g. brake, then boost the other
    way, then hold)."""
    rows_a, rows_s = [], []
    for phase, psign in settings.prefix_actions:
        pa = float(phase_to_a0(phase))
        for j in (1, 2):
            ra, rs = a0.copy(), sign.copy()
            ra[:j], rs[:j] = pa, float(psign)
            rows_a.append(ra)
            rows_s.append(rs)
    return np.array(rows_a), np.array(rows_s)


@dataclass
class CrossEntropySampler:
    """Cross-entropy search over plans of one copy.

    A sampled plan has ``free`` free intervals and then holds one action to the end of the
    horizon (the structure of the local variants, which need a constant tail).  Each of the
    ``free + 1`` knots has a Gaussian phase command (mean, std in action units) and a
    Bernoulli detuning sign, refitted to the elite samples of every pass.  The sampler starts
    at the incumbent plan with std ``sigma`` [rad] and probability ``1 - flip`` for the
    incumbent's signs.
    """

    mean: NDArray[np.float64]
    std: NDArray[np.float64]
    p_plus: NDArray[np.float64]
    horizon: int

    @classmethod
    def around(
        cls, a0: NDArray[np.float64], sign: NDArray[np.float64], free: int, sigma: float, flip: float
    ) -> CrossEntropySampler:
        h = a0.size
        free = min(int(free), h - 1)
        knots_a = np.concatenate([a0[:free], a0[-1:]])
        knots_s = np.concatenate([sign[:free], sign[-1:]])
        return cls(knots_a, np.full(free + 1, sigma / HALF_PI), np.where(knots_s > 0.0, 1.0 - flip, flip), h)

    def expand(self, knots: NDArray[np.float64]) -> NDArray[np.float64]:
        """Knot values ``(S, free + 1)`` -> plans ``(S, H)`` (the last knot held)."""
        idx = np.minimum(np.arange(self.horizon), knots.shape[1] - 1)
        return knots[:, idx]

    def sample(self, count: int, rng: np.random.Generator) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        k = self.mean.size
        a0 = round_a0(self.mean + self.std * rng.normal(size=(count, k)))
        sign = np.where(rng.uniform(size=(count, k)) < self.p_plus, 1.0, -1.0)
        return self.expand(a0), self.expand(sign)

    def refit(self, a0: NDArray[np.float64], sign: NDArray[np.float64], min_std: float, flip: float) -> None:
        """Refit to elite plans ``(E, H)`` (read at the knots)."""
        k = self.mean.size
        cols = np.concatenate([np.arange(k - 1), [self.horizon - 1]])
        self.mean = a0[:, cols].mean(axis=0)
        self.std = np.maximum(a0[:, cols].std(axis=0), min_std / HALF_PI)
        self.p_plus = np.clip((sign[:, cols] > 0.0).mean(axis=0), flip, 1.0 - flip)


# ----------------------------------------------------------------------------- rollouts
def engine_rollout(
    policy_for_engine: Any,
    episodes: list[Any],
    config: dict[str, Any] | None = None,
    steps: int | None = None,
    deterministic: bool = True,
) -> tuple[Any, dict[str, NDArray[np.float64]]]:
    """:func:`agents.evaluation.rollout.rollout` of the policy ``policy_for_engine(engine)``
    builds for the rollout's engine (:class:`~agents.evaluation.rollout.EngineBound`), with
    per-episode envelope diagnostics: ``max_deflection`` (largest ``|x2 - x1|`` at interval
    ends), ``max_envelope`` (largest ``sqrt(d^2 + (d'/sqrt 2)^2)`` there, ``d = x2 - x1``) and
    ``terminal_events`` (1 if the episode ended at the envelope)."""
    ro = rollout(
        EngineBound(policy_for_engine, repr(policy_for_engine)), episodes, config, steps, deterministic
    )
    d, dv = ro.deflection, ro.deflection_rate
    diag = {
        "max_deflection": np.abs(d).max(axis=1),
        "max_envelope": np.sqrt(d * d + 0.5 * dv * dv).max(axis=1),
        "terminal_events": (ro.terminal_event != 0).astype(np.float64),
    }
    return ro, diag


def best_per_owner(owners: NDArray[np.int64], scores: NDArray[np.float64], n: int) -> NDArray[np.int64]:
    """Row index of the lowest score of each owner ``0..n-1`` (the first row on ties)."""
    order = np.lexsort((np.arange(scores.size), scores, owners))
    first = np.ones(order.size, dtype=np.bool_)
    first[1:] = owners[order[1:]] != owners[order[:-1]]
    best = np.full(n, -1, dtype=np.int64)
    best[owners[order[first]]] = order[first]
    return best


def _stack(blocks: list[tuple[int, NDArray[np.float64], NDArray[np.float64]]]):
    owners = np.concatenate([np.full(a.shape[0], i) for i, a, _ in blocks])
    return owners, np.vstack([a for _, a, _ in blocks]), np.vstack([s for _, _, s in blocks])


def cross_entropy_passes(
    score: Any,
    copies: NDArray[np.int64],
    passes: int,
    samples: int,
    best_a0: NDArray[np.float64],
    best_s: NDArray[np.float64],
    best_score: NDArray[np.float64],
    settings: MPCSettings,
    rng: np.random.Generator,
) -> None:
    """Cross-entropy passes around the incumbents of ``copies`` (arrays updated in place).

    ``score(owners, a0, sign)`` returns the cost of plans ``(K, H)`` of the given copies.  The
    first pass also tries :func:`prefix_variants` of each incumbent.
    """
    st = settings
    samplers = {
        int(i): CrossEntropySampler.around(
            best_a0[i], best_s[i], st.free_intervals, st.refine_sigma, st.sign_flip
        )
        for i in copies
    }
    for p in range(int(passes)):
        blocks = []
        for i, sampler in samplers.items():
            a, s = sampler.sample(int(samples), rng)
            if p == 0:
                va, vs = prefix_variants(best_a0[i], best_s[i], st)
                a, s = np.vstack([va, a]), np.vstack([vs, s])
            blocks.append((i, a, s))
        owners, a0, sg = _stack(blocks)
        scores = score(owners, a0, sg)
        start = 0
        for i, a, _ in blocks:
            lo, hi = start, start + a.shape[0]
            start = hi
            order = lo + np.argsort(scores[lo:hi], kind="stable")
            j = order[0]
            if scores[j] < best_score[i]:
                best_a0[i], best_s[i], best_score[i] = a0[j], sg[j], scores[j]
            elite = order[: st.refine_elite]
            samplers[i].refit(a0[elite], sg[elite], 0.01, st.sign_flip)


def sign_dwell_ok(
    sign: NDArray[np.float64], last_sign: NDArray[np.float64], held: NDArray[np.float64], min_hold: int
) -> NDArray[np.bool_]:
    """Whether plans ``sign`` ``(K, H)`` respect the sign dwell: every change of sign comes
    after at least ``min_hold`` intervals of the previous sign.  ``last_sign`` (K,) is the
    sign applied last and ``held`` (K,) for how many intervals it has been applied."""
    ok = np.ones(sign.shape[0], dtype=np.bool_)
    run = np.asarray(held, dtype=np.float64).copy()
    prev = np.asarray(last_sign, dtype=np.float64)
    for j in range(sign.shape[1]):
        change = sign[:, j] != prev
        ok &= ~change | (run >= min_hold)
        run = np.where(change, 1.0, run + 1.0)
        prev = sign[:, j]
    return ok


#: Score added to a plan that breaks the sign dwell (a hard constraint: it loses to every plan
#: that keeps it, whatever else they cost).
DWELL_PENALTY = 1e9


#: Re-plan threshold: a copy re-plans from the structured plans (boost, brake, hold) when its
#: target has moved by more than this, in units of v_top, from the target of its last
#: re-plan; a smaller move (a ramp or a sinusoid moves the target a little every step) is
#: tracked by the warm start's local search.  The suite's step changes are all larger
#: (>= 0.25 v_top), so on piecewise-constant targets this is the old rule "any change".
REPLAN_TARGET_CHANGE = 0.1


def target_changed(
    target: NDArray[np.float64], planned: NDArray[np.float64], v_top: float
) -> NDArray[np.bool_]:
    """Copies whose ``target`` has moved more than :data:`REPLAN_TARGET_CHANGE` ``v_top`` from
    ``planned``, the target of their last re-plan."""
    return np.abs(target - planned) > REPLAN_TARGET_CHANGE * v_top


def search_plans(
    score: Any,
    changed: NDArray[np.bool_],
    fresh: NDArray[np.bool_],
    warm_a0: NDArray[np.float64],
    warm_s: NDArray[np.float64],
    hold_phase: NDArray[np.float64],
    hold_sign: NDArray[np.float64],
    settings: MPCSettings,
    rng: np.random.Generator,
    last_sign: NDArray[np.float64] | None = None,
    held: NDArray[np.float64] | None = None,
    previous_cost: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One decision of the plan search for ``n`` copies; returns the best plans and scores.

    Copies whose target ``changed`` get the structured plans around ``hold_phase`` /
    ``hold_sign`` (plus the warm start unless ``fresh``), then ``refine_passes``
    cross-entropy passes; the others get the local variants of their warm start, and one
    pass of ``transient_samples`` samples if the best of those still costs more than
    ``transient_cost``.  ``score(owners, a0, sign)`` is the controller's cost of plans.
    With ``last_sign`` and ``held`` (see :func:`sign_dwell_ok`; ``held`` = inf for a fresh
    episode) a plan that breaks ``settings.min_sign_hold`` scores :data:`DWELL_PENALTY` more.
    ``previous_cost`` (the best score of each copy's previous decision) marks settled copies
    (``settings.steady_cost``), which get the small local set.
    """
    n = changed.size
    st = settings
    if last_sign is not None and st.min_sign_hold > 1:
        model_score = score

        def score(owners, a0, sg):
            ok = sign_dwell_ok(sg, last_sign[owners], held[owners], st.min_sign_hold)
            return model_score(owners, a0, sg) + np.where(ok, 0.0, DWELL_PENALTY)

    blocks = []
    for i in range(n):
        if changed[i]:
            a, s = structured_plans(float(hold_phase[i]), float(hold_sign[i]), st)
            if not fresh[i]:
                a, s = np.vstack([warm_a0[i], a]), np.vstack([warm_s[i], s])
        else:
            settled = previous_cost is not None and previous_cost[i] < st.steady_cost
            a, s = local_plans(warm_a0[i], warm_s[i], st, settled)
        # coasting (phi0 = 0 pumps no spring oscillation): a plan that keeps the spring's
        # amplitude decaying, so that an envelope guard always has a feasible candidate
        coast_sign = hold_sign[i] if fresh[i] else warm_s[i, 0]
        a = np.vstack([a, np.full((1, a.shape[1]), -1.0)])
        s = np.vstack([s, np.full((1, a.shape[1]), float(coast_sign))])
        blocks.append((i, a, s))
    owners, a0, sg = _stack(blocks)
    scores = score(owners, a0, sg)
    best = best_per_owner(owners, scores, n)
    best_a0, best_s, best_score = a0[best].copy(), sg[best].copy(), scores[best].copy()
    copies = np.flatnonzero(changed)
    if copies.size and st.refine_samples > 0 and st.refine_passes > 0:
        cross_entropy_passes(
            score, copies, st.refine_passes, st.refine_samples, best_a0, best_s, best_score, st, rng
        )
    copies = np.flatnonzero(~changed & (best_score > st.transient_cost))
    if copies.size and st.transient_samples > 0:
        cross_entropy_passes(score, copies, 1, st.transient_samples, best_a0, best_s, best_score, st, rng)
    return best_a0, best_s, best_score
