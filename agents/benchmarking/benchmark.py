"""The tracking benchmark: every policy on a fixed, seeded suite of scenarios on the exact plant.

Suite
-----
A suite (:mod:`agents.benchmarking.suite`: ``configs/benchmark/*.yaml``;
:func:`~agents.benchmarking.suite.full_suite` is ``vibrobot benchmark``'s, its first four groups
:func:`~agents.benchmarking.suite.default_suite`, the RL study's) is a list of *groups*; each
group runs ``n_episodes`` episodes of ``steps`` control intervals, all at once in one batched
:class:`~vibrobot_env.envs.VibroBotEngine`:

* ``kind: constant`` -- one constant target per episode, evenly spaced over the reachable
  range ``range_fraction * [v_min, v_max]`` of the nominal exact map (both directions),
  starting from rest;
* ``kind: steps`` -- piecewise-constant targets with ``n_changes`` changes in equal holds,
  including reversals (:func:`agents.evaluation.scenarios.step_episodes`); ``fixed: true`` puts four
  hand-picked schedules first (full speed forwards <-> backwards, accelerations and
  decelerations without reversal);
* ``kind: ramp`` -- hold, a linear ramp over 20, 50 or 100 steps (three rates), hold
  (:func:`agents.evaluation.scenarios.ramp_episodes`);
* ``kind: sine`` -- sinusoidal targets with periods of 40, 80 or 160 steps (three rates)
  (:func:`agents.evaluation.scenarios.sine_episodes`);
* ``env_config`` (a YAML path, relative to the suite file) / ``env`` (inline overrides) set
  the plant: the nominal prototype by default, ``domain_randomized`` (shipped in
  ``configs/env/``), where every episode's eps, alpha, beta, delta are drawn from the
  episode's seed (and observation noise is added), or ``out_of_distribution``, whose plants
  lie outside that randomisation box in all four parameters.

Episode ``j`` of a group is reset with ``seed = BENCHMARK_SEED + seed_offset + j``
(:data:`agents.evaluation.scenarios.BENCHMARK_SEED` = 9_000_000; PPO training, its evaluation callback
and the feedback tuning use disjoint seeds), so the suite is identical for every policy and
every run.

Metrics (per episode, then averaged over a group's episodes)
-----------------------------------------------------------
With ``e_k = |v_k - r_k| / v_top`` (``v_k`` the interval's mean velocity, ``r_k`` its
target, ``v_top`` the env's top steady speed of the nominal plant):

* ``mean_abs_error``: mean of ``e_k`` over all steps (the headline number; it includes the
  transients after every target change, and the start from rest);
* ``steady_state_error``: mean of ``e_k`` over the last ``steady_window`` steps (at most a
  third) of every constant-target segment of at least ``steady_window`` steps, averaged
  over segments (undefined, null, for a group without such segments: sinusoids);
* ``settling_time``: time (dimensionless) from a target change to the start of the final run
  of steps with ``e_k <= settle_band``, averaged over those segments; a segment that ends
  outside the band counts with its full duration (so it is a lower bound) -- see
  ``settled_fraction``, the fraction of segments that did settle;
* ``control_changes``: number of steps whose command differs from the previous step's (phase
  command by more than ``phase_change_tol`` rad, or another detuning sign); ``sign_changes``
  counts the detuning-sign flips alone;
* ``collisions``: episodes that ended at the spring envelope of VibroBot-v1 (the bodies met,
  or the spring left its linear range), a count per group and over the suite.  Such an
  episode is not integrated past the contact; each step it lost is scored as standing still
  (``v_k = 0``, so ``e_k = |r_k| / v_top``), never better than standing still would have been;
* ``max_deflection``: the largest spring deflection ``|x2 - x1|`` (units of l) at the end of
  any interval, the largest over a group and over the suite.

``overall`` is the unweighted mean of a metric over the groups that define it (the sum of
``collisions``, the largest ``max_deflection``); ``ratio_to_averaged`` divides a policy's
``mean_abs_error`` by :class:`~agents.controllers.AveragedModelController`'s,
``ratio_to_oracle`` (when the oracle ran) by :class:`~agents.controllers.mpc_oracle.MPCOracle`'s.

Spread and intervals (``statistics``, ``comparisons``)
------------------------------------------------------
The plant is chaotic under switching control: a last-bit change of one action (another CPU's
rounding) moves an episode's error by up to a few per cent.  So the benchmark measures what
it can resolve:

* **Perturbation replicates.**  With ``replicates = K``, every episode runs K times.
  Replicate 0 is the suite as it is (the metrics above are replicate 0's).  Replicate
  ``k >= 1`` keeps the targets and the plant, starts with the spring deflected by
  ``+-PERTURBATION`` = 1e-6 l (30 nm at the prototype) and draws its observation noise from
  the seed ``REPLICATE_SEED + 100_000 k + seed_offset + j`` (:func:`replicate_episodes`).
  ``statistics[p]["replicates"][g]`` holds each replicate's mean |e| and the standard
  error the perturbation leaves on replicate 0's value (pooled over episodes).
* **Intervals.**  ``statistics[p]["mean_abs_error_ci"][g]``: the 95 % stratified-bootstrap
  CI of the group's (and the overall) mean |e| over its episodes, with the study's rliable
  resampling (:func:`agents.benchmarking.statistics.stratified_mean_interval`; strata = groups).
* **Paired comparisons.**  ``comparisons[p][ref][g]``: the mean over episodes of the
  per-episode difference ``e(p) - e(ref)`` for ``ref`` in :data:`REFERENCES` (the feedback
  and the averaged controller), its bootstrap CI and a verdict: ``lower`` / ``higher`` when
  the CI excludes 0, else ``tie``.
* **Collisions** as a rate per 1000 episodes over all replicates, with the exact binomial
  (Clopper-Pearson) 95 % CI (``statistics[p]["collision_rate"]``).
* **Reproducibility.**  :func:`compare_results` checks a fresh run against a committed one:
  bit for bit for rows whose arithmetic is the same on every CPU, within
  :func:`resolvable_tolerance` (``TOLERANCE_SIGMAS`` replicate standard errors) for the others.

Worker processes
----------------
``run_benchmark(..., workers=N)`` (``vibrobot benchmark --workers``, default there: the usable
CPUs) runs the rollouts in N spawned processes.  Every rollout resets its episodes from their
seeds, so where a run happens changes nothing: the results are the serial ones bit for bit
(``tests/test_benchmark.py``).  A policy whose rollouts are independent of each other
(:func:`independent_rollouts`: the MPC rows, the feedback rows) is split into one job per
replicate and group; any other (``RandomPolicy`` draws from one generator across its
rollouts) runs as one job in the serial order.  The jobs go out longest first (the MPC
rows').  Nothing is configured in the workers: each engine steps on its own threads as in
the serial run.  A script that calls ``run_benchmark`` with ``workers > 1`` needs the usual
``if __name__ == "__main__":`` guard of ``multiprocessing``'s spawn start method.

JSON output (``schema_version`` 3)
---------------------------------
::

    {
      "schema": "vibrobot-benchmark", "schema_version": 3,
      "created": ISO time, "command": str, "wall_time_s": float,
      "suite": {"name": str, "source": path or null, "v_top": float, "v_range": [lo, hi],
                "range_fraction": float, "settle_band": float, "steady_window": int,
                "phase_change_tol": float, "seed_base": int,
                "groups": [{"name", "kind", "description", "plant": "nominal" | "randomized",
                            "n_episodes", "steps", "seed_offset", "env_overrides"}]},
      "replicates": {"k", "perturbation", "perturbation_unit", "seed_base", "confidence",
                     "bootstrap_reps", "bootstrap_seed"},
      "policies": {name: {"description": str, "wall_time_s": float}},
      "results": {policy: {group or "overall": {"mean_abs_error", "steady_state_error",
                                                 "settling_time", "settled_fraction",
                                                 "control_changes", "sign_changes",
                                                 "collisions", "max_deflection",
                                                 "n_episodes"}}},
      "statistics": {policy: {"mean_abs_error_ci": {group or "overall": [lo, hi]},
                              "replicates": {group or "overall": {"mean_abs_error": [K],
                                             "standard_error", "collisions": [K]}},
                              "collision_rate": {"collisions", "episodes", "per_1000",
                                                 "ci": [lo, hi]}}},
      "comparisons": {policy: {reference: {group or "overall": {"difference", "ci": [lo, hi],
                                                                "verdict"}}}},
      "ratio_to_averaged": {policy: {group or "overall": float}},
      "targets": {"ppo": {"max_ratio": 0.6, "ratio": float | null, "met": bool | null},
                  "feedback": {"max_ratio": 0.5, "ratio": float | null, "met": bool | null}},
      "episodes": {policy: {group: {"label": [str], "mean_abs_error": [float],
                                    "params": [{"eps", "alpha", "beta", "delta"}]}}}
    }

:data:`agents.benchmarking.schema.JSON_SCHEMA` is the same as a JSON Schema document, checked
with ``jsonschema`` by :func:`~agents.benchmarking.schema.validate_results` on every run.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any

import numpy as np

from agents.benchmarking.schema import METRIC_AGGREGATES, METRICS, SCHEMA_VERSION, validate_results
from agents.benchmarking.statistics import stratified_mean_interval
from agents.benchmarking.suite import Group, Suite, full_suite
from agents.controllers.base import BasePolicy
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import EngineBound, Episode, Rollout, rollout, with_policy_overrides
from agents.evaluation.scenarios import REPLICATE_SEED
from vibrobot_env.envs import VibroBotEngine

__all__ = [
    "METRICS",
    "PERTURBATION",
    "REFERENCES",
    "TARGETS",
    "TOLERANCE_SIGMAS",
    "compare_results",
    "independent_rollouts",
    "ratios_to",
    "replicate_episodes",
    "resolvable_tolerance",
    "run_benchmark",
    "usable_cpus",
    "velocity_range",
]

#: The project's targets: policy -> largest allowed mean_abs_error ratio to the averaged model.
TARGETS = {"ppo": 0.6, "feedback": 0.5}
#: The rows every policy is compared with, episode by episode (``comparisons``).
REFERENCES = ("feedback", "averaged")
#: The initial spring deflection of a perturbation replicate, in units of l (1e-6 l = 30 nm at
#: the prototype's l = 3 cm): large enough to move a float32 action by its last bit, as a
#: different CPU does, small against every physical scale of the plant.
PERTURBATION = 1e-6
#: A fresh run of a row that is not bit-reproducible across CPUs must lie within this many
#: replicate standard errors of the committed run (:func:`resolvable_tolerance`).
TOLERANCE_SIGMAS = 6.0
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0


def velocity_range(suite: Suite) -> tuple[float, tuple[float, float]]:
    """``(v_top, (v_lo, v_hi))`` of the suite: the nominal plant's top speed and the target
    range ``range_fraction * [v_min, v_max]`` of its exact map."""

    core = VibroBotEngine(1, None)
    sc = core.scales
    return float(sc.velocity), (suite.range_fraction * sc.v_min, suite.range_fraction * sc.v_max)


def replicate_episodes(episodes: list[Episode], params: list[Any], group: Group, k: int) -> list[Episode]:
    """Replicate ``k`` (>= 1) of a group's episodes: the same targets and plant (``params``,
    the plants replicate 0 drew), the observation noise from the seed ``REPLICATE_SEED +
    100_000 k + seed_offset + j``, and the initial deflection ``x2 - x1 = +-PERTURBATION``
    (times a factor uniform in [0.5, 1], drawn from that seed; the centre stays at 0)."""
    out = []
    for j, (ep, prm) in enumerate(zip(episodes, params, strict=True)):
        seed = REPLICATE_SEED + 100_000 * k + group.seed_offset + j
        rng = np.random.default_rng([seed, 1])
        deflection = PERTURBATION * float(rng.uniform(0.5, 1.0)) * float(rng.choice([-1.0, 1.0]))
        state = (-0.5 * deflection, 0.5 * deflection, 0.0, 0.0, 0.0, 0.0)
        out.append(Episode(ep.schedule, seed, params=prm, label=ep.label, state=state))
    return out


def _run_group(
    policy: Any, group: Group, episodes: list[Episode], suite: Suite
) -> tuple[dict[str, Any], Rollout]:
    """One rollout of ``policy`` on ``episodes`` of ``group``: (per-episode metrics, rollout)."""
    ro = rollout(policy, episodes, group.config, steps=group.steps)
    return tracking_metrics(ro, suite.settle_band, suite.steady_window, suite.phase_change_tol), ro


def _run_policy(
    policy: Any,
    groups: list[tuple[Group, list[Episode]]],
    suite: Suite,
    progress: Any,
    name: str,
    replicates: int,
) -> tuple[dict[str, Rollout], dict[str, list[dict[str, Any]]]]:
    """One policy on every group, in the serial order: (rollouts of replicate 0, per-episode
    metrics of every replicate per group)."""
    rollouts: dict[str, Rollout] = {}
    per_replicate: dict[str, list[dict[str, Any]]] = {}
    # replicate 0 of every group first, in the suite's order, then the replicates: a policy
    # that draws from one generator across rollouts (RandomPolicy) sees the suite's episodes
    # in the same order with or without replicates
    for k in range(replicates):
        for group, episodes in groups:
            if progress is not None:
                progress(name, group.name if k == 0 else f"{group.name}, replicate {k}")
            eps = episodes if k == 0 else replicate_episodes(episodes, rollouts[group.name].params, group, k)
            metrics, ro = _run_group(policy, group, eps, suite)
            per_replicate.setdefault(group.name, []).append(metrics)
            if k == 0:
                rollouts[group.name] = ro
    return rollouts, per_replicate


def _policy_results(
    groups: list[tuple[Group, list[Episode]]],
    suite: Suite,
    rollouts: dict[str, Rollout],
    per_replicate: dict[str, list[dict[str, Any]]],
) -> tuple[dict[str, Any], dict[str, Any]]:
    """One policy's metrics per group + overall (replicate 0's) and its episode records."""
    results: dict[str, Any] = {}
    episodes_out: dict[str, Any] = {}
    for group, episodes in groups:
        reps = per_replicate[group.name]
        m = reps[0]
        res: dict[str, Any] = {k: _aggregate(k, m[k]) for k in METRICS}
        res["n_episodes"] = len(episodes)
        results[group.name] = res
        ro = rollouts[group.name]
        episodes_out[group.name] = {
            "label": [e.label for e in episodes],
            "mean_abs_error": [float(x) for x in m["mean_abs_error"]],
            "params": [{"eps": p.eps, "alpha": p.alpha, "beta": p.beta, "delta": p.delta} for p in ro.params],
        }
    results["overall"] = {k: _aggregate(k, [results[g.name][k] for g in suite.groups]) for k in METRICS}
    results["overall"]["n_episodes"] = sum(len(e) for _, e in groups)
    return results, episodes_out


# ------------------------------------------------------------------------ worker processes
def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def independent_rollouts(policy: Any) -> bool:
    """Whether each rollout of ``policy`` is independent of the rollouts it ran before, so
    that its runs may go to different processes in any order: an
    :class:`~agents.evaluation.rollout.EngineBound` (a fresh policy per rollout, e.g. the
    oracle), or a :class:`~agents.controllers.base.BasePolicy` that carries a state (its
    ``restart`` starts every rollout afresh, re-seeding its generator; the averaged MPC).
    Any other policy (one that draws from one generator across rollouts, such as
    :class:`~agents.controllers.RandomPolicy`, or an object the benchmark knows nothing of)
    runs as one job, in the serial order."""
    if isinstance(policy, EngineBound):
        return True
    return isinstance(policy, BasePolicy) and int(getattr(policy, "state_size", 0)) > 0


def _replicate_plants(policy: Any, group: Group, episodes: list[Episode]) -> list[Any]:
    """The plants replicate 0 of ``group`` runs on (what ``rollout`` resets its engine to,
    with the policy's env overrides), without running it: what a replicate needs
    (:func:`replicate_episodes`) when it runs apart from replicate 0."""
    cfg = dict(group.config)
    cfg["max_episode_steps"] = int(group.steps)
    core = VibroBotEngine(len(episodes), with_policy_overrides(cfg, policy))
    for i, ep in enumerate(episodes):
        core.reset_one(i, seed=ep.seed, options=ep.options())
    return list(core.episode_params)


def _job(
    policy: Any, runs: list[tuple[int, int]], groups: list[tuple[Group, list[Episode]]], suite: Suite
) -> list[tuple[int, int, dict[str, Any], Rollout | None, float]]:
    """A worker's job: the runs ``(replicate, group index)`` of one policy, in the given
    order; for each, ``(k, g, metrics, rollout of replicate 0 or None, seconds)``."""
    out = []
    plants: dict[int, list[Any]] = {}
    for k, g in runs:
        t0 = time.perf_counter()
        group, episodes = groups[g]
        if k > 0 and g not in plants:
            plants[g] = _replicate_plants(policy, group, episodes)
        eps = episodes if k == 0 else replicate_episodes(episodes, plants[g], group, k)
        metrics, ro = _run_group(policy, group, eps, suite)
        if k == 0:
            plants[g] = ro.params
        out.append((k, g, metrics, ro if k == 0 else None, time.perf_counter() - t0))
    return out


#: Relative cost per episode step of a predictive row (a plan search per step) against a
#: direct one, for ordering the jobs (longest first).
PREDICTIVE_COST = 200.0


def _job_cost(policy: Any, runs: list[tuple[int, int]], groups: list[tuple[Group, list[Episode]]]) -> float:
    weight = PREDICTIVE_COST if isinstance(policy, EngineBound) or hasattr(policy, "horizon") else 1.0
    return weight * sum(len(groups[g][1]) * groups[g][0].steps for _, g in runs)


def _run_parallel(
    policies: dict[str, Any],
    groups: list[tuple[Group, list[Episode]]],
    suite: Suite,
    progress: Any,
    replicates: int,
    workers: int,
) -> tuple[dict[str, dict[str, Rollout]], dict[str, dict[str, list[dict[str, Any]]]], dict[str, float]]:
    """Every policy's runs in ``workers`` processes ('spawn': nothing of this process's
    threads is copied): a policy with :func:`independent_rollouts` as one job per replicate
    and group, any other as one job of all its runs in the serial order.  Every run resets
    its episodes from their seeds, so the results are the serial ones, bit for bit."""
    serial_order = [(k, g) for k in range(replicates) for g in range(len(groups))]
    jobs = []
    for name, policy in policies.items():
        if independent_rollouts(policy):
            jobs += [(name, [run]) for run in serial_order]
        else:
            jobs.append((name, serial_order))
    jobs.sort(key=lambda job: -_job_cost(policies[job[0]], job[1], groups))
    rollouts: dict[str, dict[str, Rollout]] = {n: {} for n in policies}
    metrics: dict[str, dict[tuple[int, int], dict[str, Any]]] = {n: {} for n in policies}
    seconds = dict.fromkeys(policies, 0.0)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(_job, policies[name], runs, groups, suite): name for name, runs in jobs}
        for future in as_completed(futures):
            name = futures[future]
            for k, g, m, ro, sec in future.result():
                metrics[name][(k, g)] = m
                seconds[name] += sec
                if ro is not None:
                    rollouts[name][groups[g][0].name] = ro
                if progress is not None:
                    label = groups[g][0].name if k == 0 else f"{groups[g][0].name}, replicate {k}"
                    progress(name, f"{label} (done)")
    per_replicate = {
        name: {
            group.name: [metrics[name][(k, g)] for k in range(replicates)]
            for g, (group, _) in enumerate(groups)
        }
        for name in policies
    }
    return rollouts, per_replicate, seconds


def _aggregate(metric: str, values: Any) -> float | None:
    """Episodes -> group, groups -> overall: mean, or sum / max (schema.METRIC_AGGREGATES).
    A metric a group does not define (the steady-state metrics of a group without a steady
    segment: NaN per episode, None per group) is left out; None if nothing defines it."""
    how = METRIC_AGGREGATES.get(metric, "mean")
    vals = np.array([np.nan if v is None else v for v in values], dtype=float)
    vals = vals[~np.isnan(vals)]
    if vals.size == 0:
        return None
    return float({"mean": np.mean, "sum": np.sum, "max": np.max}[how](vals))


def ratios_to(results: dict[str, Any], reference: str) -> dict[str, Any]:
    """Every policy's ``mean_abs_error`` per group as a multiple of policy ``reference``'s
    (empty if ``reference`` did not run)."""
    ref = results.get(reference)
    if ref is None:
        return {}
    return {
        pname: {
            k: (res[k]["mean_abs_error"] / ref[k]["mean_abs_error"] if ref[k]["mean_abs_error"] > 0 else None)
            for k in res
        }
        for pname, res in results.items()
    }


def _ratios_and_targets(results: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``ratio_to_averaged`` and ``targets`` of the results JSON."""
    ratios = ratios_to(results, "averaged")
    targets = {}
    for pname, limit in TARGETS.items():
        r = ratios.get(pname, {}).get("overall")
        targets[pname] = {"max_ratio": limit, "ratio": r, "met": None if r is None else bool(r <= limit)}
    return ratios, targets


