"""``vibrobot reproduce``: the paper's section 4 -- Figs. 3-6, table.md and numbers.json -- and
the paper's model, the corrected model and the exact map side by side (velocity_models.md,
fig_velocity_models.png).

The computation lives in :mod:`vibrobot_env.paper` (definitions of "steady", amplitude etc.
in :mod:`vibrobot_env.paper.exact_runs`); this module only parses options, times the run and
prints the table.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from vibrobot_env.errors import UserInputError

#: Same as vibrobot_env.paper.DEFAULT_N_PERIODS (not imported here: building the parser must
#: not import the package).
DEFAULT_N_PERIODS = 400


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's section 4: Figs. 3-6 (PNG), table.md, numbers.json; "
        "the paper's model vs the corrected model vs the exact map",
        description="Compute every number of the paper's section 4 with the averaged model and "
        "the exact ODE (from rest, detuning +1), write Figs. 3-6 as PNG, DIR/table.md and "
        "DIR/numbers.json, and print the table. Also put the steady velocity of the paper's "
        "averaged model, the corrected averaged model and the exact map side by side, both "
        "detuning signs, with their errors in units of the top speed: DIR/velocity_models.md "
        "(printed) and DIR/fig_velocity_models.png.",
    )
    p.add_argument("--out", default="out/reproduce", help="output folder (default: out/reproduce)")
    p.add_argument(
        "--periods",
        type=int,
        default=DEFAULT_N_PERIODS,
        help=f"length of each exact run from rest, in excitation periods 2π/ν "
        f"(default: {DEFAULT_N_PERIODS}, about 1700 time units)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs (no matplotlib needed)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # deferred: vibrobot_env.paper adds ~0.5 s CPU to every `vibrobot` start (0.7 s; measured
    # after build_parser())
    from vibrobot_env.paper import reproduce, table_markdown, velocity_models_markdown, write_outputs
    from vibrobot_env.paper.exact_runs import DEFAULT_WINDOW

    if args.periods < DEFAULT_WINDOW:
        raise UserInputError(
            f"--periods must be >= {DEFAULT_WINDOW} (the steady-state window), got {args.periods}"
        )
    t0 = time.perf_counter()
    out = Path(args.out)
    rep = reproduce(n_periods=args.periods)
    t_compute = time.perf_counter() - t0
    figures = not args.no_figures
    if figures:
        # deferred: matplotlib (plot extra) is optional
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            print("matplotlib is not installed (pip install 'vibrobot[plot]'): no figures written")
            figures = False
    paths = write_outputs(rep, out, figures=figures)
    elapsed = time.perf_counter() - t0
    print(table_markdown(rep))
    print(velocity_models_markdown(rep.velocity_models))
    for path in paths.values():
        print(f"wrote {path}")
    print(f"computed in {t_compute:.1f} s, total {elapsed:.1f} s")
    return 0
