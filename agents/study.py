"""The RL study's report: statistics over training runs, read from a sweep's results folder.

Design notes and rationale: docs/agents_design.md, section ``agents/study.py``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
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
from agents.distributed.sweep_trial import RESULT_FILE
from agents.rl.model_files import read_metadata
from agents.rl.training import reference_levels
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
STUDY_SCHEMA_VERSION = 1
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


@dataclass
class StudyRun:
    """One finished run of the study, as its results folder holds it."""

    algorithm: str
    seed: int
    folder: Path
    suite_errors: np.ndarray  # per-episode errors, the suite's groups in order
    metrics: dict[str, float]  # the benchmark's "<group>/<metric>" of the run's model
    eval_steps: np.ndarray
    eval_wall: np.ndarray
    eval_error: np.ndarray
    eval_reward: np.ndarray
    eval_terminated: np.ndarray
    train_time_s: float
    num_timesteps: int
    env_config: dict[str, Any]
    suite: dict[str, Any]

    @property
    def model_validation_error(self) -> float:
        """The validation error of the run's model (the evaluation with the best mean reward,
        the first one on ties, as SB3's EvalCallback keeps it)."""
        return float(self.eval_error[int(np.argmax(self.eval_reward))])

    @property
    def model_validation_terminated(self) -> int:
        """How many validation episodes of the run's model ended at the envelope."""
        return int(self.eval_terminated[int(np.argmax(self.eval_reward))])


def training_time(result: dict[str, Any], folder: Path) -> float:
    """A run's training time [s]: the trial's ``train_time_s`` metric, or, for a trial that
    was restored after its training (its retry only benchmarked), the wall time its
    ``train_info.json`` records."""
    if "train_time_s" in result["metrics"]:
        return float(result["metrics"]["train_time_s"])
    try:
        return float(json.loads((folder / "train_info.json").read_text())["total_wall_time_s"])
    except (OSError, ValueError, KeyError):
        return float("nan")


#: The columns of a run's ``eval_log.csv`` that the study reads.
EVAL_LOG_COLUMNS = ("timesteps", "wall_time_s", "mean_reward", "mean_abs_error", "terminated")
#: The metrics of a run's ``result.json`` that the study reads.
REQUIRED_METRICS = (
    "overall/mean_abs_error",
    "overall/steady_state_error",
    "overall/collisions",
    "overall/sign_changes",
)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _run_error(folder: Path, file: str, problem: str) -> UserInputError:
    """The error of a run folder's file: names the run (its folder) and the file."""
    return UserInputError(f"study run {str(folder)!r}: {file}: {problem}")