def _suite_record(suite: Suite, v_top: float, v_range: tuple[float, float]) -> dict[str, Any]:
    return {
        "name": suite.name,
        "source": suite.source,
        "v_top": v_top,
        "v_range": [float(v_range[0]), float(v_range[1])],
        "range_fraction": suite.range_fraction,
        "settle_band": suite.settle_band,
        "steady_window": suite.steady_window,
        "phase_change_tol": suite.phase_change_tol,
        "seed_base": suite.seed_base,
        "groups": [
            {
                "name": g.name,
                "kind": g.kind,
                "description": g.description,
                "plant": "randomized" if g.randomized else "nominal",
                "n_episodes": g.n_episodes,
                "steps": g.steps,
                "seed_offset": g.seed_offset,
                "env_overrides": g.env_overrides,
            }
            for g in suite.groups
        ],
    }


def _spread(per_replicate: dict[str, list[dict[str, Any]]], suite: Suite) -> dict[str, Any]:
    """The replicate spread of one policy: per group and overall, the mean |e| of every
    replicate and the standard error that the perturbation leaves on replicate 0's value,
    ``sqrt(mean_j s_j^2 / n)`` with ``s_j^2`` the variance of episode ``j``'s error over the
    replicates (pooled over the episodes, so that it is estimated even from 2 replicates;
    overall: ``sqrt(sum_g se_g^2) / G``); 0 with a single replicate."""
    out: dict[str, Any] = {}
    ses = []
    for g in suite.groups:
        errors = np.stack([m["mean_abs_error"] for m in per_replicate[g.name]])  # (K, n)
        k, n = errors.shape
        se = float(np.sqrt(np.mean(np.var(errors, axis=0, ddof=1)) / n)) if k > 1 else 0.0
        out[g.name] = {
            "mean_abs_error": [float(x) for x in errors.mean(axis=1)],
            "standard_error": se,
            "collisions": [int(m["collisions"].sum()) for m in per_replicate[g.name]],
        }
        ses.append(se)
    groups = [out[g.name] for g in suite.groups]
    out["overall"] = {
        "mean_abs_error": [float(x) for x in np.mean([b["mean_abs_error"] for b in groups], axis=0)],
        "standard_error": float(np.sqrt(np.sum(np.square(ses))) / len(ses)),
        "collisions": [int(x) for x in np.sum([b["collisions"] for b in groups], axis=0)],
    }
    return out


