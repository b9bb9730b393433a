"""One sweep trial, run by Ray Tune: train PPO for one grid point, then benchmark it.

:func:`run_trial` reports Tune checkpoints (the SB3 checkpoint files, then the final model),
so a retried or resumed trial continues from its latest checkpoint; a trial whose training
had finished only reruns the benchmark.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agents.distributed.sweep_spec import SweepSpec

__all__ = ["DONE_KEY", "TrialFailure", "run_trial"]

#: Metric reported by a trial when its benchmark has finished.
DONE_KEY = "benchmark_done"


class TrialFailure(RuntimeError):
    """A trial that cannot finish (e.g. its training was interrupted)."""


def _metrics_flat(results: dict[str, Any]) -> dict[str, float]:
    return {
        f"{group}/{metric}": float(value)
        for group, block in results.items()
        for metric, value in block.items()
    }


def _tune_reporter(tune: Any) -> Callable[..., None]:
    """``report(metrics, model_zip=None)``: report to Tune, with the model (and its
    VecNormalize statistics) as the checkpoint when given."""

    def report(metrics: dict[str, Any], model_zip: Path | None = None) -> None:
        if model_zip is None:
            tune.report(metrics)
            return
        with tempfile.TemporaryDirectory() as tmp:
            for f in (model_zip, model_zip.with_name(model_zip.stem + "_vecnormalize.pkl")):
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
    if (restored / "final_model.zip").exists():
        return restored / "final_model.zip", None, "final_model.zip"
    from agents.rl.model_files import checkpoint_files

    zips = checkpoint_files(restored)
    resume = zips[-1] if zips else None
    return None, resume, None if resume is None else resume.name


def _train(
    sp: SweepSpec,
    config: dict[str, Any],
    work: Path,
    resume: Path | None,
    report: Callable[..., None],
    trial_id: str,
) -> tuple[Path, dict[str, Any]]:
    """Train the trial's PPO; returns the final model and ``{num_timesteps, train_time_s}``."""
    from agents.rl.callbacks import CheckpointReportCallback
    from agents.rl.training import train

    def report_checkpoint(timesteps: int, checkpoint: Path) -> None:
        report({"phase": "training", "timesteps": timesteps}, checkpoint)

    t0 = time.perf_counter()
    hp = sp.hyperparams_for(dict(config.get("hyperparams") or {}), str(config["env_setting"]))
    ppo_dir = work / "ppo"
    every = int(sp.train["checkpoint_freq"])
    # a retry without a checkpoint starts over in the folder of the failed attempt
    result = train(
        hp,
        ppo_dir,
        seed=int(config["seed"]),
        resume=resume,
        overwrite=resume is None,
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
    info = {"num_timesteps": result.num_timesteps, "train_time_s": round(time.perf_counter() - t0, 2)}
    final = Path(result.model_path)
    report({"phase": "trained", **info}, final)
    return final, info


def _benchmark(sp: SweepSpec, final: Path, work: Path) -> tuple[dict[str, Any], float, int]:
    """Benchmark the trained model on the sweep's suite; writes ``benchmark.json``."""
    from agents.evaluation.benchmark import run_benchmark
    from agents.rl.policy import PPOPolicy
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, None)
    policy = PPOPolicy.load(final, v_top=core.scales.velocity)
    t1 = time.perf_counter()
    data, _ = run_benchmark({"ppo": policy}, sp.make_suite(), command=f"vibrobot sweep ({sp.name})")
    (work / "benchmark.json").write_text(json.dumps(data, indent=1))
    return (
        data["results"]["ppo"],
        round(time.perf_counter() - t1, 2),
        int(policy.meta.get("num_timesteps", 0)),
    )


def run_trial(
    config: dict[str, Any],
    spec: dict[str, Any],
    baselines: dict[str, float] | None = None,
    on_phase: Callable[[str, dict[str, Any]], None] | None = None,
) -> None:
    """The Tune function trainable: train PPO for ``config``, then benchmark it.

    ``config`` holds ``seed``, ``env_setting`` and ``hyperparams`` (one grid point);
    ``spec`` is :meth:`SweepSpec.to_dict` and ``baselines`` maps baseline names to their
    overall mean_abs_error (both bound with ``tune.with_parameters``).  ``on_phase(phase,
    config)``, if given, is called when the trial reaches ``"start"`` (before training) and
    ``"trained"`` (before the benchmark): a hook for instrumentation and for the tests' fault
    injection (tests/sweep_faults.py).
    """
    import numba
    from ray import tune

    sp = SweepSpec.from_dict(spec)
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
    tune.report(metrics)
