"""Sweeps of RL training on Ray Tune: algorithms x seeds x hyperparameters x env settings, then
the benchmark.

Design notes and rationale: docs/agents_design.md, section ``agents/distributed/sweep.py``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.distributed.map_grid import check_num_cpus, init_ray
from agents.distributed.sweep_spec import SweepSpec, config_label, load_sweep, parse_sweep, trial_point
from agents.distributed.sweep_summary import (
    SCHEMA_VERSION,
    plot_sweep,
    summarize,
    sweep_table,
    write_outputs,
)
from agents.distributed.sweep_trial import (
    DONE_KEY,
    TrialFailure,
    run_trial,
    stored_settings_differences,
    trial_key,
)
from vibrobot_env.errors import UserInputError

__all__ = [
    "SCHEMA_VERSION",
    "SweepSpec",
    "TrialFailure",
    "TrialProgress",
    "compute_baselines",
    "config_label",
    "load_sweep",
    "parse_sweep",
    "plot_sweep",
    "resume_sweep",
    "run_sweep",
    "run_trial",
    "summarize",
    "sweep_table",
    "write_outputs",
]

SPEC_FILE = "sweep_spec.json"
BASELINES_FILE = "baselines.json"


def _trial_dirname(trial: Any) -> str:
    point = trial_point(trial.config)
    algorithm = f"{point['algorithm']}_" if point["algorithm"] else ""
    return f"{trial.trial_id}_{algorithm}seed{point['seed']}_{point['env_setting']}"


def check_results_dir(spec: SweepSpec) -> None:
    """``ValueError`` before anything runs if the sweep's ``results_dir`` keeps results of a
    trial under other settings (a changed budget, file, env or suite): they are neither reused
    nor overwritten."""
    if spec.results_dir is None:
        return
    import itertools

    problems = []
    for run, combo, setting in itertools.product(spec.runs(), spec.hyperparam_combos(), spec.env_configs):
        point = {**run, "env_setting": setting, "hyperparams": combo}
        store = Path(spec.results_dir) / trial_key(spec, point)
        differ = stored_settings_differences(spec, point, store)
        if differ:
            problems.append(f"{store.name} ({', '.join(differ)})")
    if problems:
        raise UserInputError(
            f"results_dir {spec.results_dir!r} holds results made with other settings: "
            f"{'; '.join(problems)}; they would be neither reused nor overwritten: move them "
            "away or choose another results_dir"
        )


def _init_ray(address: str | None, num_cpus: int | None) -> None:

    # tiny trials checkpoint often; Tune's warning about frequent state snapshots is noise here
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    init_ray(address, num_cpus)


def compute_baselines(spec: SweepSpec) -> dict[str, Any]:
    """Benchmark results of the baseline policies on the sweep's suite (deterministic)."""

    policies = standard_policies(None, include=list(spec.baselines))
    data, _ = run_benchmark(policies, spec.make_suite(), command=f"vibrobot sweep ({spec.name})")
    return {"results": data["results"], "suite": data["suite"], "wall_time_s": data["wall_time_s"]}


def _load_or_compute_baselines(spec: SweepSpec, exp: Path) -> dict[str, Any]:
    path = exp / BASELINES_FILE
    if path.exists():
        data = json.loads(path.read_text())
        if set(data.get("results", {})) >= set(spec.baselines):
            return data
    print(
        f"sweep: benchmarking the baselines {spec.baselines} on the suite {spec.suite.get('name')!r}",
        file=sys.stderr,
        flush=True,
    )
    data = compute_baselines(spec)
    path.write_text(json.dumps(data, indent=1))
    return data


def _trainable(spec: SweepSpec, baselines: dict[str, Any]) -> Any:
    # deferred: Ray (ray extra) is optional
    from ray import tune

    overall = {name: res["overall"]["mean_abs_error"] for name, res in baselines["results"].items()}
    fn = tune.with_parameters(run_trial, spec=spec.to_dict(), baselines=overall)
    return tune.with_resources(fn, {"cpu": spec.cpus_per_trial})