def _read_json(folder: Path, file: str) -> dict[str, Any]:
    try:
        data = json.loads((folder / file).read_text())
    except OSError as err:
        raise _run_error(folder, file, f"cannot be read ({err.strerror or err})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise _run_error(folder, file, f"is not valid JSON ({err})") from None
    if not isinstance(data, dict):
        raise _run_error(folder, file, f"must hold a JSON object, got {type(data).__name__}")
    return data


def _read_result(folder: Path) -> dict[str, Any]:
    """A run's ``result.json``, checked for what the study reads."""

    result = _read_json(folder, RESULT_FILE)
    algorithm = result.get("algorithm")
    if not isinstance(algorithm, str) or not algorithm:
        raise _run_error(folder, RESULT_FILE, f"key 'algorithm' must be a name, got {algorithm!r}")
    seed = result.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _run_error(folder, RESULT_FILE, f"key 'seed' must be an integer, got {seed!r}")
    metrics = result.get("metrics")
    if not isinstance(metrics, dict):
        raise _run_error(
            folder,
            RESULT_FILE,
            f"key 'metrics' must be a mapping, got {type(metrics).__name__} {metrics!r:.60}",
        )
    missing = [k for k in REQUIRED_METRICS if k not in metrics]
    if missing:
        raise _run_error(folder, RESULT_FILE, f"metrics {missing} are missing")
    for key, value in metrics.items():
        if ("/" in key or key in ("train_time_s", "num_timesteps")) and not _is_number(value):
            raise _run_error(folder, RESULT_FILE, f"metric {key!r} must be a number, got {value!r}")
    return result


def _read_suite_errors(folder: Path) -> tuple[np.ndarray, dict[str, Any], str]:
    """A run's per-episode suite errors (the suite's groups in order), the suite, and the
    name of the benchmarked policy, from its ``benchmark.json``."""
    file = "benchmark.json"
    bench = _read_json(folder, file)
    suite = bench.get("suite")
    if not isinstance(suite, dict) or not isinstance(suite.get("groups"), list):
        raise _run_error(folder, file, f"key 'suite' must be a suite with 'groups', got {suite!r:.60}")
    groups = [g.get("name") if isinstance(g, dict) else None for g in suite["groups"]]
    if not groups or not all(isinstance(g, str) for g in groups):
        raise _run_error(folder, file, f"'suite.groups' must be named groups, got {suite['groups']!r:.60}")
    episodes = bench.get("episodes")
    if not isinstance(episodes, dict) or len(episodes) != 1:
        names = list(episodes) if isinstance(episodes, dict) else episodes
        raise _run_error(
            folder, file, f"key 'episodes' must hold the episodes of one policy, got {names!r:.60}"
        )
    ((name, by_group),) = episodes.items()
    errors = []
    for group in groups:
        block = by_group.get(group) if isinstance(by_group, dict) else None
        values = block.get("mean_abs_error") if isinstance(block, dict) else None
        if not isinstance(values, list) or not values or not all(_is_number(v) for v in values):
            raise _run_error(
                folder,
                file,
                f"'episodes.{name}.{group}.mean_abs_error' must be a list of numbers, got {values!r:.60}",
            )
        errors.append(np.asarray(values, dtype=float))
    return np.concatenate(errors), suite, name


def _read_eval_log(folder: Path) -> dict[str, np.ndarray]:
    """The columns of a run's ``eval_log.csv`` (the validation evaluations), as floats."""
    file = "eval_log.csv"
    try:
        with open(folder / file, newline="") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            header = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise _run_error(folder, file, f"cannot be read ({err})") from None
    missing = [c for c in EVAL_LOG_COLUMNS if c not in header]
    if missing:
        raise _run_error(folder, file, f"columns {missing} are missing (header: {header})")
    if not rows:
        raise _run_error(folder, file, "has no validation evaluations")
    columns: dict[str, list[float]] = {c: [] for c in EVAL_LOG_COLUMNS}
    for line, row in enumerate(rows, start=2):  # line 1 is the header
        for column in EVAL_LOG_COLUMNS:
            cell = row.get(column)
            try:
                columns[column].append(float(cell))
            except (TypeError, ValueError):
                raise _run_error(
                    folder, file, f"line {line}, column {column!r}: not a number: {cell!r}"
                ) from None
    return {c: np.array(v) for c, v in columns.items()}


def _digest(path: Path) -> str:
    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def check_distinct_runs(runs: list[StudyRun], results: list[dict[str, Any]]) -> None:
    """``UserInputError`` naming both folders if two runs are one: copies of the same files
    (an identical ``model.zip``, ``benchmark.json`` or ``eval_log.csv``, whatever their
    ``result.json`` says), or the same algorithm and seed twice (a study has one run per
    algorithm and seed).  A run counted twice moves every statistic of the study."""
    root = runs[0].folder.parent if runs else Path(".")
    seen: dict[Any, int] = {}
    for k, run in enumerate(runs):
        for file in ("model.zip", "benchmark.json", "eval_log.csv"):
            key = (file, _digest(run.folder / file))
            if key in seen:
                raise UserInputError(
                    f"study runs {runs[seen[key]].folder.name!r} and {run.folder.name!r} in "
                    f"{str(root)!r} are copies of one run (identical {file}): a run counted twice "
                    "changes the statistics; remove one of them"
                )
            seen[key] = k
        key = ("run", run.algorithm, run.seed)
        if key in seen:
            first = seen[key]
            differ = [
                name
                for name in ("env_setting", "hyperparams", "settings")
                if json.dumps(results[first].get(name), sort_keys=True)
                != json.dumps(results[k].get(name), sort_keys=True)
            ]
            how = f"made with other {', '.join(differ)}" if differ else "with the same settings"
            raise UserInputError(
                f"study runs {runs[first].folder.name!r} and {run.folder.name!r} in {str(root)!r} are "
                f"both algorithm {run.algorithm!r} seed {run.seed} ({how}): a study has one run per "
                "algorithm and seed; remove one of them"
            )
        seen[key] = k


def load_runs(results_dir: str | Path) -> list[StudyRun]:
    """Every finished run in ``results_dir`` (folders with a ``result.json``), sorted by
    algorithm and seed.  ``UserInputError`` naming the run and the file if a file is missing
    or malformed, and naming both folders if two folders hold one run
    (:func:`check_distinct_runs`)."""

    root = Path(results_dir)
    if not root.is_dir():
        raise UserInputError(f"results folder {str(root)!r} does not exist")
    runs, results = [], []
    for folder in sorted(p for p in root.iterdir() if (p / RESULT_FILE).exists()):
        result = _read_result(folder)
        errors, suite, _ = _read_suite_errors(folder)
        log = _read_eval_log(folder)
        try:
            meta = read_metadata(folder / "model.zip")
        except (OSError, ValueError) as err:
            raise _run_error(folder, "model.zip", str(err)) from None
        metrics = result["metrics"]
        runs.append(
            StudyRun(
                algorithm=result["algorithm"],
                seed=result["seed"],
                folder=folder,
                suite_errors=errors,
                metrics={k: float(v) for k, v in metrics.items() if "/" in k},
                eval_steps=log["timesteps"],
                eval_wall=log["wall_time_s"],
                eval_error=log["mean_abs_error"],
                eval_reward=log["mean_reward"],
                eval_terminated=log["terminated"],
                train_time_s=training_time(result, folder),
                num_timesteps=int(metrics.get("num_timesteps", meta.get("num_timesteps", 0))),
                env_config=dict(meta.get("env_config") or {}),
                suite=suite,
            )
        )
        results.append(result)
    check_distinct_runs(runs, results)
    return sorted(runs, key=lambda r: (r.algorithm, r.seed))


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
                if not _is_number(value):
                    raise UserInputError(
                        f"{name}: 'results.{policy}.{g}.mean_abs_error' must be a number, got {value!r}"
                    )
                values.append(float(value))
            out[policy] = float(np.mean(values))
    return out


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
        clear = [r for r in mine if r.model_validation_terminated == 0]
        chosen = min(clear or mine, key=lambda r: (r.model_validation_error, r.seed))
        iqm = aggregates[a]["iqm"]
        reach = [_reach(r, REACH_FRACTION * val_ref) for r in mine]
        walls = [x["wall_time_s"] for x in reach if x["wall_time_s"] is not None]
        report_algos[a] = {
            "n_runs": len(mine),
            "seeds": [r.seed for r in mine],
            "missing_seeds": sorted(set((expected or {}).get(a, [])) - {r.seed for r in mine}),
            "aggregates": aggregates[a],
            "ratio_iqm_to": {n: iqm.point / v for n, v in ref_overall.items() if v > 0},
            "steady_state_error": {
                "median_over_runs": float(np.median([r.metrics["overall/steady_state_error"] for r in mine])),
                "selected_run": chosen.metrics["overall/steady_state_error"],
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
            "profile": profiles[a],
            "curves": curves[a],
            "runs": [
                {
                    "seed": r.seed,
                    "folder": r.folder.name,
                    "overall_error": r.metrics["overall/mean_abs_error"],
                    "steady_state_error": r.metrics["overall/steady_state_error"],
                    "collisions": int(r.metrics["overall/collisions"]),
                    "sign_changes": r.metrics["overall/sign_changes"],
                    "validation_error_of_model": r.model_validation_error,
                    "validation_terminated_of_model": r.model_validation_terminated,
                    "num_timesteps": r.num_timesteps,
                    "train_time_s": r.train_time_s,
                    "reach_0.6x_averaged": reach[k],
                }
                for k, r in enumerate(mine)
            ],
        }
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
        "| collisions | time to 0.6× averaged | training time |\n"
        "|---|---|---|---|---|---|---|---|---|---|\n"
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
        lines.append(
            f"| {name} | {b['n_runs']} | {iqm['point']:.4f} [{iqm['low']:.4f}, {iqm['high']:.4f}] "
            f"| {_fmt(ratio.get('averaged'), '.2f')} | {_fmt(ratio.get('feedback'), '.2f')} "
            f"| {_fmt(ratio.get('oracle'), '.2f')} "
            f"| {steady['median_over_runs']:.4f}; {steady['selected_run']:.4f} | {b['collisions']} "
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
