"""``vibrobot study``: the RL study's statistics from a sweep's results folder.

Example (the README's RL table; after ``vibrobot sweep study``)::

    vibrobot study                       # agents/configs/sweep/study.yaml's results_dir
    vibrobot study --select              # also copy each algorithm's selected model

Reads every finished run in the sweep's ``results_dir`` (no training, no Ray), computes
rliable's IQM with 95 % stratified-bootstrap intervals, performance profiles and learning
curves (:mod:`agents.evaluation.study`), and writes ``study.json``, ``table.md`` and the
figures to ``--out``.  The ratios use the committed benchmark (``--references``), which must
have been run on the same suite.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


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
        default="docs/benchmark/results.json",
        help="benchmark results JSON with the averaged, feedback and oracle rows (default: "
        "docs/benchmark/results.json; 'none' for no ratios)",
    )
    p.add_argument(
        "--select", action="store_true", help="copy each algorithm's selected model to agents/pretrained/"
    )
    p.add_argument(
        "--models-out", default="agents/pretrained", help="where --select writes (default: agents/pretrained)"
    )
    p.add_argument("--reps", type=int, default=2000, help="bootstrap replicates (default 2000)")
    p.add_argument("--no-plots", action="store_true", help="no figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from agents.distributed.sweep_spec import load_sweep
    from agents.evaluation.study import plot_study, select_models, study_report, study_table

    spec = load_sweep(args.sweep_file)
    results = Path(args.results or spec.results_dir or "")
    if not str(results):
        raise ValueError(f"sweep {spec.name!r} has no results_dir; give --results")
    refs = None
    if args.references != "none":
        try:
            refs = json.loads(Path(args.references).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"cannot read --references {args.references!r}: {err}") from None
    expected = {name: list(block["seeds"]) for name, block in spec.algorithms.items()}
    report, curves = study_report(
        results, refs, expected, n_validation=int(spec.train["n_eval_episodes"]), reps=args.reps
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
