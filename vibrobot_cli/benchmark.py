"""``vibrobot benchmark``: every policy on a fixed, seeded tracking suite on the exact env.

Prints a rich table, writes ``results.json`` (schema in :mod:`agents.benchmarking.schema`) and
PNG plots of the mean velocity vs the target per policy into ``--out``, which is created and
checked for writing before the suite runs.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from vibrobot_cli.arguments import positive_int
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import writable_folder

#: Replicates per episode of the committed benchmark (``docs/benchmark/results.json``) and of
#: ``--quick``.
DEFAULT_REPLICATES = 2
QUICK_REPLICATES = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    from agents.benchmarking.registry import POLICY_NAMES

    p = sub.add_parser(
        "benchmark", help="benchmark all policies on the tracking suite", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--suite",
        default=None,
        help="suite YAML, or the name of a packaged suite (full, default, quick; default: full, "
        "configs/benchmark/full.yaml)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a fast check: the small suite (6 episodes per group, 1 replicate) and the MPC rows "
        "with a lighter plan search (one cross-entropy pass of 64 samples after a target change, "
        "16 in a transient; agents.controllers.mpc_common.QUICK_SEARCH)",
    )
    p.add_argument(
        "--replicates",
        type=positive_int,
        default=None,
        metavar="K",
        help=f"run every episode K times, replicates 1..K-1 perturbed (default {DEFAULT_REPLICATES}, "
        f"with --quick {QUICK_REPLICATES})",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help="processes that run the rollouts (default: the CPUs this process may use; 1: all in "
        "this process); the results are the same bit for bit with any N",
    )
    p.add_argument(
        "--ppo",
        default=None,
        metavar="MODEL.zip",
        help="the PPO row's model (default: agents/pretrained/ppo.zip, the RL study's selection)",
    )
    p.add_argument(
        "--model",
        action="append",
        default=[],
        metavar="NAME=MODEL.zip",
        help="the model of a trained row (ppo, ppo_memory, sac, ppo_residual, ppo_large, "
        "ppo_memory_large, dagger, distilled; switched: the DAgger student it switches with the feedback "
        "controller; switched_ensemble: a folder of students, averaged, switched the same way; "
        "distilled: one student distilled from that ensemble; switched_distilled: it, switched; "
        "default: agents/pretrained/NAME.zip, switched: dagger.zip, switched_ensemble: the "
        "folder dagger_ensemble, switched_distilled: distilled.zip)",
    )
    p.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="NAME=MODEL.zip",
        help="a row of your own for a model saved by vibrobot train (any algorithm, a DAgger "
        "student, a model with the observation options), named NAME; repeatable. It runs with "
        "the env options its metadata records, next to the rows --policies selects. A folder "
        "of model zips is the ensemble of them (the mean of their actions)",
    )
    p.add_argument(
        "--no-rl", "--no-ppo", dest="no_rl", action="store_true", help="leave the trained rows out"
    )
    p.add_argument(
        "--no-mpc",
        action="store_true",
        help="leave the model-predictive rows out (averaged_mpc, corrected_mpc, oracle: most of "
        "the full suite's time)",
    )
    p.add_argument("--policies", default=None, help=f"comma-separated subset of: {', '.join(POLICY_NAMES)}")
    p.add_argument("--out", "-o", default="out/benchmark", help="output folder (default: out/benchmark)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument(
        "--study",
        default=None,
        metavar="STUDY.json",
        help="show the RL study's results (every run and the IQM aggregates, e.g. "
        "docs/rl_study/study.json from vibrobot study) and exit",
    )
    p.set_defaults(func=run)


def trained_models(args: argparse.Namespace, include: list[str] | None, console: Any) -> dict[str, Path]:
    """The model file of each trained row to run: ``--model NAME=PATH`` / ``--ppo``, else the
    packaged ones (a missing packaged model is left out with a note; a missing given one is
    an error)."""
    from agents.benchmarking.registry import TRAINED_NAMES, packaged_models

    if args.no_rl:
        return {}
    given: dict[str, Path] = {}
    for item in args.model:
        name, sep, path = item.partition("=")
        if not sep or name not in TRAINED_NAMES:
            raise UserInputError(
                f"--model {item!r}: expected NAME=MODEL.zip with NAME one of {list(TRAINED_NAMES)}"
            )
        given[name] = Path(path)
    if args.ppo:
        given["ppo"] = Path(args.ppo)
    for name, path in given.items():
        if not path.exists():
            raise UserInputError(f"--model {name}: {str(path)!r} does not exist")
    models = {**packaged_models(), **given}
    wanted = [n for n in TRAINED_NAMES if include is None or n in include]
    for name in wanted:
        if name not in models:
            console.print(f"[yellow]no model for {name} (agents/pretrained/{name}.zip); left out[/yellow]")
    return {n: Path(models[n]) for n in wanted if n in models}


def agent_models(args: argparse.Namespace, taken: tuple[str, ...]) -> dict[str, Path]:
    """The ``--agent NAME=MODEL.zip`` rows: NAME must be new (not a standard row's name nor
    given twice) and the file (or an ensemble's folder) must exist."""
    agents: dict[str, Path] = {}
    for item in args.agent:
        name, sep, path = item.partition("=")
        name = name.strip()
        if not sep or not name or not path:
            raise UserInputError(f"--agent {item!r}: expected NAME=MODEL.zip")
        if name in taken or name in agents:
            raise UserInputError(
                f"--agent {item!r}: the name {name!r} is taken (a standard row or another --agent); "
                "choose another"
            )
        if not Path(path).exists():
            raise UserInputError(f"--agent {name}: {path!r} does not exist")
        agents[name] = Path(path)
    return agents


def show_study(path: str) -> int:
    """Print a study.json's table and every run's numbers."""
    import json
    from pathlib import Path

    from agents.study import study_table

    try:
        report = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UserInputError(f"cannot read --study {path!r}: {err}") from None
    if report.get("schema") != "vibrobot-rl-study":
        raise UserInputError(f"--study {path!r} is not a study.json written by vibrobot study")
    print(study_table(report))
    for name, block in report["algorithms"].items():
        for r in block["runs"]:
            print(
                f"{name:<12} seed {r['seed']:<3} overall {r['overall_error']:.4f}  steady "
                f"{r['steady_state_error']:.4f}  collisions {r['collisions']}  validation "
                f"{r['validation_error_of_model']:.4f}  {r['train_time_s'] / 60:.1f} min"
            )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.study:
        return show_study(args.study)
    from rich.console import Console

    from agents.benchmarking.benchmark import run_benchmark, usable_cpus
    from agents.benchmarking.registry import POLICY_NAMES, PREDICTIVE_NAMES, TRAINED_NAMES, standard_policies
    from agents.benchmarking.report import plot_results, results_table
    from agents.benchmarking.suite import full_suite, load_suite

    console = Console()
    if console.width < 130:
        console = Console(width=130)
    include = None if args.policies is None else [s.strip() for s in args.policies.split(",") if s.strip()]
    if include is not None and not include:
        raise UserInputError(
            f"--policies {args.policies!r} names no policy; give a "
            f"comma-separated subset of: {', '.join(POLICY_NAMES)}"
        )
    # the output folder is checked before the suite runs, not after
    out = writable_folder(args.out, "--out folder")
    if args.suite:
        suite = load_suite(args.suite)
    else:
        suite = full_suite(quick=args.quick)
    replicates = args.replicates or (QUICK_REPLICATES if args.quick else DEFAULT_REPLICATES)
    workers = args.workers or usable_cpus()
    # the trained rows run their exported actors (agents.rl.exported_actor): no torch
    models = trained_models(args, include, console)
    agents = agent_models(args, tuple(POLICY_NAMES))
    if include is not None:
        include = [n for n in include if n not in TRAINED_NAMES or n in models]
        if not include:
            raise UserInputError(
                f"--policies {args.policies!r}: there is no model for the trained rows it names"
            )
    if args.no_mpc:
        include = [n for n in (include or POLICY_NAMES) if n not in PREDICTIVE_NAMES]
        if not include:
            raise UserInputError("--no-mpc leaves no policy to run")
    if include is None:
        include = [n for n in POLICY_NAMES if n not in TRAINED_NAMES or n in models]
    policies = standard_policies(None, include, models=models, quick_mpc=args.quick)
    if agents:
        from agents.rl.ensemble import load_trained_policy

        policies.update({name: load_trained_policy(path) for name, path in agents.items()})
    command = "vibrobot " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    started = time.perf_counter()
    if console.is_terminal:
        with console.status("benchmark") as status:

            def progress(p: str, g: str) -> None:
                status.update(f"benchmark: {p} on {g} ({time.perf_counter() - started:.0f} s so far)")

            data, rollouts = run_benchmark(policies, suite, command, progress, replicates, workers=workers)
    else:  # a log file, CI, a notebook: one plain line per run, flushed

        def progress(p: str, g: str) -> None:
            print(f"benchmark: {p} on {g} ({time.perf_counter() - started:.0f} s so far)", flush=True)

        data, rollouts = run_benchmark(policies, suite, command, progress, replicates, workers=workers)
    console.print(results_table(data))
    if data["suite"]["name"] != "default":
        console.print("[dim]the targets below refer to the default suite[/dim]")
    for name, t in data["targets"].items():
        if t["ratio"] is not None:
            mark = "[green]met[/green]" if t["met"] else "[red]NOT met[/red]"
            console.print(
                f"target {name}: mean |e| = {t['ratio']:.2f} x averaged (required <= {t['max_ratio']}) {mark}"
            )
    path = out / "results.json"
    path.write_text(json.dumps(data, indent=1))
    console.print(f"wrote {path} ({data['wall_time_s']:.0f} s)")
    if not args.no_plots:
        for p in plot_results(rollouts, data, out):
            console.print(f"wrote {p}")
    return 0
