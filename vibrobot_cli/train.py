"""``vibrobot train``: PPO, SAC, ... on VibroBot-v1 from a zoo-style hyperparameter file.

Examples::

    vibrobot train --hyperparams vibrobot --seed 0 --out runs/ppo
    vibrobot train --algo sac --hyperparams vibrobot --seed 0 --out runs/sac
    vibrobot train --algo ppo_lstm --hyperparams vibrobot --seed 0 --out runs/ppo_lstm
    vibrobot train --algo dagger --hyperparams vibrobot_history --seed 0 --out runs/dagger

(``--algo dagger``: a deployable student distilled from the MPC oracle,
:mod:`agents.rl.dagger`, from a file of ``configs/dagger/``; it resumes an interrupted run
found in ``--out`` by itself and takes neither ``--timesteps`` nor ``--resume``.)

(``vibrobot``: configs/<algo>/vibrobot.yaml, shipped with the package; any file path
works too, with ``--algo`` naming its algorithm as in rl-zoo, default: the file's folder name
if it is an algorithm's, else ppo.)  See docs/agents_design.md (sections
``agents/rl/hyperparams.py`` and ``agents/rl/training.py``) for the file format and the files
written.  A non-empty ``--out`` is refused unless
``--resume`` (continue that run: its best model, evaluation history and wall time are kept) or
``--overwrite``; a resume that would replace or cut off later work of the run (later
checkpoints, models or evaluations), or that goes into another run's non-empty folder, is
refused unless ``--overwrite``.  A second run into a folder a run is using is refused (the
folder is locked).  Ctrl-C or SIGTERM saves ``interrupted.zip`` and exits with status 130.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys

from agents.rl import dagger, training
from agents.rl.hyperparams import load_hyperparams
from vibrobot_env.config import load_config
from vibrobot_env.errors import UserInputError


def timesteps(minimum: int):
    """An argparse type: a whole number of timesteps >= ``minimum``, in integer or float
    syntax (``1e6``); inf, nan and fractions are usage errors naming the value."""

    def parse(text: str) -> int:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number of timesteps, got {text!r}") from None
        if not math.isfinite(value) or value != int(value):
            raise argparse.ArgumentTypeError(f"expected a whole, finite number of timesteps, got {text!r}")
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected a number of timesteps >= {minimum}, got {text!r}")
        return int(value)

    return parse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train PPO, SAC, ... (stable-baselines3) on the exact env",
        description=__doc__.splitlines()[0],
    )
    p.add_argument(
        "--algo",
        default=None,
        help="ppo, ppo_lstm (recurrent PPO), sac, td3 or tqc (agents/rl/algorithms.py), or dagger "
        "(agents/rl/dagger.py, files in configs/dagger/); default: the hyperparameter file's "
        "folder name if it is one of these, else ppo",
    )
    p.add_argument(
        "--hyperparams",
        "-c",
        default="vibrobot",
        help="rl-zoo style YAML, or the name of a packaged one in configs/<algo>/ (ppo: "
        "vibrobot, vibrobot_memory, vibrobot_residual, vibrobot_large, vibrobot_memory_large, "
        "vibrobot_no_penalty, vibrobot_history, vibrobot_asymmetric, vibrobot_privileged (a "
        "teacher, not deployable); ppo_lstm: vibrobot; sac: vibrobot; default: vibrobot)",
    )
    p.add_argument(
        "--env-id", default="vibrobot_env/VibroBot-v1", help="entry of the hyperparameter file to use"
    )
    p.add_argument(
        "--env-config",
        default=None,
        help="env config YAML, or the name of a packaged one (default, "
        "domain_randomized, one_period); replaces the file's env_kwargs",
    )
    p.add_argument("--out", "-o", default="runs/ppo", help="output folder (default: runs/ppo)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument(
        "--timesteps",
        "-n",
        type=timesteps(1),
        default=None,
        help="total timesteps (default: n_timesteps of the file)",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="CHECKPOINT.zip",
        help="continue from a checkpoint saved by vibrobot train (into the run's "
        "--out, whose best model and evaluation history are kept, or a new one); the settings "
        "must be the checkpoint's",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the run in a non-empty --out (removes its models, "
        "checkpoints and logs); with --resume, discard the run's work after the checkpoint "
        "(later checkpoints, models, evaluations); without it nothing is removed",
    )
    p.add_argument(
        "--eval-freq",
        type=timesteps(0),
        default=20_000,
        help="evaluate every this many timesteps (0: never; default 20000)",
    )
    p.add_argument("--eval-episodes", type=int, default=32, help="held-out evaluation episodes (default 32)")
    p.add_argument(
        "--checkpoint-freq",
        type=timesteps(0),
        default=100_000,
        help="checkpoint every this many timesteps (0: never; default 100000)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard logs")
    p.add_argument("--verbose", type=int, default=0, help="SB3 verbosity (0, 1, 2)")
    p.set_defaults(func=run)


def run_dagger(args: argparse.Namespace) -> int:
    """``--algo dagger``: :func:`agents.rl.dagger.distil` from a DAgger file."""
    given = [
        flag
        for flag, value in (
            ("--timesteps", args.timesteps),
            ("--resume", args.resume),
            ("--env-config", args.env_config),
        )
        if value is not None
    ]
    if given:
        raise UserInputError(
            f"vibrobot train --algo dagger does not take {', '.join(given)}: the DAgger file sets the "
            "schedule and the student's env, and a run resumes from its own --out"
        )
    spec = dagger.load_dagger_file(args.hyperparams, env_id=args.env_id)
    print(
        f"DAgger: student {spec.student.source}, teacher {spec.teacher}, seed {args.seed}, output {args.out}"
    )
    result = dagger.distil(
        spec.student,
        args.out,
        spec.settings,
        teacher=spec.make_teacher,
        teacher_name=spec.teacher,
        seed=args.seed,
        n_eval_episodes=args.eval_episodes,
        overwrite=args.overwrite,
        threads=args.threads,
    )
    best = result.log[result.best_iteration]
    print(
        f"done: best iteration {result.best_iteration}, validation mean |e|/v_top = "
        f"{float(best['validation_error']):.4f}; model: {result.out / 'best_model.zip'}"
    )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.algo is not None and str(args.algo).lower() == "dagger":
        return run_dagger(args)

    env_config = load_config(args.env_config) if args.env_config else None
    hp = load_hyperparams(args.hyperparams, env_id=args.env_id, env_config=env_config, algo=args.algo)
    command = (
        "vibrobot " + " ".join(shlex.quote(a) for a in sys.argv[1:])
        if sys.argv and sys.argv[0].endswith("vibrobot")
        else "vibrobot train "
        + " ".join(f"{k}={v}" for k, v in sorted(vars(args).items()) if k not in ("func", "command"))
    )
    res = training.train(
        hp,
        args.out,
        seed=args.seed,
        n_timesteps=args.timesteps,
        resume=args.resume,
        overwrite=args.overwrite,
        eval_freq=args.eval_freq,
        n_eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        progress_bar=not args.no_progress,
        tensorboard=not args.no_tensorboard,
        threads=args.threads,
        verbose=args.verbose,
        command=command,
        announce=print,
    )
    ev = res.info.get("eval", {})
    print(
        f"{'interrupted' if res.interrupted else 'done'} after {res.num_timesteps} timesteps, "
        f"{res.wall_time:.0f} s; model: {res.model_path}"
    )
    if ev:
        print(
            f"held-out eval: last mean |e|/v_top = {float(ev['last']['mean_abs_error']):.4f}, "
            f"best = {float(ev['best']['mean_abs_error']):.4f} at {ev['best']['timesteps']} steps"
        )
    if res.info.get("reference_levels"):
        refs = ", ".join(f"{k} {v:.4f}" for k, v in res.info["reference_levels"].items())
        print(f"same eval episodes: {refs}")
    return 130 if res.interrupted else 0
