"""Training (PPO, SAC, ...: :mod:`agents.rl.algorithms`) on the batched SB3 adapter:
:func:`train`, read top to bottom.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/training.py``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.algorithms import algorithm, algorithm_class
from agents.rl.hyperparams import Hyperparams, policy_argument
from agents.rl.model_files import (
    build_metadata,
    load_model,
    load_replay_buffer,
    pickled_replay_buffer_path,
    replay_buffer_path,
    save_model,
    save_replay_buffer,
    vecnormalize_from_metadata,
)
from agents.rl.run_folder import RunHistory, locked_run_folder, prepare_output
from agents.rl.run_record import (
    announcement,
    checked_budget,
    reference_levels,
    resume_point,
    run_info,
    summarize_eval_log,
)
from vibrobot_env.files import deep_merge, recorded_config_path

__all__ = ["TrainResult", "TrainingEnvs", "reference_levels", "train"]


@dataclass
class TrainResult:
    """What :func:`train` did: final model path, whether it was interrupted, timings."""

    model_path: Path
    out_dir: Path
    interrupted: bool
    num_timesteps: int
    wall_time: float
    info: dict[str, Any]


@dataclass
class TrainingEnvs:
    """The envs of one training run: the SB3 adapter (``venv``), what the algorithm trains on
    (``train_env``: the adapter or VecNormalize around it), the evaluation env (tracking error
    alone: ``eval_config`` has no control-change penalty) and the velocity/amplitude scales."""

    venv: Any
    train_env: Any
    eval_env: Any
    vecnorm: Any
    eval_config: dict[str, Any]
    v_top: float
    amplitude_scale: float


def make_training_envs(
    hp: Hyperparams, seed: int, n_eval_episodes: int, resume_meta: dict[str, Any] | None
) -> TrainingEnvs:
    """The training envs (copy ``i`` seeded ``seed + i``), VecNormalize (new, or the
    checkpoint's statistics from its metadata when resuming: no pickle is read) and the
    held-out evaluation env."""
    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.vec_env import VecNormalize

    # deferred: stable-baselines3 (train extra) is optional
    from agents.rl.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(hp.n_envs, hp.env_config, seed=seed)
    core = venv.venv.engine
    # the evaluation measures the tracking error alone (no control-change penalty)
    eval_config = deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}})
    eval_env = make_sb3_vec_env(n_eval_episodes, eval_config, seed=EVAL_SEED)
    # rl-zoo's vec_env_wrapper (e.g. the residual on the feedback controller), inside VecNormalize
    train_env = venv
    for wrapper, kwargs in hp.vec_env_wrappers:
        train_env = wrapper(train_env, **kwargs)
        eval_env = wrapper(eval_env, **kwargs)
    vecnorm = None
    if hp.normalize is not None:
        if resume_meta is not None:
            vecnorm = vecnormalize_from_metadata(resume_meta, train_env, source="checkpoint")
        else:
            vecnorm = VecNormalize(train_env, gamma=hp.algo_kwargs.get("gamma", 0.99), **hp.normalize)
        eval_env = VecNormalize(
            eval_env, training=False, norm_obs=vecnorm.norm_obs, norm_reward=False, clip_obs=vecnorm.clip_obs
        )
        train_env = vecnorm
    return TrainingEnvs(
        venv,
        train_env,
        eval_env,
        vecnorm,
        eval_config,
        float(core.scales.velocity),
        float(core.scales.amplitude),
    )


def make_callbacks(
    envs: TrainingEnvs,
    saver: ModelSaver,
    out: Path,
    n_envs: int,
    eval_freq: int,
    n_eval_episodes: int,
    checkpoint_freq: int,
    t_start: float,
    history: RunHistory | None = None,
    extra: list[Any] = (),
    progress_total: int | None = None,
) -> list[Any]:
    """The evaluation (with best-model saving; continuing ``history`` when resuming) and
    checkpoint callbacks, then ``extra``, then plain progress lines up to ``progress_total``
    timesteps (None: none); frequencies are in timesteps (0 disables), converted to calls of
    the ``n_envs``-copy env."""
    # deferred: stable-baselines3 (train extra) is optional
    from agents.rl.callbacks import (
        MetaCheckpointCallback,
        PlainProgressCallback,
        SaveBestCallback,
        SeededEvalCallback,
    )

    save = saver.save

    callbacks: list[Any] = []
    if eval_freq > 0:
        callbacks.append(
            SeededEvalCallback(
                envs.eval_env,
                n_eval_episodes=n_eval_episodes,
                eval_freq=max(1, eval_freq // n_envs),
                log_path=str(out / "eval"),
                deterministic=True,
                verbose=0,
                callback_on_new_best=SaveBestCallback(save, str(out)),
                csv_path=str(out / "eval_log.csv"),
                t_start=t_start,
                history=history,
                warn=False,
                v_top=envs.v_top,
            )
        )
    if checkpoint_freq > 0:
        callbacks.append(
            MetaCheckpointCallback(
                saver.save_checkpoint, max(1, checkpoint_freq // n_envs), str(out / "checkpoints")
            )
        )
    callbacks += list(extra)
    if progress_total is not None:
        callbacks.append(PlainProgressCallback(progress_total, t_start=t_start))
    return callbacks


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises ``KeyboardInterrupt`` (so it saves like Ctrl-C); only
    in the main thread (signal handlers cannot be set elsewhere), restored afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def learn(
    model: Any, callbacks: list[Any], timesteps: int, progress_bar: bool, resumed: bool, log_name: str = "PPO"
) -> bool:
    """``model.learn`` for ``timesteps`` more steps; True if it was interrupted (Ctrl-C or
    SIGTERM)."""
    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.callbacks import CallbackList

    try:
        with sigterm_as_interrupt():
            model.learn(
                total_timesteps=timesteps,
                callback=CallbackList(callbacks),
                progress_bar=progress_bar,
                reset_num_timesteps=not resumed,
                tb_log_name=log_name,
            )
    except KeyboardInterrupt:
        return True
    return False


def resume_replay_buffer(model: Any, checkpoint: str | os.PathLike[str]) -> None:
    """Load the replay buffer saved beside ``checkpoint`` into the off-policy ``model``
    (``ValueError`` naming the file if it is damaged); a warning says so when there is none
    (the run then refills an empty buffer), or only the pickled buffer of an earlier version,
    which is never unpickled."""
    import warnings

    path = replay_buffer_path(checkpoint)
    if path.exists():
        load_replay_buffer(model, path)
        return
    pickled = pickled_replay_buffer_path(checkpoint)
    why = (
        f"{str(pickled)!r} is SB3's pickle of an earlier version, which is not read (a pickle runs code)"
        if pickled.exists()
        else f"{str(path)!r} is missing"
    )
    warnings.warn(
        f"resuming from {str(checkpoint)!r} without a replay buffer ({why}): "
        "the off-policy learner starts again from an empty buffer",
        stacklevel=3,
    )


def build_model(
    hp: Hyperparams, envs: TrainingEnvs, resume: Any, seed: int, device: str, verbose: int, tb: str | None
) -> Any:
    """A new ``hp.algo`` model on ``envs.train_env``, or the one resumed from ``resume`` (with
    its replay buffer, for an off-policy algorithm)."""
    if resume is None:
        return algorithm_class(hp.algo)(
            policy_argument(hp.policy),
            envs.train_env,
            seed=seed,
            device=device,
            verbose=verbose,
            tensorboard_log=tb,
            **hp.algo_kwargs,
        )
    model, _ = load_model(resume, env=envs.train_env, device=device, v_top=envs.v_top, tensorboard_log=tb)
    if algorithm(hp.algo).off_policy:
        resume_replay_buffer(model, resume)
    return model


@dataclass
class ModelSaver:
    """Saves ``model`` with its metadata (the run's wall time and best reward so far) and, for
    the checkpoints of an off-policy run, its replay buffer."""

    model: Any
    hp: Hyperparams
    envs: TrainingEnvs
    seed: int
    extra: dict[str, Any]
    t_start: float
    history: RunHistory
    eval_callback: Any = None  # its best reward, once there is one, else the history's

    def save(self, path: Path) -> Path:
        source = self.history if self.eval_callback is None else self.eval_callback
        best = source.best_mean_reward
        run = {
            "wall_time_s": round(time.perf_counter() - self.t_start, 2),
            "best_mean_reward": best if math.isfinite(best) else None,
        }
        envs = self.envs
        meta = build_metadata(
            self.model,
            self.hp.env_config,
            envs.v_top,
            envs.amplitude_scale,
            envs.vecnorm,
            self.seed,
            {**self.extra, **run},
        )
        return save_model(self.model, path, meta, envs.vecnorm)

    def save_checkpoint(self, path: Path) -> Path:
        saved = self.save(path)
        if algorithm(self.hp.algo).off_policy:
            save_replay_buffer(self.model, replay_buffer_path(saved))
        return saved


def train(
    hyperparams: Hyperparams,
    out_dir: str | os.PathLike[str],
    seed: int = 0,
    n_timesteps: int | None = None,
    resume: str | os.PathLike[str] | None = None,
    eval_freq: int = 20_000,
    n_eval_episodes: int = 32,
    checkpoint_freq: int = 100_000,
    progress_bar: bool = True,
    tensorboard: bool = True,
    threads: int = 1,
    device: str = "cpu",
    verbose: int = 0,
    extra_callbacks: list[Any] | None = None,
    references: bool = True,
    command: str = "",
    overwrite: bool = False,
    announce: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train (or resume) ``hyperparams.algo`` on the SB3 adapter into ``out_dir`` (locked; empty
    unless resuming or ``overwrite``).  ``n_timesteps``: the total budget, a resumed run's
    included; frequencies in timesteps (0 disables); ``announce`` (e.g. ``print``) gets one line
    once every check passed; ``progress_bar``: SB3's on a terminal, else plain lines every 10 %.
    The files written: docs/agents_design.md, section ``agents/rl/training.py``."""
    # deferred: stable-baselines3 and torch (train extra) are optional
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from agents.rl.residual import find_residual  # imports stable-baselines3

    hp = hyperparams  # 1. arguments, output folder, threads, seeds
    budget = hp.n_timesteps if n_timesteps is None else n_timesteps
    total, eval_freq, checkpoint_freq = checked_budget(
        budget, eval_freq, checkpoint_freq, n_eval_episodes, threads
    )
    resume_meta = None if resume is None else resume_point(resume, hp, total)
    out, start_steps = Path(out_dir), 0 if resume_meta is None else int(resume_meta.get("num_timesteps", 0))
    prepare_output(out, resume, overwrite, start_steps, check_only=True)  # again, acted on, under the lock
    with locked_run_folder(out):
        prepare_output(out, resume, overwrite, start_steps)
        if announce is not None:
            announce(announcement(hp, total, seed, out, resume, start_steps))
        history = (
            RunHistory() if resume_meta is None else RunHistory.resume(resume_meta, out, n_eval_episodes)
        )
        # the wall-time origin: earlier sessions of a resumed run count
        t_start = time.perf_counter() - history.wall_time_s
        torch.set_num_threads(int(threads))
        set_random_seed(seed)
        # 2. envs and model
        envs = make_training_envs(hp, seed + start_steps, n_eval_episodes, resume_meta)
        model = build_model(hp, envs, resume, seed, device, verbose, str(out / "tb") if tensorboard else None)
        extra = {
            "hyperparams_file": recorded_config_path(hp.source),
            "hyperparams": hp.raw,
            "command": command,
        }
        if (residual := find_residual(envs.train_env)) is not None:
            extra["residual"] = residual  # SB3Policy.load rebuilds the base controller from it
        saver = ModelSaver(model, hp, envs, seed, extra, t_start, history)
        # 3. callbacks, learning, the final model
        terminal = progress_bar and sys.stdout.isatty()
        callbacks = make_callbacks(
            envs, saver, out, hp.n_envs, eval_freq, n_eval_episodes, checkpoint_freq, t_start, history,
            list(extra_callbacks or []), total if progress_bar and not terminal else None,
        )  # fmt: skip
        saver.eval_callback = callbacks[0] if eval_freq > 0 else None
        t_learn = time.perf_counter()
        interrupted = learn(
            model, callbacks, total - start_steps, terminal, resume is not None, log_name=hp.algo.upper()
        )
        learn_time = time.perf_counter() - t_learn
        final = saver.save(out / ("interrupted" if interrupted else "final_model"))
        # 4. train_info.json
        wall = time.perf_counter() - t_start
        timing = {"learn": learn_time, "total": wall, "session": wall - history.wall_time_s}
        info = run_info(
            hp, model, envs.v_top, command, seed, total, resume, start_steps, interrupted, final, timing
        )
        summarize_eval_log(info, out, n_eval_episodes, envs.eval_config, references and not interrupted)
        (out / "train_info.json").write_text(json.dumps(info, indent=1))
        envs.venv.close()
        return TrainResult(final, out, interrupted, int(model.num_timesteps), wall, info)
