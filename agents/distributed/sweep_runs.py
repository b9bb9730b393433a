"""The finished runs of a sweep's results folder, read and checked for the RL study.

Each run folder (``<algorithm>_seed<seed>/``, :mod:`agents.distributed.sweep_trial`) holds its
``result.json``, ``benchmark.json``, ``eval_log.csv``, ``train_info.json`` and ``model.zip``; a
missing or malformed file is a :class:`~vibrobot_env.errors.UserInputError` naming the run
and the file, and no run may count twice (:func:`check_distinct_runs`).
"""

from __future__ import annotations

import csv
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.distributed.sweep_trial import RESULT_FILE
from agents.rl.model_files import read_metadata
from vibrobot_env.errors import UserInputError

__all__ = ["StudyRun", "check_distinct_runs", "is_number", "load_runs", "training_time"]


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
    "overall/control_changes",
    "overall/sign_changes",
)


def is_number(value: Any) -> bool:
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
        if ("/" in key or key in ("train_time_s", "num_timesteps")) and not is_number(value):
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
        if not isinstance(values, list) or not values or not all(is_number(v) for v in values):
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