def _collision_rate(spread: dict[str, Any], n_episodes: int, confidence: float) -> dict[str, Any]:
    """Collisions per 1000 episodes over every replicate, with the exact (Clopper-Pearson)
    binomial interval of :func:`scipy.stats.binomtest`."""
    from scipy.stats import binomtest

    hits = int(sum(spread["overall"]["collisions"]))
    total = n_episodes * len(spread["overall"]["collisions"])
    ci = binomtest(hits, total).proportion_ci(confidence, method="exact")
    return {
        "collisions": hits,
        "episodes": total,
        "per_1000": 1000.0 * hits / total,
        "ci": [1000.0 * float(ci.low), 1000.0 * float(ci.high)],
    }


def _group_intervals(values: dict[str, Any], suite: Suite, confidence: float) -> dict[str, Any]:
    """``{group or "overall": IntervalEstimate}``: the stratified-bootstrap CI of each group's
    mean of the per-episode ``values[group]`` and of their mean over the groups."""
    names = [g.name for g in suite.groups]
    per_group, overall = stratified_mean_interval(
        [values[n] for n in names], reps=BOOTSTRAP_REPS, confidence=confidence, seed=BOOTSTRAP_SEED
    )
    return {**dict(zip(names, per_group, strict=True)), "overall": overall}


