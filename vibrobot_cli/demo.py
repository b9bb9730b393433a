"""``vibrobot demo``: the paper's prototype from rest, exact ODE, phi0 = pi and pi/2.

"Steady" is defined as in :func:`vibrobot_env.paper.measure_exact`: from the first
excitation period after which every run of 20 consecutive period means (up to the end of the
run) spreads by at most 1e-4 of its mean.  The steady velocity is the mean over that window.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from vibrobot_env import UserInputError, VibroParams, steady_state


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the prototype from rest and plot X(t)")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.add_argument("--periods", type=int, default=400, help="excitation periods to simulate")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # deferred: vibrobot_env.paper adds ~0.5 s CPU to every `vibrobot` start (0.7 s; measured
    # after build_parser())
    from vibrobot_env.paper import measure_exact

    if args.periods < 40:
        raise UserInputError(f"--periods must be >= 40, got {args.periods}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = VibroParams.prototype()
    print(
        f"prototype (eq. 36): eps={params.eps:.4f} alpha={params.alpha:.4f} "
        f"beta={params.beta:.4f} delta={params.delta:g}; detuning sign +1, from rest"
    )
    runs = {}
    for label, phi0 in (("pi", math.pi), ("pi/2", math.pi / 2)):
        t0 = time.perf_counter()
        run_ = measure_exact(params, phi0, +1, n_periods=args.periods)
        elapsed = time.perf_counter() - t0
        runs[label] = run_
        window = (
            f"steady window t in [{run_.steady_start:.0f}, {run_.steady_end:.0f}]"
            if run_.steady
            else "NOT steady within the horizon: mean of the last 20 periods"
        )
        print(
            f"phi0 = {label:4s}: exact ODE steady mean velocity V = {run_.velocity:.4f} "
            f"({window}); averaged model V = {steady_state(params, phi0, +1).velocity:.4f}; "
            f"{run_.n_switches} contact switches, {elapsed * 1e3:.0f} ms"
        )
    # deferred: matplotlib (plot extra) is optional
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install 'vibrobot[plot]'): no plot written")
        return 0
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, run_ in runs.items():
        ax.plot(run_.t, run_.X, label=f"phi0 = {label}: steady V = {run_.velocity:.3f}")
        if run_.steady:
            ax.axvline(run_.steady_start, ls=":", lw=0.8, color=ax.lines[-1].get_color())
    ax.set_xlabel("t (dimensionless)")
    ax.set_ylabel("X = (x1 + x2) / 2")
    ax.set_title("Prototype from rest, exact ODE (6)-(8), detuning +1 (dotted: steady from)")
    ax.legend()
    fig.tight_layout()
    path = out / "X_t.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
    return 0
