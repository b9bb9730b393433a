"""One sweep trial, run by Ray Tune: train one algorithm (PPO, SAC, ...) for one grid point,
then benchmark it.

Design notes and rationale: docs/agents_design.md, section ``agents/distributed/sweep_trial.py``.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.benchmarking.benchmark import run_benchmark
from agents.distributed.sweep_spec import SweepSpec, config_label, trial_point
from agents.rl.model_files import checkpoint_files, replay_buffer_path
from agents.rl.policy import SB3Policy
from agents.rl.training import train
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.files import json_safe

__all__ = [
    "DONE_KEY",
    "RESULT_FILE",
    "TrialFailure",
    "run_trial",
    "stored_settings_differences",
    "trial_key",
    "trial_settings",
]

#: The summary of a finished trial in its results folder.
RESULT_FILE = "result.json"

#: The training logs kept with a trial's results (and in its "trained" Tune checkpoint).
TRAINING_LOGS = ("eval_log.csv", "train_info.json")
#: Metric reported by a trial when its benchmark has finished.
DONE_KEY = "benchmark_done"


class TrialFailure(RuntimeError):
    """A trial that cannot finish (e.g. its training was interrupted)."""


def _metrics_flat(results: dict[str, Any]) -> dict[str, float]:
    """``group/metric`` -> value; a metric a group does not define (None: the steady-state
    metrics of a group whose targets never hold still) is left out."""
    return {
        f"{group}/{metric}": float(value)
        for group, block in results.items()
        for metric, value in block.items()
        if value is not None
    }


def _tune_reporter(tune: Any) -> Callable[..., None]:
    """``report(metrics, model_zip=None, logs=())``: report to Tune, with the model (and its
    VecNormalize statistics and replay buffer) and the files ``logs`` as the checkpoint when
    a model is given."""

    def report(metrics: dict[str, Any], model_zip: Path | None = None, logs: tuple[Path, ...] = ()) -> None:

        if model_zip is None:
            tune.report(metrics)
            return
        with tempfile.TemporaryDirectory() as tmp:
            for f in (
                model_zip,
                model_zip.with_name(model_zip.stem + "_vecnormalize.pkl"),
                replay_buffer_path(model_zip),
                *logs,
            ):
                if f.exists():
                    shutil.copy2(f, Path(tmp) / f.name)
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))

    return report


def _restore(tune: Any, work: Path) -> tuple[Path | None, Path | None, str | None]:
    """(final model, SB3 checkpoint to resume from, restored file name) from the latest Tune
    checkpoint of a retried or resumed trial; all None for a fresh trial."""
    ckpt = tune.get_checkpoint()
    if ckpt is None:
        return None, None, None
    restored = work / "restored"
    shutil.rmtree(restored, ignore_errors=True)
    ckpt.to_directory(str(restored))
    for name in ("best_model.zip", "final_model.zip"):
        if (restored / name).exists():
            # a trained model's checkpoint carries its training logs: put them back where
            # the results are stored from (the retry may run in a fresh working folder)
            (work / "training").mkdir(parents=True, exist_ok=True)
            for log in TRAINING_LOGS:
                if (restored / log).exists():
                    shutil.copy2(restored / log, work / "training" / log)
            return restored / name, None, name

    zips = checkpoint_files(restored)
    resume = zips[-1] if zips else None
    return None, resume, None if resume is None else resume.name


def trial_key(sp: SweepSpec, point: dict[str, Any]) -> str:
    """The folder name of a trial's results: ``<algorithm>_seed<seed>``, with the env setting
    and the grid values when the sweep has several."""

    name = f"{point['algorithm'] or sp.algo_of(None)}_seed{point['seed']}"
    extra = (
        config_label(point["hyperparams"], point["env_setting"], len(sp.env_configs))
        if (point["hyperparams"] or len(sp.env_configs) > 1)
        else ""
    )
    return name + (
        "" if not extra else "_" + "".join(c if c.isalnum() or c in "._-=" else "_" for c in extra)
    )


def _train(
    sp: SweepSpec,
    config: dict[str, Any],
    work: Path,
    resume: Path | None,
    report: Callable[..., None],
    trial_id: str,
) -> tuple[Path, dict[str, Any]]:
    """Train the trial's model; returns the model to benchmark (the best on the validation
    episodes, else the final one) and ``{num_timesteps, train_time_s, algorithm}``."""
    # deferred: stable-baselines3 (train extra) is optional
    from agents.rl.callbacks import CheckpointReportCallback

    def report_checkpoint(timesteps: int, checkpoint: Path) -> None:
        report({"phase": "training", "timesteps": timesteps}, checkpoint)

    t0 = time.perf_counter()
    point = trial_point(config)
    hp = sp.hyperparams_for(point["hyperparams"], str(point["env_setting"]), point["algorithm"])
    ppo_dir = work / "training"
    every = int(sp.train["checkpoint_freq"])
    # a retry without a checkpoint starts over in the folder of the failed attempt; one with a
    # checkpoint continues from it, discarding what the failed attempt did after it
    result = train(
        hp,
        ppo_dir,
        seed=int(point["seed"]),
        resume=resume,
        overwrite=True,
        eval_freq=sp.train["eval_freq"],
        n_eval_episodes=sp.train["n_eval_episodes"],
        checkpoint_freq=every,
        progress_bar=False,
        tensorboard=False,
        threads=int(sp.train["threads"]),
        extra_callbacks=[CheckpointReportCallback(ppo_dir / "checkpoints", every, report_checkpoint)],
        references=False,
        command=f"vibrobot sweep ({sp.name}, trial {trial_id})",
    )
    if result.interrupted:
        raise TrialFailure(f"training was interrupted at {result.num_timesteps} timesteps")
    info = {
        "num_timesteps": result.num_timesteps,
        "train_time_s": round(time.perf_counter() - t0, 2),
        "algorithm": hp.algo,
    }
    final = Path(result.model_path)
    best = ppo_dir / "best_model.zip"
    chosen = best if best.exists() else final
    report({"phase": "trained", **info}, chosen, tuple(ppo_dir / log for log in TRAINING_LOGS))
    return chosen, info


def _benchmark(sp: SweepSpec, final: Path, work: Path) -> tuple[dict[str, Any], float, int]:
    """Benchmark the trained model on the sweep's suite; writes ``benchmark.json``."""

    core = VibroBotEngine(1, None)
    policy = SB3Policy.load(final, v_top=core.scales.velocity)
    t1 = time.perf_counter()
    data, _ = run_benchmark({policy.name: policy}, sp.make_suite(), command=f"vibrobot sweep ({sp.name})")
    (work / "benchmark.json").write_text(json.dumps(data, indent=1))
    return (
        data["results"][policy.name],
        round(time.perf_counter() - t1, 2),
        int(policy.meta.get("num_timesteps", 0)),
    )