def _intervals(episodes_out: dict[str, Any], suite: Suite, confidence: float) -> dict[str, Any]:
    """95 % stratified-bootstrap CIs of one policy's mean |e| per group and overall."""
    errors = {n: block["mean_abs_error"] for n, block in episodes_out.items()}
    return {n: [e.low, e.high] for n, e in _group_intervals(errors, suite, confidence).items()}


def _paired(
    episodes_out: dict[str, Any], policy: str, reference: str, suite: Suite, confidence: float
) -> dict[str, Any]:
    """The paired comparison of ``policy`` with ``reference``: per group and overall, the mean
    over episodes of the per-episode difference of mean |e| (policy - reference), its 95 %
    stratified-bootstrap CI, and the verdict ``lower`` / ``higher`` (the CI excludes 0) or
    ``tie``."""
    diffs = {
        n: np.asarray(episodes_out[policy][n]["mean_abs_error"])
        - np.asarray(episodes_out[reference][n]["mean_abs_error"])
        for n in episodes_out[policy]
    }
    out = {}
    for n, e in _group_intervals(diffs, suite, confidence).items():
        verdict = "lower" if e.high < 0 else "higher" if e.low > 0 else "tie"
        out[n] = {"difference": e.point, "ci": [e.low, e.high], "verdict": verdict}
    return out


