"""The RL study's report: statistics over training runs, read from a sweep's results folder.

Design notes and rationale: docs/agents_design.md, section ``agents/study.py``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agents.benchmarking.schema import SUITE_SETTINGS
from agents.benchmarking.statistics import (
    IntervalEstimate,
    ProfileResult,
    aggregate_errors,
    first_crossing,
    performance_profile,
    plot_interval_estimates,
    plot_performance_profiles,
    plot_sample_efficiency,
    resample_curve,
    sample_efficiency,
)
from agents.distributed.sweep_runs import StudyRun, check_distinct_runs, is_number, load_runs
from agents.rl.run_record import reference_levels
from vibrobot_env.config import make_config
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import deep_merge, json_safe

__all__ = [
    "STUDY_SCHEMA",
    "StudyRun",
    "check_distinct_runs",
    "load_runs",
    "plot_study",
    "reference_errors",
    "reference_groups",
    "select_models",
    "study_report",
    "study_table",
    "validation_reference",
]

STUDY_SCHEMA = "vibrobot-rl-study"
STUDY_SCHEMA_VERSION = 2  # 2: control and sign changes per algorithm
#: Performance-profile thresholds on the per-episode error.
PROFILE_THRESHOLDS = np.round(np.linspace(0.0, 0.3, 61), 6)
#: How an algorithm's committed model is chosen, without the suite.
SELECTION_RULE = (
    "lowest validation error of the runs' best validation checkpoints whose validation "
    "episodes all kept clear of the envelope (validation episodes: seeds EVAL_SEED + i, "
    "disjoint from the suite)"
)
#: The level of the "time to reach" column, as a multiple of the averaged controller's error.
REACH_FRACTION = 0.6


def validation_reference(env_config: dict[str, Any], n_episodes: int) -> float:
    """The averaged-model controller's mean error on the validation episodes of a training
    with ``env_config`` (its evaluation env: the control-change penalty off)."""

    config = make_config(deep_merge(env_config, {"reward": {"control_change_weight": 0.0}}))
    return float(reference_levels(config, n_episodes)["averaged"])


def _reach(run: StudyRun, level: float) -> dict[str, float | None]:

    return {
        "wall_time_s": first_crossing(run.eval_wall, run.eval_error, level),
        "timesteps": first_crossing(run.eval_steps, run.eval_error, level),
    }


def _curves(runs: list[StudyRun], reps: int, seed: int) -> dict[str, Any]:
    """Validation error vs steps (the evaluation steps every run has) and vs wall time (a
    common grid where every run has been evaluated; each run's last evaluation carried
    forward), IQM over runs with bands."""

    steps = sorted(set.intersection(*(set(r.eval_steps.tolist()) for r in runs)))
    at_step = [dict(zip(r.eval_steps.tolist(), r.eval_error, strict=True)) for r in runs]
    by_steps = np.array([[errors[s] for s in steps] for errors in at_step])
    lo = max(float(r.eval_wall[0]) for r in runs)
    hi = min(float(r.eval_wall[-1]) for r in runs)
    wall = np.linspace(lo, hi, 40) if hi > lo else np.array([lo])
    by_wall = np.array([resample_curve(r.eval_wall, r.eval_error, wall) for r in runs])
    name = runs[0].algorithm
    out: dict[str, Any] = {}
    if steps:
        out["steps"] = sample_efficiency(
            {name: by_steps}, np.array(steps, dtype=float), reps=reps, seed=seed
        )[name]
    out["wall"] = sample_efficiency({name: by_wall}, wall, reps=reps, seed=seed)[name]
    return out


def reference_groups(
    references: dict[str, Any], suite: dict[str, Any], name: str = "the reference benchmark"
) -> list[str]:
    """The groups of the study's ``suite`` (a benchmark's ``suite`` record), checked to be in
    the reference benchmark ``references`` with the same definitions and metric settings (the
    reference may run more groups, e.g. ``vibrobot benchmark``'s full suite around the study's
    default one); ``UserInputError`` naming it (``name``) otherwise."""
    ref = references.get("suite")
    if not isinstance(ref, dict) or not isinstance(ref.get("groups"), list):
        raise UserInputError(f"{name} has no 'suite': not a benchmark results JSON of vibrobot benchmark")
    by_name = {g.get("name"): g for g in ref["groups"] if isinstance(g, dict)}
    names = [g["name"] for g in suite["groups"]]
    if any(ref.get(k) != suite.get(k) for k in SUITE_SETTINGS) or any(
        by_name.get(g["name"]) != g for g in suite["groups"]
    ):
        raise UserInputError(f"{name} was run on another suite than the study's runs")
    return names


def reference_errors(
    references: Any, suite: dict[str, Any], name: str = "the reference benchmark"
) -> dict[str, float]:
    """The overall error, on the study's groups, of each of ``averaged``, ``feedback`` and
    ``oracle`` that a benchmark results JSON (``references``) holds: the mean over those
    groups of their mean |e| (the benchmark's own overall when the two suites are the same);
    ``UserInputError`` naming it (``name``) if it is not such a file or does not hold the
    study's groups (:func:`reference_groups`)."""
    if not isinstance(references, dict) or not isinstance(references.get("results"), dict):
        raise UserInputError(f"{name} is not a benchmark results JSON (no 'results' mapping)")
    groups = reference_groups(references, suite, name)
    out = {}
    for policy in ("averaged", "feedback", "oracle"):
        if policy in references["results"]:
            block = references["results"][policy]
            values = []
            for g in groups:
                entry = block.get(g) if isinstance(block, dict) else None
                value = entry.get("mean_abs_error") if isinstance(entry, dict) else None
                if not is_number(value):
                    raise UserInputError(
                        f"{name}: 'results.{policy}.{g}.mean_abs_error' must be a number, got {value!r}"
                    )
                values.append(float(value))
            out[policy] = float(np.mean(values))
    return out


def algorithm_block(
    mine: list[StudyRun],
    aggregates: dict[str, Any],
    profile: Any,
    curves: dict[str, Any],
    val_ref: float,
    ref_overall: dict[str, float],
    expected: list[int],
) -> dict[str, Any]:
    """One algorithm's part of the report from its runs ``mine``, its statistics, the
    validation reference ``val_ref`` and the reference controllers' overall errors."""
    clear = [r for r in mine if r.model_validation_terminated == 0]
    chosen = min(clear or mine, key=lambda r: (r.model_validation_error, r.seed))
    iqm = aggregates["iqm"]
    reach = [_reach(r, REACH_FRACTION * val_ref) for r in mine]
    walls = [x["wall_time_s"] for x in reach if x["wall_time_s"] is not None]
    return {
        "n_runs": len(mine),
        "seeds": [r.seed for r in mine],
        "missing_seeds": sorted(set(expected) - {r.seed for r in mine}),
        "aggregates": aggregates,
        "ratio_iqm_to": {n: iqm.point / v for n, v in ref_overall.items() if v > 0},
        "steady_state_error": {
            "median_over_runs": float(np.median([r.metrics["overall/steady_state_error"] for r in mine])),
            "selected_run": chosen.metrics["overall/steady_state_error"],
        },
        **{
            name: {
                "median_over_runs": float(np.median([r.metrics[f"overall/{name}"] for r in mine])),
                "selected_run": chosen.metrics[f"overall/{name}"],
            }
            for name in ("control_changes", "sign_changes")
        },
        "collisions": int(sum(r.metrics["overall/collisions"] for r in mine)),
        "validation_reference_averaged": val_ref,
        "reach_0.6x_averaged": {
            "n_reached": len(walls),
            "median_wall_time_s": float(np.median(walls)) if walls else None,
            "fastest_wall_time_s": float(min(walls)) if walls else None,
        },
        "train_time_s": {
            "per_run_median": float(np.median([r.train_time_s for r in mine])),
            "total": float(sum(r.train_time_s for r in mine)),
        },
        "selected": {
            "seed": chosen.seed,
            "folder": chosen.folder.name,
            "validation_error": chosen.model_validation_error,
            "validation_terminated": chosen.model_validation_terminated,
            "suite_overall_error": chosen.metrics["overall/mean_abs_error"],
            "rule": SELECTION_RULE if clear else SELECTION_RULE + " (no run's model was clear of it)",
        },
        "profile": profile,
        "curves": curves,
        "runs": [_run_row(r, reach[k]) for k, r in enumerate(mine)],
    }


def _run_row(r: StudyRun, reach: dict[str, float | None]) -> dict[str, Any]:
    return {
        "seed": r.seed,
        "folder": r.folder.name,
        "overall_error": r.metrics["overall/mean_abs_error"],
        "steady_state_error": r.metrics["overall/steady_state_error"],
        "collisions": int(r.metrics["overall/collisions"]),
        "control_changes": r.metrics["overall/control_changes"],
        "sign_changes": r.metrics["overall/sign_changes"],
        "validation_error_of_model": r.model_validation_error,
        "validation_terminated_of_model": r.model_validation_terminated,
        "num_timesteps": r.num_timesteps,
        "train_time_s": r.train_time_s,
        "reach_0.6x_averaged": reach,
    }


def study_report(
    results_dir: str | Path,
    references: dict[str, Any] | None = None,
    expected: dict[str, list[int]] | None = None,
    n_validation: int = 16,
    reps: int = 2000,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    references_name: str = "the reference benchmark",
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The study's numbers from ``results_dir``; returns ``(report, curves)``: the JSON-able
    report (``schema`` :data:`STUDY_SCHEMA`) and the curve results for :func:`plot_study`.

    ``references``: a benchmark results JSON (``run_benchmark``'s) holding ``averaged``,
    ``feedback`` (and ``oracle``) on the runs' suite, for the ratios.  ``expected``: the
    seeds each algorithm should have (from the sweep file), to list missing runs.
    ``n_validation``: the evaluation callback's number of episodes.  ``progress`` is called
    with a line of text at each stage (the command line prints them).  ``references_name``
    names the references in errors (e.g. ``"--references 'results.json'"``).
    """

    runs = load_runs(results_dir)
    if not runs:
        raise UserInputError(f"results folder {str(results_dir)!r} holds no finished run")
    suite = runs[0].suite
    for r in runs:
        if r.suite != suite:
            raise UserInputError(
                f"study run {str(r.folder)!r} was benchmarked on another suite than the others"
            )
    algorithms = list(dict.fromkeys(r.algorithm for r in runs))
    ref_overall = reference_errors(references, suite, references_name) if references is not None else {}
    say = progress or (lambda line: None)
    say(f"read {len(runs)} runs of {len(algorithms)} algorithm(s) from {str(results_dir)!r}")
    say(f"bootstrap intervals and performance profiles ({reps} replicates)")
    matrices = {a: np.stack([r.suite_errors for r in runs if r.algorithm == a]) for a in algorithms}
    aggregates = aggregate_errors(matrices, reps=reps, seed=seed)
    profiles = performance_profile(matrices, PROFILE_THRESHOLDS, reps=reps, seed=seed)
    level_cache: dict[str, float] = {}
    curves: dict[str, Any] = {}
    report_algos: dict[str, Any] = {}
    for i, a in enumerate(algorithms, start=1):
        say(f"{a} ({i}/{len(algorithms)}): validation reference, learning curves, selection")
        mine = [r for r in runs if r.algorithm == a]
        key = json.dumps(mine[0].env_config, sort_keys=True)
        if key not in level_cache:
            level_cache[key] = validation_reference(mine[0].env_config, n_validation)
        val_ref = level_cache[key]
        curves[a] = _curves(mine, reps, seed)
        report_algos[a] = algorithm_block(
            mine, aggregates[a], profiles[a], curves[a], val_ref, ref_overall, (expected or {}).get(a, [])
        )
    report = {
        "schema": STUDY_SCHEMA,
        "schema_version": STUDY_SCHEMA_VERSION,
        "results_dir": Path(results_dir).name,
        "metric": "per-episode mean |v - r| / v_top on the benchmark suite",
        "bootstrap": {"reps": reps, "confidence": 0.95, "seed": seed},
        "references": ref_overall,
        "suite": suite.get("name"),
        "algorithms": report_algos,
    }
    return json_safe(report), curves


def select_models(report: dict[str, Any], results_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """Copy each algorithm's selected model to ``out_dir/<algorithm>.zip`` with its
    provenance beside it (``<algorithm>.json``: the selection rule, the run, its numbers)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, block in report["algorithms"].items():
        sel = block["selected"]
        target = out / f"{name}.zip"
        shutil.copy2(Path(results_dir) / sel["folder"] / "model.zip", target)
        provenance = {
            "model": target.name,
            "algorithm": name,
            "selected": sel,
            "study": report["results_dir"],
            "command": "vibrobot sweep study; vibrobot study --select",
        }
        (out / f"{name}.json").write_text(json.dumps(provenance, indent=1) + "\n")
        written.append(target)
    return written


def _fmt(x: Any, spec: str) -> str:
    return "—" if x is None else format(x, spec)


def study_table(report: dict[str, Any]) -> str:
    """The README table (markdown) of a :func:`study_report`."""
    head = (
        "| algorithm | runs | IQM [95 % CI] | × averaged | × feedback | × oracle | steady (median; selected) "
        "| control changes / episode (median; selected) | sign changes / episode (median; selected) "
        "| collisions | time to 0.6× averaged | training time |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = []
    for name, b in report["algorithms"].items():
        iqm = b["aggregates"]["iqm"]
        ratio = b["ratio_iqm_to"]
        reach = b["reach_0.6x_averaged"]
        reached = (
            f"{reach['median_wall_time_s']:.0f} s median ({reach['n_reached']}/{b['n_runs']} runs)"
            if reach["n_reached"]
            else f"never (0/{b['n_runs']} runs)"
        )
        steady = b["steady_state_error"]
        changes, signs = b["control_changes"], b["sign_changes"]
        lines.append(
            f"| {name} | {b['n_runs']} | {iqm['point']:.4f} [{iqm['low']:.4f}, {iqm['high']:.4f}] "
            f"| {_fmt(ratio.get('averaged'), '.2f')} | {_fmt(ratio.get('feedback'), '.2f')} "
            f"| {_fmt(ratio.get('oracle'), '.2f')} "
            f"| {steady['median_over_runs']:.4f}; {steady['selected_run']:.4f} "
            f"| {changes['median_over_runs']:.1f}; {changes['selected_run']:.1f} "
            f"| {signs['median_over_runs']:.1f}; {signs['selected_run']:.1f} | {b['collisions']} "
            f"| {reached} | {b['train_time_s']['per_run_median'] / 60:.1f} min per run, "
            f"{b['train_time_s']['total'] / 60:.0f} min total |"
        )
    return head + "\n".join(lines) + "\n"


def plot_study(report: dict[str, Any], curves: dict[str, Any], out_dir: str | Path) -> list[Path]:
    """The study's figures in ``out_dir``: IQM intervals, performance profiles, and the
    validation curves against environment steps and wall time."""

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    algos = report["algorithms"]
    aggregates = {a: {m: IntervalEstimate(**v) for m, v in b["aggregates"].items()} for a, b in algos.items()}
    profiles = {
        a: ProfileResult(
            *(np.asarray(b["profile"][k], dtype=float) for k in ("thresholds", "fraction", "low", "high"))
        )
        for a, b in algos.items()
    }
    val_ref = next(iter(algos.values()))["validation_reference_averaged"]
    reference = {"averaged controller": val_ref, "0.6 × averaged": REACH_FRACTION * val_ref}
    written = [
        plot_interval_estimates(aggregates, out / "iqm.png"),
        plot_performance_profiles(profiles, out / "profiles.png"),
        plot_sample_efficiency(
            {a: c["wall"] for a, c in curves.items()},
            out / "curves_wall_time.png",
            xlabel="wall time [s] (validation episodes)",
            reference=reference,
        ),
    ]
    with_steps = {a: c["steps"] for a, c in curves.items() if "steps" in c}
    if with_steps:
        written.append(
            plot_sample_efficiency(
                with_steps,
                out / "curves_steps.png",
                xlabel="environment steps (validation episodes)",
                reference=reference,
            )
        )
    return written
