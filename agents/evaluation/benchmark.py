"""The tracking benchmark: every policy on a fixed, seeded suite of scenarios on the exact plant.

Suite
-----
A suite (:mod:`agents.evaluation.suite`: ``agents/configs/benchmark/*.yaml``, or
:func:`~agents.evaluation.suite.default_suite`) is a list of *groups*; each
group runs ``n_episodes`` episodes of ``steps`` control intervals, all at once in one batched
:class:`~vibrobot_env.envs.VibroBotEngine`:

* ``kind: constant`` -- one constant target per episode, evenly spaced over the reachable
  range ``range_fraction * [v_min, v_max]`` of the nominal exact map (both directions),
  starting from rest;
* ``kind: steps`` -- piecewise-constant targets with ``n_changes`` changes in equal holds,
  including reversals (:func:`agents.evaluation.scenarios.step_episodes`); ``fixed: true`` puts four
  hand-picked schedules first (full speed forwards <-> backwards, accelerations and
  decelerations without reversal);
* ``env_config`` (a YAML path, relative to the suite file) / ``env`` (inline overrides) set
  the plant: the nominal prototype by default, or e.g. ``domain_randomized`` (shipped in
  ``vibrobot_env/configs/``),
  where every episode's eps, alpha, beta, delta are drawn from the episode's seed (and
  observation noise is added).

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
  third) of every constant-target segment, averaged over segments;
* ``settling_time``: time (dimensionless) from a target change to the start of the final run
  of steps with ``e_k <= settle_band``, averaged over segments; a segment that ends outside
  the band counts with its full duration (so it is a lower bound) -- see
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

``overall`` is the unweighted mean of a metric over the groups (the sum of ``collisions``,
the largest ``max_deflection``); ``ratio_to_averaged`` divides
a policy's ``mean_abs_error`` by :class:`~agents.controllers.AveragedModelController`'s,
``ratio_to_oracle`` (when the oracle ran) by :class:`~agents.controllers.mpc_oracle.MPCOracle`'s.

JSON output (``schema_version`` 2)
---------------------------------
::

    {
      "schema": "vibrobot-benchmark", "schema_version": 1,
      "created": ISO time, "command": str, "wall_time_s": float,
      "suite": {"name": str, "source": path or null, "v_top": float, "v_range": [lo, hi],
                "range_fraction": float, "settle_band": float, "steady_window": int,
                "phase_change_tol": float, "seed_base": int,
                "groups": [{"name", "kind", "description", "plant": "nominal" | "randomized",
                            "n_episodes", "steps", "seed_offset", "env_overrides"}]},
      "policies": {name: {"description": str, "wall_time_s": float}},
      "results": {policy: {group or "overall": {"mean_abs_error", "steady_state_error",
                                                 "settling_time", "settled_fraction",
                                                 "control_changes", "sign_changes",
                                                 "collisions", "max_deflection",
                                                 "n_episodes"}}},
      "ratio_to_averaged": {policy: {group or "overall": float}},
      "targets": {"ppo": {"max_ratio": 0.6, "ratio": float | null, "met": bool | null},
                  "feedback": {"max_ratio": 0.5, "ratio": float | null, "met": bool | null}},
      "episodes": {policy: {group: {"label": [str], "mean_abs_error": [float],
                                    "params": [{"eps", "alpha", "beta", "delta"}]}}}
    }

:data:`agents.evaluation.schema.JSON_SCHEMA` is the same as a JSON Schema document, checked
with ``jsonschema`` by :func:`~agents.evaluation.schema.validate_results` on every run.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, Rollout, rollout
from agents.evaluation.schema import METRIC_AGGREGATES, METRICS, SCHEMA_VERSION, validate_results
from agents.evaluation.suite import Group, Suite, default_suite

__all__ = ["METRICS", "TARGETS", "ratios_to", "run_benchmark", "velocity_range"]

#: The project's targets: policy -> largest allowed mean_abs_error ratio to the averaged model.
TARGETS = {"ppo": 0.6, "feedback": 0.5}


def velocity_range(suite: Suite) -> tuple[float, tuple[float, float]]:
    """``(v_top, (v_lo, v_hi))`` of the suite: the nominal plant's top speed and the target
    range ``range_fraction * [v_min, v_max]`` of its exact map."""
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, None)
    sc = core.scales
    return float(sc.velocity), (suite.range_fraction * sc.v_min, suite.range_fraction * sc.v_max)


def _run_policy(
    policy: Any, groups: list[tuple[Group, list[Episode]]], suite: Suite, progress: Any, name: str
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Rollout]]:
    """One policy on every group: (metrics per group + overall, episode records, rollouts)."""
    results: dict[str, Any] = {}
    episodes_out: dict[str, Any] = {}
    rollouts: dict[str, Rollout] = {}
    for group, episodes in groups:
        if progress is not None:
            progress(name, group.name)
        ro = rollout(policy, episodes, group.config, steps=group.steps)
        m = tracking_metrics(ro, suite.settle_band, suite.steady_window, suite.phase_change_tol)
        res: dict[str, Any] = {k: _aggregate(k, m[k]) for k in METRICS}
        res["n_episodes"] = len(episodes)
        results[group.name] = res
        episodes_out[group.name] = {
            "label": [e.label for e in episodes],
            "mean_abs_error": [float(x) for x in m["mean_abs_error"]],
            "params": [{"eps": p.eps, "alpha": p.alpha, "beta": p.beta, "delta": p.delta} for p in ro.params],
        }
        rollouts[group.name] = ro
    results["overall"] = {k: _aggregate(k, [results[g.name][k] for g in suite.groups]) for k in METRICS}
    results["overall"]["n_episodes"] = sum(len(e) for _, e in groups)
    return results, episodes_out, rollouts


def _aggregate(metric: str, values: Any) -> float:
    """Episodes -> group, groups -> overall: mean, or sum / max (schema.METRIC_AGGREGATES)."""
    how = METRIC_AGGREGATES.get(metric, "mean")
    return float({"mean": np.mean, "sum": np.sum, "max": np.max}[how](values))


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


def run_benchmark(
    policies: dict[str, Any], suite: Suite | None = None, command: str = "", progress: Any = None
) -> tuple[dict[str, Any], dict[str, dict[str, Rollout]]]:
    """Run every policy on every group; returns ``(results JSON dict, rollouts)``.

    ``policies`` maps names to objects with the SB3 ``predict`` interface.  ``progress``, if
    given, is called as ``progress(policy_name, group_name)`` before each run.
    """
    suite = default_suite() if suite is None else suite
    t0 = time.perf_counter()
    v_top, v_range = velocity_range(suite)
    groups = [(g, g.episodes(v_range, suite.seed_base)) for g in suite.groups]
    results: dict[str, Any] = {}
    episodes_out: dict[str, Any] = {}
    pol_info: dict[str, Any] = {}
    rollouts: dict[str, dict[str, Rollout]] = {}
    for pname, policy in policies.items():
        t_p = time.perf_counter()
        results[pname], episodes_out[pname], rollouts[pname] = _run_policy(
            policy, groups, suite, progress, pname
        )
        pol_info[pname] = {"description": repr(policy), "wall_time_s": round(time.perf_counter() - t_p, 3)}
    ratios, targets = _ratios_and_targets(results)
    out = {
        "schema": "vibrobot-benchmark",
        "schema_version": SCHEMA_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "wall_time_s": round(time.perf_counter() - t0, 3),
        "suite": _suite_record(suite, v_top, v_range),
        "policies": pol_info,
        "results": results,
        "ratio_to_averaged": ratios,
        **({"ratio_to_oracle": ratios_to(results, "oracle")} if "oracle" in results else {}),
        "targets": targets,
        "episodes": episodes_out,
    }
    validate_results(out)
    return out, rollouts
