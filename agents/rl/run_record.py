"""What a training run checks before it starts and what it records when it ends.

The checks (:func:`checked_budget`, :func:`resume_point`) raise
:class:`~vibrobot_env.errors.UserInputError` naming the offending value before anything is
written; the record (:func:`run_info`, :func:`summarize_eval_log`) is ``train_info.json``.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
from pathlib import Path
from typing import Any

from agents.controllers import AveragedModelController, ExactMapController, FeedbackController
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.hyperparams import Hyperparams
from agents.rl.model_files import check_compatible, read_metadata
from agents.rl.plots import plot_learning_curve
from agents.rl.run_folder import check_resume_settings
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.engine import default_num_threads
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import json_safe, recorded_config_path

__all__ = [
    "announcement",
    "check_train_arguments",
    "checked_budget",
    "reference_levels",
    "resume_point",
    "run_info",
    "summarize_eval_log",
    "whole_timesteps",
]


def whole_timesteps(value: Any, name: str) -> int:
    """``value`` as an int when it is a whole, finite number (``1e6`` is); ``ValueError``
    naming ``name`` otherwise (inf, nan, fractions, non-numbers)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise UserInputError(f"{name} must be a whole number of timesteps, got {value!r}") from None
    if not math.isfinite(number) or number != int(number):
        raise UserInputError(f"{name} must be a whole, finite number of timesteps, got {value!r}")
    return int(number)


def check_train_arguments(
    total: int, eval_freq: int, n_eval_episodes: int, checkpoint_freq: int, threads: int
) -> None:
    """``ValueError`` for a budget < 1 timestep, negative frequencies, no evaluation episodes
    (when evaluating) or fewer than one thread."""
    if total < 1:
        raise UserInputError(f"the number of timesteps must be >= 1, got {total}")
    for name, value in (("eval_freq", eval_freq), ("checkpoint_freq", checkpoint_freq)):
        if value < 0:
            raise UserInputError(f"{name} must be >= 0 timesteps (0: never), got {value}")
    if eval_freq > 0 and n_eval_episodes < 1:
        raise UserInputError(f"n_eval_episodes must be >= 1, got {n_eval_episodes}")
    if threads < 1:
        raise UserInputError(f"threads must be >= 1, got {threads}")


def checked_budget(
    n_timesteps: Any, eval_freq: Any, checkpoint_freq: Any, n_eval_episodes: int, threads: int
) -> tuple[int, int, int]:
    """``(n_timesteps, eval_freq, checkpoint_freq)`` as whole timesteps, every argument checked."""
    total = whole_timesteps(n_timesteps, "n_timesteps")
    eval_freq = whole_timesteps(eval_freq, "eval_freq")
    checkpoint_freq = whole_timesteps(checkpoint_freq, "checkpoint_freq")
    check_train_arguments(total, eval_freq, n_eval_episodes, checkpoint_freq, threads)
    return total, eval_freq, checkpoint_freq


def resume_point(resume: str | os.PathLike[str], hp: Hyperparams, total: int) -> dict[str, Any]:
    """The checkpoint's metadata after the checks of a resume: its layout, its settings
    against ``hp`` and its timesteps against the budget ``total``."""
    source = f"checkpoint {str(resume)!r}"
    meta = read_metadata(resume)
    check_compatible(meta, source=source)
    check_resume_settings(meta, hp, source)
    done = int(meta.get("num_timesteps", 0))
    if total <= done:
        raise UserInputError(
            f"{source} already has {done} timesteps; the budget ({total}) is the "
            f"total, not the number of further steps: give more than {done}"
        )
    return meta


def announcement(hp: Hyperparams, total: int, seed: int, out: Path, resume: Any, start_steps: int) -> str:
    """The one line that says what a training run does."""
    resuming = "" if resume is None else f", resuming from {resume!s} at {start_steps}"
    return (
        f"training {hp.algo.upper()}: {hp.n_envs} envs, {total} timesteps, seed {seed}, output {out}"
        + resuming
    )


def run_info(
    hp: Hyperparams,
    model: Any,
    v_top: float,
    command: str,
    seed: int,
    total: int,
    resume: Any,
    start_steps: int,
    interrupted: bool,
    final: Path,
    timing: dict[str, float],
) -> dict[str, Any]:
    """``train_info.json`` but for the evaluation's summary: what ran, from where, how long
    (``timing``: ``learn``, ``total`` and ``session`` wall time, s), on what machine."""
    import torch  # deferred: torch (train extra) is optional

    return {
        "command": command,
        "seed": seed,
        "algorithm": hp.algo,
        "hyperparams_file": recorded_config_path(hp.source),
        "hyperparams": json_safe(hp.raw),
        "n_timesteps": total,
        "num_timesteps": int(model.num_timesteps),
        "resumed_from": str(resume) if resume else None,
        "resumed_at": start_steps,
        "interrupted": interrupted,
        "model": final.name,
        **{f"{k}_wall_time_s": round(v, 2) for k, v in timing.items()},
        "torch_threads": torch.get_num_threads(),
        "cpu_count": os.cpu_count(),
        "engine_threads": default_num_threads(),
        "v_top": v_top,
        "env_config": json_safe(hp.env_config),
    }


def reference_levels(env_config: dict[str, Any], n: int) -> dict[str, float]:
    """Mean absolute tracking error of the model-based controllers on the eval episodes (on
    the env without the privileged option, whose Dict rows the controllers do not read: the
    plant, targets and noise are the same)."""
    observation = dict(env_config.get("observation") or {})
    if observation.pop("privileged", None) is not None:
        env_config = {**env_config, "observation": observation}
    core = VibroBotEngine(1, env_config)
    episodes = [Episode(None, EVAL_SEED + i) for i in range(n)]
    out = {}
    for cls in (AveragedModelController, ExactMapController, FeedbackController):
        pol = cls.from_env(core)
        ro = rollout(pol, episodes, env_config)
        out[pol.name] = float(tracking_metrics(ro)["mean_abs_error"].mean())
    return out


def summarize_eval_log(
    info: dict[str, Any], out: Path, n_eval_episodes: int, eval_config: dict[str, Any], references: bool
) -> None:
    """Add the eval log's last and best rows, the reference levels and the learning curve
    to ``info`` (nothing without an eval log)."""
    csv_path = out / "eval_log.csv"
    if not csv_path.exists():
        return
    rows = list(csv.DictReader(open(csv_path)))
    if rows:
        best = min(rows, key=lambda r: float(r["mean_abs_error"]))
        info["eval"] = {
            "last": rows[-1],
            "best": best,
            "n_eval_episodes": n_eval_episodes,
            "eval_seed": EVAL_SEED,
        }
    if references:
        with contextlib.suppress(Exception):
            info["reference_levels"] = reference_levels(eval_config, n_eval_episodes)
    png = plot_learning_curve(csv_path, out / "learning_curve.png", info.get("reference_levels"))
    if png is not None:
        info["learning_curve"] = png.name
