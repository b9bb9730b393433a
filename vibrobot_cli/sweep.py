"""``vibrobot sweep``: PPO, SAC, ... over seeds x hyperparameters x env settings on Ray Tune, benchmarked.

Examples::

    vibrobot sweep default                    # configs/sweep/default.yaml, local Ray, 2 CPUs
    vibrobot sweep my_sweep.yaml --address auto   # a sweep file; join a running cluster
    vibrobot sweep --resume out/sweep/default     # continue an interrupted sweep

Writes into the experiment folder ``<out>/<name>``: Ray Tune's state and one folder per trial,
``sweep_results.json``, ``sweep_table.txt`` and ``sweep.png`` (see docs/agents_design.md,
section ``agents/distributed/sweep.py``).
Exit status (the scheme of every ``vibrobot`` command): 0 when every trial succeeded, 1 when
some failed (after their retries; the results of the others are written), 2 for a usage or
input error (a malformed sweep file, ``--num-cpus 0``: reported before Ray starts), 130 when
the sweep was interrupted (resume it).
Needs the ``ray`` extra (``pip install -e ".[train,ray]"``).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from vibrobot_cli.arguments import positive_int
from vibrobot_env.errors import UserInputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="RL sweep over algorithms x seeds x hyperparameters x env settings (Ray Tune), benchmarked",
        description=__doc__.splitlines()[0],
    )
    p.add_argument(
        "sweep_file",
        nargs="?",
        default=None,
        help="sweep YAML, or the name of a packaged one (default, smoke = "
        "configs/sweep/*.yaml); not with --resume",
    )
    p.add_argument(
        "--resume",
        default=None,
        metavar="EXPERIMENT_DIR",
        help="continue the sweep in this experiment folder (Tuner.restore)",
    )
    p.add_argument(
        "--retry-failed", action="store_true", help="with --resume: also rerun the trials that had failed"
    )
    p.add_argument(
        "--out",
        "-o",
        default="out/sweep",
        help="parent of the experiment folder (default: out/sweep); on a multi-node "
        "cluster it must be on a filesystem shared by all nodes",
    )
    p.add_argument(
        "--name", default=None, help="experiment folder name (default: the file's 'name', else its stem)"
    )
    p.add_argument(
        "--address",
        default=None,
        help="join an existing Ray cluster ('auto', or HEAD_IP:6379); default: start a local Ray instance",
    )
    p.add_argument(
        "--num-cpus",
        type=positive_int,
        default=2,
        help="CPUs of the local Ray instance (default 2; ignored with --address)",
    )
    p.add_argument("--seeds", default=None, help="override the seeds: N (0..N-1) or 0,1,2")
    p.add_argument(
        "--timesteps",
        "-n",
        type=positive_int,
        default=None,
        help="override the timesteps per trial (an integer >= 1, e.g. 100000 or 1e5)",
    )
    p.add_argument(
        "--max-concurrent", type=int, default=None, help="override resources.max_concurrent (trials at once)"
    )
    p.add_argument(
        "--max-failures",
        type=int,
        default=None,
        help="override failure.max_failures (retries of a crashing trial)",
    )
    p.add_argument("--quiet", action="store_true", help="less Ray Tune output")
    p.set_defaults(func=run)


def _seeds(text: str) -> int | list[int]:
    try:
        if "," in text:
            return [int(s) for s in text.split(",") if s.strip()]
        return int(text)
    except ValueError:
        raise UserInputError(
            f"--seeds must be N or a comma-separated list of integers, got {text!r}"
        ) from None


def _last_line(text: str | None) -> str:
    lines = [ln.strip() for ln in (text or "").splitlines() if ln.strip()]
    return lines[-1] if lines else ""


def _resume(args: argparse.Namespace, command: str) -> dict:
    """``vibrobot sweep --resume``: the settings a sweep was started with cannot change."""
    # deferred: agents.distributed.sweep (with jsonschema) adds ~0.15 s CPU to every
    # `vibrobot` start (0.7 s), measured after build_parser()
    from agents.distributed.sweep import resume_sweep

    if args.sweep_file:
        raise UserInputError("give either a sweep file or --resume, not both")
    fixed = [
        f"--{k.replace('_', '-')}"
        for k in ("seeds", "timesteps", "name", "max_concurrent", "max_failures")
        if getattr(args, k) is not None
    ]
    if fixed:
        raise UserInputError(
            f"{', '.join(fixed)} cannot be changed when resuming (the sweep "
            "keeps the settings it was started with)"
        )
    return resume_sweep(
        args.resume,
        address=args.address,
        num_cpus=args.num_cpus,
        retry_failed=args.retry_failed,
        command=command,
    )


def _start(args: argparse.Namespace, command: str, console) -> dict:
    """``vibrobot sweep FILE``: the file's sweep with the command line's overrides."""
    # deferred: as in _resume (~0.15 s CPU at every `vibrobot` start)
    from agents.distributed.sweep import parse_sweep, run_sweep
    from agents.distributed.sweep_spec import read_sweep_file

    if not args.sweep_file:
        raise UserInputError("a sweep file is required (or --resume EXPERIMENT_DIR)")
    data, path = read_sweep_file(args.sweep_file)
    if args.seeds is not None:
        data["seeds"] = _seeds(args.seeds)
    if args.timesteps is not None:
        data["n_timesteps"] = args.timesteps
    if isinstance(data.get("algorithms"), dict):
        # the overrides replace every algorithm's own seeds and budget too
        for block in data["algorithms"].values():
            if isinstance(block, dict):
                if args.seeds is not None:
                    block["seeds"] = data["seeds"]
                if args.timesteps is not None:
                    block["n_timesteps"] = data["n_timesteps"]
    if args.name is not None:
        data["name"] = args.name
    if args.max_concurrent is not None:
        data.setdefault("resources", {})["max_concurrent"] = args.max_concurrent
    if args.max_failures is not None:
        data.setdefault("failure", {})["max_failures"] = args.max_failures
    try:
        spec = parse_sweep(data, path.parent, name=path.stem, source=str(path.resolve()))
    except ValueError as err:
        raise UserInputError(f"sweep file {str(path)!r}: {err}") from None
    if spec.algorithms:
        shape = ", ".join(f"{name} x {len(b['seeds'])} seeds" for name, b in spec.algorithms.items())
    else:
        shape = (
            f"{len(spec.seeds)} seeds x {len(spec.hyperparam_combos())} "
            f"hyperparameter sets x {len(spec.env_configs)} env settings"
        )
    console.print(
        f"sweep '{spec.name}': {spec.n_trials} trials ({shape}), "
        f"{spec.cpus_per_trial:g} CPU each, max_failures {spec.max_failures}"
    )
    verbose = 0 if args.quiet else 1
    return run_sweep(
        spec, args.out, address=args.address, num_cpus=args.num_cpus, verbose=verbose, command=command
    )


def run(args: argparse.Namespace) -> int:
    from rich.console import Console  # deferred: rich.console takes ~0.1 s to import

    # deferred: as in _resume (~0.15 s CPU at every `vibrobot` start)
    from agents.distributed.sweep import sweep_table

    # deferred: Ray (ray extra) is optional; imported here to refuse its absence early
    try:
        import ray.tune  # noqa: F401
    except ImportError as err:
        raise UserInputError(
            f"vibrobot sweep needs Ray Tune ({err}); install the extra: pip install -e '.[train,ray]'"
        ) from None

    console = Console()
    if console.width < 140:
        console = Console(width=140)
    command = "vibrobot " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    summary = _resume(args, command) if args.resume else _start(args, command, console)
    exp = Path(summary["experiment_path"])
    console.print(sweep_table(summary))
    for t in summary["trials"]:
        if t["status"] == "error":
            console.print(
                f"[red]trial {t['trial_id']} ({t['label']}, seed {t['seed']}) failed "
                f"after {t['failures']} failure(s): {_last_line(t['error'])}[/red]"
            )
        elif t["failures"]:
            console.print(
                f"[yellow]trial {t['trial_id']} ({t['label']}, seed {t['seed']}) "
                f"succeeded after {t['failures']} failure(s)[/yellow]"
            )
    console.print(
        f"{summary['n_ok']}/{summary['n_trials']} trials ok, {summary['n_error']} "
        f"failed, {summary['n_unfinished']} unfinished; wrote {exp}/sweep_results.json, "
        "sweep_table.txt, sweep.png"
    )
    if summary["n_unfinished"]:
        console.print(
            f"[yellow]sweep interrupted; resume with: vibrobot sweep --resume "
            f"{shlex.quote(str(exp))}[/yellow]"
        )
        return 130
    return 1 if summary["n_error"] else 0