def trial_settings(sp: SweepSpec, point: dict[str, Any]) -> dict[str, Any]:
    """What a trial's results depend on: its algorithm, zoo entry (with the budget), training
    env, training settings and benchmark suite (JSON-able)."""

    algorithm = point["algorithm"]
    return json_safe(
        {
            "algo": sp.algo_of(algorithm),
            "entry": sp.trial_entry(point["hyperparams"], algorithm),
            "env_config": sp.env_config_for(point["env_setting"], algorithm),
            "train": sp.train,
            "suite": sp.suite,
        }
    )


def stored_settings_differences(sp: SweepSpec, point: dict[str, Any], store: Path) -> list[str]:
    """The settings (top-level keys of :func:`trial_settings`) in which the results kept in
    ``store`` differ from what this sweep would run; empty when they match or are absent."""
    path = store / RESULT_FILE
    if not path.exists():
        return []
    saved = json.loads(path.read_text()).get("settings", {})
    now = trial_settings(sp, point)
    return [k for k in now if saved.get(k) != now[k]]


def _store_results(
    store: Path,
    work: Path,
    model: Path,
    metrics: dict[str, Any],
    point: dict[str, Any],
    settings: dict[str, Any],
) -> None:
    """Copy a finished trial's results into ``store`` (written beside it, then renamed)."""
    tmp = store.with_name(store.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    shutil.copy2(model, tmp / "model.zip")
    shutil.copy2(work / "benchmark.json", tmp / "benchmark.json")
    for name in TRAINING_LOGS:
        if (work / "training" / name).exists():
            shutil.copy2(work / "training" / name, tmp / name)
    record = {
        **point,
        "model": "model.zip",
        "model_selected_from": model.name,
        "metrics": metrics,
        "settings": settings,
    }
    (tmp / RESULT_FILE).write_text(json.dumps(record, indent=1))
    shutil.rmtree(store, ignore_errors=True)
    tmp.rename(store)


def run_trial(
    config: dict[str, Any],
    spec: dict[str, Any],
    baselines: dict[str, float] | None = None,
    on_phase: Callable[[str, dict[str, Any]], None] | None = None,
) -> None:
    """The Tune function trainable: train the trial's algorithm, then benchmark it.

    ``config`` is one trial's point (:func:`agents.distributed.sweep_spec.trial_point`:
    algorithm and seed, env setting, grid values); ``spec`` is :meth:`SweepSpec.to_dict` and
    ``baselines`` maps baseline names to their overall mean_abs_error (both bound with
    ``tune.with_parameters``).  ``on_phase(phase, config)``, if given, is called when the
    trial reaches ``"start"`` (before training) and ``"trained"`` (before the benchmark): a
    hook for instrumentation and for the tests' fault injection (tests/sweep_faults.py).
    """
    import numba

    # deferred: Ray (ray extra) is optional
    from ray import tune

    sp = SweepSpec.from_dict(spec)
    point = trial_point(config)
    store = None if sp.results_dir is None else Path(sp.results_dir) / trial_key(sp, point)
    if store is not None and (store / RESULT_FILE).exists():
        differ = stored_settings_differences(sp, point, store)
        if differ:
            raise TrialFailure(
                f"{str(store)!r} holds results of other settings ({', '.join(differ)}): "
                "not reused and not overwritten; move it away or point results_dir elsewhere"
            )
        saved = json.loads((store / RESULT_FILE).read_text())
        tune.report({**saved["metrics"], "restored_from": "results_dir"})
        return
    threads = int(sp.train["threads"])
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    ctx = tune.get_context()
    work = Path(ctx.get_trial_dir())
    work.mkdir(parents=True, exist_ok=True)
    if on_phase is not None:
        on_phase("start", config)
    report = _tune_reporter(tune)
    final, resume, restored_from = _restore(tune, work)
    info: dict[str, Any] = {}
    if final is None:
        final, info = _train(sp, config, work, resume, report, ctx.get_trial_id())
    elif (work / "training" / "train_info.json").exists():
        # restored after its training: what the training recorded
        trained = json.loads((work / "training" / "train_info.json").read_text())
        info = {
            "num_timesteps": int(trained["num_timesteps"]),
            "train_time_s": float(trained["total_wall_time_s"]),
            "algorithm": trained.get("algorithm"),
        }
    if on_phase is not None:
        on_phase("trained", config)
    results, bench_time, timesteps = _benchmark(sp, final, work)
    metrics = _metrics_flat(results)
    metrics.update(
        {
            "phase": "benchmarked",
            DONE_KEY: True,
            "restored_from": restored_from,
            "num_timesteps": timesteps,
            "benchmark_time_s": bench_time,
            **info,
        }
    )
    for name, value in (baselines or {}).items():
        if value:
            metrics[f"ratio_to_{name}"] = metrics["overall/mean_abs_error"] / value
    if store is not None:
        _store_results(store, work, final, metrics, point, trial_settings(sp, point))
    tune.report(metrics)