def run_benchmark(
    policies: dict[str, Any],
    suite: Suite | None = None,
    command: str = "",
    progress: Any = None,
    replicates: int = 1,
    confidence: float = 0.95,
    workers: int = 1,
) -> tuple[dict[str, Any], dict[str, dict[str, Rollout]]]:
    """Run every policy on every group; returns ``(results JSON dict, rollouts)``.

    ``policies`` maps names to objects with the SB3 ``predict`` interface.  ``progress``, if
    given, is called as ``progress(policy_name, group_name)`` before each run.  Every episode
    runs ``replicates`` times (:func:`replicate_episodes`); the metrics are replicate 0's
    (the suite as it is), the replicates give the spread.  The rollouts are replicate 0's.

    ``workers`` > 1 runs the policies' rollouts in that many processes
    (:func:`_run_parallel`; the policies must pickle): the same results bit for bit, in a
    fraction of the time.  Then ``progress`` is called as each run finishes, and a policy's
    ``wall_time_s`` is the sum of its runs' times (they overlap).  1: all in this process.
    """
    if isinstance(replicates, bool) or not isinstance(replicates, int | np.integer) or replicates < 1:
        raise ValueError(f"replicates must be a positive integer, got {replicates!r}")
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    suite = full_suite() if suite is None else suite
    t0 = time.perf_counter()
    v_top, v_range = velocity_range(suite)
    groups = [(g, g.episodes(v_range, suite.seed_base)) for g in suite.groups]
    results: dict[str, Any] = {}
    episodes_out: dict[str, Any] = {}
    pol_info: dict[str, Any] = {}
    spread: dict[str, Any] = {}
    rollouts, per_rep, seconds = _run_all(policies, groups, suite, progress, int(replicates), int(workers))
    for pname, policy in policies.items():
        results[pname], episodes_out[pname] = _policy_results(groups, suite, rollouts[pname], per_rep[pname])
        spread[pname] = _spread(per_rep[pname], suite)
        pol_info[pname] = {"description": repr(policy), "wall_time_s": round(seconds[pname], 3)}
    n_total = sum(len(e) for _, e in groups)
    statistics, comparisons = _statistics(results, episodes_out, spread, suite, confidence, n_total)
    ratios, targets = _ratios_and_targets(results)
    out = {
        "schema": "vibrobot-benchmark",
        "schema_version": SCHEMA_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "suite": _suite_record(suite, v_top, v_range),
        "replicates": {
            "k": int(replicates),
            "perturbation": PERTURBATION,
            "perturbation_unit": "l",
            "seed_base": REPLICATE_SEED,
            "confidence": confidence,
            "bootstrap_reps": BOOTSTRAP_REPS,
            "bootstrap_seed": BOOTSTRAP_SEED,
        },
        "policies": pol_info,
        "results": results,
        "statistics": statistics,
        "comparisons": comparisons,
        "ratio_to_averaged": ratios,
        **({"ratio_to_oracle": ratios_to(results, "oracle")} if "oracle" in results else {}),
        "targets": targets,
        "episodes": episodes_out,
    }
    validate_results(out)
    return out, rollouts


