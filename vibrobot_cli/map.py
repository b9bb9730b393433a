"""``vibrobot map``: the exact steady-state map over phi0 x sign x Delta x eps, as Ray tasks.

Examples::

    vibrobot map --delta 0.5,1,1.5 --eps 0.04:0.06:3 --out out/map       # local Ray, 2 CPUs
    vibrobot map --delta 1 --eps 0.0523 --n-phi 41 --address auto        # on a running cluster

One Ray task per (Delta, eps) pair runs :func:`vibrobot_env.exact_map.compute_velocity_map`;
each map is written in the package's ``.npz`` format (version 1) under
``OUT/exact_map/`` with the disk-cache file name, so ``OUT`` works as ``VIBROBOT_CACHE_DIR``,
plus ``OUT/index.json`` and ``OUT/map_grid.png`` (see :mod:`agents.distributed.map_grid`).  A rerun
skips the maps already there.  Needs the ``ray`` extra.  Exit status: 0 when every map was
computed, 1 when some task failed (the others are written; rerun to complete), 2 for a usage
error (e.g. ``--num-cpus 0``, reported before Ray starts), 130 when interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from agents.distributed import map_grid
from vibrobot_cli.arguments import positive_int
from vibrobot_env.errors import UserInputError
from vibrobot_env.exact_map import MapSettings, resolve_grid
from vibrobot_env.params import VibroParams


def parse_values(text: str, name: str) -> list[float]:
    """``"a,b,c"`` or ``"lo:hi:n"`` (n values, ends included) -> floats."""
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            lo, hi, n = float(parts[0]), float(parts[1]), int(parts[2])
            if n < 1:
                raise ValueError
            if n == 1:
                return [lo]
            return [lo + (hi - lo) * i / (n - 1) for i in range(n)]
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UserInputError(f"--{name} must be a comma-separated list or lo:hi:n, got {text!r}") from None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "map",
        help="exact steady-state map over a (Delta, eps) grid, as Ray tasks",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("--delta", default="1", help="detuning magnitudes Delta: a,b,c or lo:hi:n (default: 1)")
    p.add_argument(
        "--eps", default=None, help="friction scales eps: a,b,c or lo:hi:n (default: the prototype's)"
    )
    p.add_argument("--alpha", type=float, default=None, help="alpha (default: the prototype's)")
    p.add_argument("--beta", type=float, default=None, help="beta (default: the prototype's)")
    p.add_argument(
        "--n-phi",
        type=int,
        default=None,
        help="uniform phi0 grid of this many nodes on [0, pi] (default: the package's 161-node grid)",
    )
    p.add_argument(
        "--max-periods",
        type=int,
        default=None,
        help="steady-state horizon in excitation periods (default 5000)",
    )
    p.add_argument(
        "--chunk-periods", type=int, default=None, help="periods per convergence chunk (default 5)"
    )
    p.add_argument(
        "--no-uniqueness",
        action="store_true",
        help="skip the alternative starts of the uniqueness check (4x faster)",
    )
    p.add_argument("--out", "-o", default="out/map", help="output folder (default: out/map)")
    p.add_argument(
        "--address",
        default=None,
        help="join a running Ray cluster ('auto' or HEAD_IP:6379); default: a local Ray instance",
    )
    p.add_argument(
        "--num-cpus",
        type=positive_int,
        default=2,
        help="CPUs of the local Ray instance (default 2; ignored with --address)",
    )
    p.add_argument(
        "--no-progress", action="store_true", help="no progress (a bar on a terminal, else a line per map)"
    )
    p.add_argument("--no-plot", action="store_true", help="skip map_grid.png")
    p.set_defaults(func=run)


def plot_grid(index: dict, maps: list, path: Path) -> Path | None:
    """v_max and v_min vs Delta, one line per eps; None without matplotlib."""
    # deferred: matplotlib (plot extra) is optional
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for eps in index["eps"]:
        rows = [m for m in index["maps"] if m["eps"] == eps]
        d = [m["delta"] for m in rows]
        (line,) = ax.plot(d, [m["v_max"] for m in rows], "o-", ms=4, label=f"eps = {eps:.4g}: v_max")
        ax.plot(
            d,
            [m["v_min"] for m in rows],
            "s--",
            ms=4,
            color=line.get_color(),
            label=f"eps = {eps:.4g}: v_min",
        )
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel("detuning magnitude Delta")
    ax.set_ylabel("reachable steady velocity (exact ODE)")
    ax.set_title(f"exact steady-state map, {index['n_phi']} phi0 nodes x 2 signs per point")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(args: argparse.Namespace) -> int:
    # deferred: Ray (ray extra) is optional; imported here to refuse its absence early
    try:
        import ray  # noqa: F401
    except ImportError as err:
        raise UserInputError(
            f"vibrobot map needs Ray ({err}); install the extra: pip install -e '.[ray]'"
        ) from None

    proto = VibroParams.prototype()
    deltas = parse_values(args.delta, "delta")
    eps = parse_values(args.eps, "eps") if args.eps else [proto.eps]
    try:
        base = VibroParams(
            eps=proto.eps,
            alpha=proto.alpha if args.alpha is None else args.alpha,
            beta=proto.beta if args.beta is None else args.beta,
            delta=proto.delta,
        )
    except ValueError as err:
        raise UserInputError(f"--alpha/--beta: {err}") from None
    kw = {}
    if args.max_periods is not None:
        kw["max_periods"] = args.max_periods
    if args.chunk_periods is not None:
        kw["chunk_periods"] = args.chunk_periods
    if args.no_uniqueness:
        kw["check_uniqueness"] = False
    try:
        settings = MapSettings(**kw)
    except ValueError as err:
        raise UserInputError(f"--max-periods/--chunk-periods: {err}") from None
    if args.n_phi is not None:
        try:
            resolve_grid(None, args.n_phi)
        except ValueError as err:
            raise UserInputError(f"--n-phi: {err}") from None
    t0 = time.perf_counter()
    index = map_grid.compute_map_grid(
        deltas,
        eps,
        args.out,
        base=base,
        n_phi=args.n_phi,
        settings=settings,
        address=args.address,
        num_cpus=args.num_cpus,
        progress=not args.no_progress,
    )
    out = Path(args.out)
    print(
        f"{len(index['maps'])} map(s) of {index['n_phi']} phi0 nodes x 2 signs in "
        f"{out / 'exact_map'} ({time.perf_counter() - t0:.1f} s); index {out / 'index.json'}"
    )
    for m in index["maps"]:
        flag = (
            ""
            if m["converged"] == m["n_nodes"]
            else f"  ({m['n_nodes'] - m['converged']} node(s) not converged)"
        )
        print(
            f"  Delta = {m['delta']:<8.4g} eps = {m['eps']:<8.4g} v in [{m['v_min']:+.4f}, "
            f"{m['v_max']:+.4f}]{flag}"
        )
    if not args.no_plot and index["maps"]:
        index, maps = map_grid.load_map_grid(out)
        png = plot_grid(index, maps, out / "map_grid.png")
        if png is not None:
            print(f"wrote {png}")
    n_jobs = len(deltas) * len(eps)
    if len(index["maps"]) < n_jobs:
        print(
            f"{n_jobs - len(index['maps'])} of {n_jobs} map task(s) failed (see the warnings "
            "above); rerun the same command to compute the missing ones",
            file=sys.stderr,
        )
        return 1
    return 0