class TrialProgress:
    """One line on stderr per trial that ends (the trial, its run, done or failed, the
    count and the time of day): a sweep's progress that a log file keeps, whatever Ray
    Tune's verbosity and whether or not the output is a terminal.  Its hooks are those of a
    ``ray.tune.Callback`` (:func:`_run_config` makes it one; this module does not import Ray)."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.ended = 0

    def _line(self, trial: Any, status: str) -> None:
        self.ended += 1
        point = trial_point(trial.config)
        label = config_label(point["hyperparams"], point["env_setting"], 1, point["algorithm"])
        print(
            f"sweep: {self.ended}/{self.total} trials ended in this session ({time.strftime('%H:%M:%S')}): "
            f"trial {trial.trial_id} ({label}, seed {point['seed']}) {status}",
            file=sys.stderr,
            flush=True,
        )

    def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._line(trial, "done")

    def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
        self._line(trial, "failed after its retries")


def _run_config(spec: SweepSpec, exp: Path, verbose: int) -> Any:
    # deferred: Ray (ray extra) is optional
    from ray import tune

    class TrialProgressCallback(TrialProgress, tune.Callback):
        """:class:`TrialProgress` as a Ray Tune callback."""

    return tune.RunConfig(
        name=exp.name,
        storage_path=str(exp.parent),
        failure_config=tune.FailureConfig(max_failures=spec.max_failures),
        checkpoint_config=tune.CheckpointConfig(num_to_keep=2),
        verbose=verbose,
        callbacks=[TrialProgressCallback(spec.n_trials)],
    )


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str] = "out/sweep",
    address: str | None = None,
    num_cpus: int | None = 2,
    verbose: int = 1,
    command: str = "",
) -> dict[str, Any]:
    """Run a sweep into the experiment folder ``<out_dir>/<spec.name>``; returns the summary
    (also written there, docs/agents_design.md).  Raises ``ValueError`` if that folder
    already holds an experiment (resume it with :func:`resume_sweep`)."""
    # deferred: Ray (ray extra) is optional
    from ray import tune

    check_num_cpus(address, num_cpus, spec.cpus_per_trial)
    check_results_dir(spec)
    exp = Path(out_dir).resolve() / spec.name
    if (exp / SPEC_FILE).exists() or (exp.exists() and tune.Tuner.can_restore(str(exp))):
        raise UserInputError(
            f"{str(exp)!r} already holds a sweep; resume it with "
            f"'vibrobot sweep --resume {exp}' or choose another --out/--name"
        )
    exp.mkdir(parents=True, exist_ok=True)
    (exp / SPEC_FILE).write_text(json.dumps(spec.to_dict(), indent=1))
    _init_ray(address, num_cpus)
    baselines = _load_or_compute_baselines(spec, exp)
    tuner = tune.Tuner(
        _trainable(spec, baselines),
        param_space=spec.param_space(),
        tune_config=tune.TuneConfig(
            max_concurrent_trials=spec.max_concurrent, trial_dirname_creator=_trial_dirname
        ),
        run_config=_run_config(spec, exp, verbose),
    )
    grid = tuner.fit()
    return _finish(spec, exp, grid, baselines, command)


def resume_sweep(
    experiment: str | os.PathLike[str],
    address: str | None = None,
    num_cpus: int | None = 2,
    retry_failed: bool = False,
    command: str = "",
) -> dict[str, Any]:
    """Continue an interrupted sweep from its experiment folder (``Tuner.restore``).

    Finished trials are kept; unfinished ones restart from their latest checkpoint;
    ``retry_failed`` also reruns the trials that had errored.  A sweep that had completed
    is only summarised again.
    """
    # deferred: Ray (ray extra) is optional
    from ray import tune

    exp = Path(experiment).resolve()
    spec_path = exp / SPEC_FILE
    if not spec_path.exists():
        raise UserInputError(f"{str(exp)!r} is not a sweep experiment folder (no {SPEC_FILE})")
    try:
        spec = SweepSpec.from_dict(json.loads(spec_path.read_text()))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, TypeError) as err:
        raise UserInputError(f"{str(spec_path)!r} is not a readable sweep spec: {err}") from None
    check_num_cpus(address, num_cpus, spec.cpus_per_trial)
    _init_ray(address, num_cpus)
    baselines = _load_or_compute_baselines(spec, exp)
    trainable = _trainable(spec, baselines)
    if not tune.Tuner.can_restore(str(exp)):
        raise UserInputError(
            f"{str(exp)!r} has no Ray Tune experiment state to restore (the sweep "
            "was stopped before Tune started); delete the folder and start again"
        )
    tuner = tune.Tuner.restore(
        str(exp),
        trainable=trainable,
        resume_unfinished=True,
        resume_errored=retry_failed,
        restart_errored=False,
    )
    grid = tuner.fit()
    return _finish(spec, exp, grid, baselines, command)


def _finish(
    spec: SweepSpec,
    exp: Path,
    grid: Any,
    baselines: dict[str, Any],
    command: str,
) -> dict[str, Any]:
    failures = {}
    analysis = getattr(grid, "_experiment_analysis", None)
    for trial in getattr(analysis, "trials", []) or []:
        failures[trial.trial_id] = int(getattr(trial, "num_failures", 0) or 0)
    trials = []
    for res in grid:
        point = trial_point(res.config or {})
        metrics = dict(res.metrics or {})
        trial_id = metrics.get("trial_id") or Path(res.path).name.split("_")[0]
        done = bool(metrics.get(DONE_KEY))
        status = "ok" if done and res.error is None else ("error" if res.error is not None else "unfinished")
        trials.append(
            {
                "trial_id": trial_id,
                "algorithm": point["algorithm"],
                "seed": point["seed"],
                "hyperparams": point["hyperparams"],
                "env_setting": point["env_setting"],
                "status": status,
                "error": None if res.error is None else f"{type(res.error).__name__}: {res.error}",
                "failures": failures.get(trial_id, 0),
                "path": str(res.path),
                "num_timesteps": metrics.get("num_timesteps"),
                "train_time_s": metrics.get("train_time_s"),
                "metrics": {k: v for k, v in metrics.items() if "/" in k} if done else {},
            }
        )
    summary = summarize(spec, trials, baselines, exp, command)
    write_outputs(summary, exp)
    return summary