def _run_all(
    policies: dict[str, Any], groups: list, suite: Suite, progress: Any, replicates: int, workers: int
) -> tuple[dict[str, dict[str, Rollout]], dict[str, Any], dict[str, float]]:
    """Every policy's rollouts and per-replicate metrics and its wall time: in ``workers``
    processes (:func:`_run_parallel`), or in this one."""
    if workers > 1:
        return _run_parallel(policies, groups, suite, progress, replicates, workers)
    rollouts: dict[str, dict[str, Rollout]] = {}
    per_rep: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    for pname, policy in policies.items():
        t_p = time.perf_counter()
        rollouts[pname], per_rep[pname] = _run_policy(policy, groups, suite, progress, pname, replicates)
        seconds[pname] = time.perf_counter() - t_p
    return rollouts, per_rep, seconds


def _statistics(
    results: dict[str, Any],
    episodes_out: dict[str, Any],
    spread: dict[str, Any],
    suite: Suite,
    confidence: float,
    n_total: int,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The results' ``statistics`` (intervals, replicate spread, collision rate) and paired
    ``comparisons`` against the :data:`REFERENCES`."""
    statistics = {
        pname: {
            "mean_abs_error_ci": _intervals(episodes_out[pname], suite, confidence),
            "replicates": spread[pname],
            "collision_rate": _collision_rate(spread[pname], n_total, confidence),
        }
        for pname in results
    }
    comparisons = {
        pname: {
            ref: _paired(episodes_out, pname, ref, suite, confidence) for ref in REFERENCES if ref in results
        }
        for pname in results
    }
    return statistics, comparisons


def resolvable_tolerance(data: dict[str, Any], policy: str, group: str = "overall") -> float:
    """How far a fresh run of ``policy``'s ``group`` mean |e| may lie from ``data``'s on
    another machine: :data:`TOLERANCE_SIGMAS` replicate standard errors.  A row whose
    arithmetic is not bit-reproducible across CPUs differs from the committed run like one
    perturbation replicate from another (``sqrt(2)`` standard errors apart, typically).  In
    some groups the perturbation dies out (a noise-free plant under a smooth policy) while a
    last-bit change of an action does not, so a group's standard error is floored at the
    root mean square of the row's group standard errors."""
    blocks = data["statistics"][policy]["replicates"]
    se = float(blocks[group]["standard_error"])
    if group != "overall":
        groups = [g for g in blocks if g != "overall"]
        se = max(se, float(np.sqrt(np.mean([blocks[g]["standard_error"] ** 2 for g in groups]))))
    return TOLERANCE_SIGMAS * se


def compare_results(
    fresh: dict[str, Any], committed: dict[str, Any], tolerant: tuple[str, ...] = ()
) -> list[str]:
    """The differences between two benchmark results of the same suite, as messages (empty:
    they agree).  Rows of ``tolerant`` (their arithmetic may differ at the last bit between
    machines) must agree within :func:`resolvable_tolerance` of the committed replicate
    spread in mean |e| per group and overall, and their collisions within the committed
    replicates' range +- 1; every other row bit for bit, episode by episode."""
    problems = []
    for name, res in committed["results"].items():
        if name not in fresh["results"]:
            continue
        got = fresh["results"][name]
        if name not in tolerant:
            if got != res:
                problems.append(f"{name}: results differ from the committed ones")
            if fresh["episodes"][name] != committed["episodes"][name]:
                problems.append(f"{name}: per-episode errors differ from the committed ones")
            continue
        for group, block in res.items():
            diff = abs(got[group]["mean_abs_error"] - block["mean_abs_error"])
            tol = resolvable_tolerance(committed, name, group)
            if not diff <= tol:
                problems.append(
                    f"{name}, {group}: mean |e| {got[group]['mean_abs_error']:.5f} vs committed "
                    f"{block['mean_abs_error']:.5f}: {diff:.2e} > tolerance {tol:.2e}"
                )
            counts = committed["statistics"][name]["replicates"][group]["collisions"]
            if not min(counts) - 1 <= got[group]["collisions"] <= max(counts) + 1:
                problems.append(
                    f"{name}, {group}: {got[group]['collisions']:.0f} collisions, committed "
                    f"replicates {counts}"
                )
    return problems
