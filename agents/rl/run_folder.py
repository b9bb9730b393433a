"""The output folder of a training run, and what a resumed run carries over from it.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/run_folder.py``.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.algorithms import algorithm_name
from agents.rl.model_files import (
    checkpoint_files,
    pickled_replay_buffer_path,
    read_metadata,
    replay_buffer_path,
    vecnormalize_path,
)
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import json_safe, writable_folder

__all__ = [
    "LOCK_NAME",
    "RUN_FILES",
    "RunHistory",
    "check_resume_settings",
    "later_work",
    "locked_run_folder",
    "prepare_output",
]

#: What :func:`agents.rl.training.train` writes into its output folder (``*`` globs).
RUN_FILES = (
    "final_model.zip",
    "final_model_vecnormalize.pkl",
    "best_model.zip",
    "best_model_vecnormalize.pkl",
    "interrupted.zip",
    "interrupted_vecnormalize.pkl",
    "checkpoints",
    "eval",
    "eval_log.csv",
    "tb",
    "learning_curve.png",
    "train_info.json",
    "*.tmp.zip",
    "*.pkl.tmp",
    "*.tmp.npz",
)
#: The lock file of a run folder (:func:`locked_run_folder`), ignored by the emptiness check.
LOCK_NAME = ".vibrobot_train.lock"
#: Hyperparameters that may change when resuming (the total budget).
RESUMABLE_KEYS = ("n_timesteps",)


@contextlib.contextmanager
def locked_run_folder(out: Path) -> Iterator[Path]:
    """Create ``out`` and hold an OS lock on ``out/``:data:`LOCK_NAME` for the block;
    ``ValueError`` naming the folder if another run (another process) holds it.  The lock file
    stays (removing it would let a third run lock a file the second still waits on); the
    folder checks ignore it."""
    import filelock

    if out.exists() and not out.is_dir():
        raise UserInputError(f"output folder {str(out)!r} exists and is not a folder")
    writable_folder(out)
    lock = filelock.FileLock(out / LOCK_NAME)
    try:
        lock.acquire(timeout=0)
    except filelock.Timeout:
        raise UserInputError(
            f"output folder {str(out)!r} is in use by another vibrobot train run (it holds "
            f"{str(out / LOCK_NAME)!r}): wait until it ends, or give another --out"
        ) from None
    try:
        yield out
    finally:
        lock.release()


def folder_content(out: Path) -> list[str]:
    """The names in ``out`` but its lock file (empty if it does not exist)."""
    return sorted(p.name for p in out.iterdir() if p.name != LOCK_NAME) if out.is_dir() else []


def is_run_folder_of(out: Path, checkpoint: Any) -> bool:
    """Whether ``checkpoint`` is of the run in ``out``: it lies in ``out`` or
    ``out/checkpoints``, or is a byte-for-byte copy of one of ``out``'s checkpoints (as a Ray
    Tune sweep restores one)."""
    path = Path(checkpoint)
    own = out.resolve()
    if path.resolve().parent in (own, own / "checkpoints"):
        return True
    twin = out / "checkpoints" / path.name
    return twin.is_file() and path.is_file() and twin.read_bytes() == path.read_bytes()


def _steps_of_checkpoint(path: Path) -> int | None:
    try:
        return int(path.name.split("_")[1])
    except (IndexError, ValueError):
        return None


def later_work(out: Path, checkpoint: Any, steps: int) -> list[tuple[str, list[Path]]]:
    """What the run in ``out`` holds beyond ``steps`` timesteps (those of ``checkpoint``),
    which resuming from ``checkpoint`` would replace or cut off: ``(description, files)`` for
    each later checkpoint (with its statistics and replay buffer), a later ``final_model`` or
    ``interrupted`` model (an unreadable one counts), and the evaluations after ``steps``."""

    source = Path(checkpoint).resolve()

    def with_companions(model: Path) -> list[Path]:
        near = (vecnormalize_path(model), replay_buffer_path(model), pickled_replay_buffer_path(model))
        return [model, *(p for p in near if p.exists())]

    found: list[tuple[str, list[Path]]] = []
    for ckpt in checkpoint_files(out / "checkpoints"):
        n = _steps_of_checkpoint(ckpt)
        if n is not None and n > steps and ckpt.resolve() != source:
            found.append((f"checkpoints/{ckpt.name}", with_companions(ckpt)))
    for name in ("final_model.zip", "interrupted.zip"):
        model = out / name
        if not model.is_file() or model.resolve() == source:
            continue
        try:
            n = int(read_metadata(model).get("num_timesteps", 0))
        except (ValueError, TypeError):
            found.append((f"{name} (unreadable)", with_companions(model)))
            continue
        if n > steps:
            found.append((f"{name} ({n} timesteps)", with_companions(model)))
    rows = _later_rows(out / "eval_log.csv", steps)
    if rows:
        found.append((f"{rows} evaluation(s) after {steps} timesteps in eval_log.csv", []))
    return found


def _later_rows(path: Path, steps: int) -> int:
    if not path.is_file():
        return 0
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))[1:]
    later = 0
    for row in rows:
        try:
            later += bool(row) and int(float(row[0])) > steps
        except ValueError:
            later += 1  # a row that cannot be read would be cut off too
    return later


def _remove_run_files(out: Path) -> None:
    for pattern in RUN_FILES:
        for p in out.glob(pattern):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()


def prepare_output(
    out: Path, resume: Any, overwrite: bool, resume_steps: int = 0, check_only: bool = False
) -> None:
    """Create ``out``; refuse a non-empty one unless resuming or ``overwrite`` (which then
    removes an earlier run's files, :data:`RUN_FILES`).  When resuming from ``resume``
    (``resume_steps`` timesteps): refuse, unless ``overwrite``, a non-empty ``out`` that is
    not the checkpoint's run folder (``overwrite``: its run's files are removed) and the
    checkpoint's own folder when it holds :func:`later_work` (``overwrite``: that is removed;
    the evaluations after the checkpoint are cut by :meth:`RunHistory.resume`).  Call it with
    the folder locked (:func:`locked_run_folder`); ``check_only`` refuses as it would, but
    neither creates nor removes anything (to refuse before taking the lock)."""
    if out.exists() and not out.is_dir():
        raise UserInputError(f"output folder {str(out)!r} exists and is not a folder")
    content = folder_content(out)
    if content and resume is None:
        if not overwrite:
            shown = ", ".join(content[:6]) + (", ..." if len(content) > 6 else "")
            raise UserInputError(
                f"output folder {str(out)!r} is not empty ({shown}): give "
                "--resume CHECKPOINT.zip to continue that run, --overwrite to "
                "replace it, or another --out"
            )
        if not check_only:
            _remove_run_files(out)
    elif content and not is_run_folder_of(out, resume):
        if not overwrite:
            raise UserInputError(
                f"output folder {str(out)!r} is not empty and is not the folder of the run "
                f"{str(resume)!r} comes from: resuming there would mix two runs' files; give "
                "an empty or new --out, --overwrite to replace the run in it, or resume into "
                "the checkpoint's own run folder"
            )
        if not check_only:
            _remove_run_files(out)
    elif content:
        later = later_work(out, resume, resume_steps)
        if later and not overwrite:
            raise UserInputError(
                f"resuming from {str(resume)!r} ({resume_steps} timesteps) in {str(out)!r} would "
                "replace or cut off the run's later work: "
                + ", ".join(what for what, _ in later)
                + "; give --overwrite to discard it, or resume into a new --out"
            )
        for _, files in later:
            for p in files:
                if not check_only:
                    p.unlink()
    if not check_only:
        writable_folder(out)


def _flatten(value: Any, prefix: str) -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def _differences(
    recorded: dict[str, Any], given: dict[str, Any], prefix: str, recorded_only: bool = False
) -> list[str]:
    """The flattened keys whose values differ; ``recorded_only`` ignores keys the record
    lacks (an env config key added to the defaults after the checkpoint was written)."""
    a, b = _flatten(json_safe(recorded), prefix), _flatten(json_safe(given), prefix)
    keys = set(a) if recorded_only else set(a) | set(b)
    return [
        f"{k}: checkpoint {a.get(k, '(absent)')!r}, now {b.get(k, '(absent)')!r}"
        for k in sorted(keys)
        if a.get(k, "(absent)") != b.get(k, "(absent)")
    ]


def check_resume_settings(meta: dict[str, Any], hp: Any, source: str) -> None:
    """Raise ``ValueError`` naming every setting of ``hp`` (a
    :class:`agents.rl.hyperparams.Hyperparams`) that contradicts the checkpoint ``meta``:
    the normalisation, the env config, and (when the checkpoint records them) the other
    hyperparameters except :data:`RESUMABLE_KEYS`."""
    problems = []
    trained = algorithm_name(meta.get("algorithm", "PPO"))
    if trained != getattr(hp, "algo", "ppo"):
        problems.append(f"algorithm: the checkpoint is {trained}, the hyperparameters are {hp.algo}'s")
    ckpt_norm = meta.get("normalize")
    if (ckpt_norm is None) != (hp.normalize is None):
        if ckpt_norm is None:
            problems.append(
                "normalize: the checkpoint was trained without VecNormalize, the hyperparameters ask for it"
            )
        else:
            problems.append(
                f"normalize: the checkpoint was trained with VecNormalize "
                f"(norm_obs={ckpt_norm.get('norm_obs')}, norm_reward="
                f"{ckpt_norm.get('norm_reward')}), the hyperparameters have no "
                "normalize (the policy would see raw observations)"
            )
    elif ckpt_norm is not None:
        for key in ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "epsilon"):
            if key in hp.normalize and key in ckpt_norm and json_safe(hp.normalize[key]) != ckpt_norm[key]:
                problems.append(f"normalize.{key}: checkpoint {ckpt_norm[key]!r}, now {hp.normalize[key]!r}")
    if meta.get("env_config") is not None:
        problems += _differences(meta["env_config"], hp.env_config, "env_kwargs.config", recorded_only=True)
    recorded = meta.get("hyperparams")
    if isinstance(recorded, dict) and hp.raw:
        skip = (*RESUMABLE_KEYS, "env_kwargs", "normalize")
        problems += _differences(
            {k: v for k, v in recorded.items() if k not in skip},
            {k: v for k, v in hp.raw.items() if k not in skip},
            "",
        )
    if problems:
        raise UserInputError(
            f"cannot resume from {source}: these settings differ from the "
            "checkpoint's (resume with the hyperparameter file and env config it "
            "was trained with, or start a new run): " + "; ".join(problems)
        )


@dataclass
class RunHistory:
    """What a resumed run continues from (docs/agents_design.md); empty for a new run."""

    wall_time_s: float = 0.0
    best_mean_reward: float = -math.inf
    timesteps: list[int] = field(default_factory=list)
    results: list[list[float]] = field(default_factory=list)
    ep_lengths: list[list[int]] = field(default_factory=list)

    @classmethod
    def resume(cls, meta: dict[str, Any], out: Path, n_eval_episodes: int) -> RunHistory:
        """The history of the run resumed from checkpoint ``meta`` into ``out``.  The best
        score is that of ``out/best_model.zip`` (recorded in its metadata, or the best of the
        checkpoint's record and ``out``'s evaluations), so that only a better evaluation
        replaces it; without a ``best_model.zip`` in ``out`` the first evaluation makes one.
        ``out``'s evaluation history (npz and csv) is truncated to the checkpoint's
        timesteps."""

        steps = int(meta.get("num_timesteps", 0))
        hist = cls(wall_time_s=_number(meta.get("wall_time_s"), 0.0))
        scores = [_number(meta.get("best_mean_reward"), -math.inf)]
        npz = out / "eval" / "evaluations.npz"
        if npz.is_file():
            try:
                with np.load(npz, allow_pickle=False) as z:
                    timesteps = np.asarray(z["timesteps"], dtype=np.int64).reshape(-1)
                    results = np.asarray(z["results"], dtype=np.float64)
                    lengths = np.asarray(z["ep_lengths"], dtype=np.int64)
            except (OSError, KeyError, ValueError) as err:
                raise UserInputError(
                    f"cannot resume into {str(out)!r}: {str(npz)!r} is "
                    f"unreadable ({err}); move it away to start a new history"
                ) from None
            if results.ndim != 2 or len(results) != len(timesteps):
                raise UserInputError(f"cannot resume into {str(out)!r}: {str(npz)!r} is malformed")
            if len(results) and results.shape[1] != n_eval_episodes:
                raise UserInputError(
                    f"cannot resume into {str(out)!r}: its evaluations used "
                    f"{results.shape[1]} episodes, now {n_eval_episodes} "
                    "(--eval-episodes); the best score would not be comparable"
                )
            scores += [float(r.mean()) for r in results]
            keep = timesteps <= steps
            hist.timesteps = timesteps[keep].tolist()
            hist.results = results[keep].tolist()
            hist.ep_lengths = lengths[keep].tolist()
        best = out / "best_model.zip"
        if best.is_file():
            try:
                recorded = read_metadata(best).get("best_mean_reward")
            except ValueError:
                recorded = None
            hist.best_mean_reward = _number(recorded, max(scores))
        _truncate_csv(out / "eval_log.csv", steps)
        return hist


def _number(value: Any, default: float) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return default
    return x if math.isfinite(x) else default


def _truncate_csv(path: Path, steps: int) -> None:
    """Keep the rows of ``eval_log.csv`` up to ``steps`` timesteps (rewritten atomically)."""
    if not path.is_file():
        return
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return
    kept = [rows[0]] + [r for r in rows[1:] if r and int(float(r[0])) <= steps]
    if len(kept) == len(rows):
        return
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        csv.writer(fh).writerows(kept)
    os.replace(tmp, path)
