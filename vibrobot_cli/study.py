"""``vibrobot study``: the RL study's statistics from a sweep's results folder.

Example (the README's RL table; after ``vibrobot sweep study``)::

    vibrobot study                       # configs/sweep/study.yaml's results_dir
    vibrobot study --select              # also copy each algorithm's selected model

Reads every finished run in the sweep's ``results_dir`` (no training, no Ray), computes
rliable's IQM with 95 % stratified-bootstrap intervals, performance profiles and learning
curves (:mod:`agents.study`), and writes ``study.json``, ``table.md`` and the
figures to ``--out``.  The ratios use the committed benchmark (``--references``), which must
have been run on the same suite.  The default results folder and references are the
checkout's (``docs/...``): relative to the working directory, or, when they are not there,
to the source checkout the package runs from; otherwise the command says what to pass.
Progress lines go to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import agents
from vibrobot_cli.arguments import positive_int
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import configs_root

#: The default of ``--references`` (relative to the checkout).
DEFAULT_REFERENCES = "docs/benchmark/results.json"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "study",
        help="statistics of the RL study (IQM, CIs, profiles, curves)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("sweep_file", nargs="?", default="study", help="the study's sweep YAML (default: study)")
    p.add_argument("--results", default=None, help="results folder (default: the sweep file's results_dir)")
    p.add_argument("--out", "-o", default="docs/rl_study", help="output folder (default: docs/rl_study)")
    p.add_argument(
        "--references",
        default=None,
        help="benchmark results JSON with the averaged, feedback and oracle rows (default: "
        "docs/benchmark/results.json; 'none' for no ratios)",
    )
    p.add_argument(
        "--select", action="store_true", help="copy each algorithm's selected model to agents/pretrained/"
    )
    p.add_argument(
        "--models-out", default="agents/pretrained", help="where --select writes (default: agents/pretrained)"
    )
    p.add_argument("--reps", type=positive_int, default=2000, help="bootstrap replicates (default 2000)")
    p.add_argument("--no-plots", action="store_true", help="no figures")
    p.set_defaults(func=run)


def checkout_root() -> Path | None:
    """The source checkout the package runs from (an editable install, with the committed
    ``docs/``), or None (e.g. installed from a wheel)."""
    root = Path(agents.__file__).resolve().parent.parent
    return root if (root / "pyproject.toml").is_file() and (root / "docs").is_dir() else None


def checkout_default(relative: str, option: str, what: str) -> Path:
    """A default path of the checkout: ``relative`` to the working directory if it is there,
    else in the package's checkout (said on stderr); ``UserInputError`` saying what to pass
    otherwise."""
    path = Path(relative)
    if path.exists():
        return path
    root = checkout_root()
    if root is not None and (root / relative).exists():
        print(f"vibrobot study: {option}: using the checkout's {root / relative}", file=sys.stderr)
        return root / relative
    raise UserInputError(
        f"the default {option} {relative!r} is not in the working directory {str(Path.cwd())!r} "
        f"(nor in a source checkout of the package): give {option} {what}"
    )


def results_folder(args: argparse.Namespace, spec) -> Path:
    """``--results``, else the sweep file's ``results_dir`` (relative to the working
    directory; for a sweep file shipped in the package, also to its checkout)."""
    if args.results:
        return Path(args.results)
    if not spec.results_dir:
        raise UserInputError(f"sweep {spec.name!r} has no results_dir; give --results")
    results = Path(spec.results_dir)
    packaged = spec.source and Path(spec.source).is_relative_to(configs_root().resolve())
    if results.exists() or not packaged:
        return results
    try:
        relative = results.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return results
    return checkout_default(relative, "--results", "RESULTS_DIR (the folder of the sweep's finished runs)")


def run(args: argparse.Namespace) -> int:
    # deferred: agents.study and sweep_spec (jsonschema) add ~0.15 s CPU to every `vibrobot`
    # start (0.7 s), measured after build_parser()
    from agents.distributed.sweep_spec import load_sweep
    from agents.study import plot_study, select_models, study_report, study_table

    spec = load_sweep(args.sweep_file)
    results = results_folder(args, spec)
    refs = None
    refs_name = None
    if args.references != "none":
        given = args.references is not None
        path = (
            Path(args.references)
            if given
            else checkout_default(
                DEFAULT_REFERENCES,
                "--references",
                "RESULTS.json (vibrobot benchmark --out DIR writes DIR/results.json) or --references none",
            )
        )
        refs_name = f"--references {str(path)!r}"
        try:
            refs = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise UserInputError(f"cannot read {refs_name}: {err}") from None
    expected = {name: list(block["seeds"]) for name, block in spec.algorithms.items()}
    report, curves = study_report(
        results,
        refs,
        expected,
        n_validation=int(spec.train["n_eval_episodes"]),
        reps=args.reps,
        progress=lambda line: print(f"vibrobot study: {line}", file=sys.stderr, flush=True),
        references_name=refs_name or "the reference benchmark",
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "study.json").write_text(json.dumps(report, indent=1) + "\n")
    table = study_table(report)
    (out / "table.md").write_text(table)
    print(table)
    for name, block in report["algorithms"].items():
        if block["missing_seeds"]:
            print(f"{name}: runs not finished yet for seeds {block['missing_seeds']}")
    if not args.no_plots:
        for path in plot_study(report, curves, out):
            print(f"wrote {path}")
    if args.select:
        for path in select_models(report, results, args.models_out):
            print(f"selected model: {path}")
    print(f"wrote {out / 'study.json'}, {out / 'table.md'}")
    return 0
