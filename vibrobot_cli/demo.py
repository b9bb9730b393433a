"""``vibrobot demo``: the paper's prototype from rest, exact ODE, phi0 = pi and pi/2."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

HORIZON = 1500.0
#: steady-state averaging window, see README ("The paper's exact-ODE results")
WINDOW = (1000.0, 1500.0)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the prototype from rest and plot X(t)")
    p.add_argument("--out", default="out/demo", help="output folder (default: out/demo)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vibrobot_env import VibroParams, simulate, steady_state

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = VibroParams.prototype()
    print(f"prototype (eq. 36): eps={params.eps:.4f} alpha={params.alpha:.4f} "
          f"beta={params.beta:.4f} delta={params.delta:g}")
    t = np.linspace(0.0, HORIZON, 30001)
    results = {}
    for label, phi0 in (("pi", math.pi), ("pi/2", math.pi / 2)):
        t0 = time.perf_counter()
        traj = simulate(params, phi0, +1, t)
        elapsed = time.perf_counter() - t0
        v = traj.mean_velocity(*WINDOW)
        v_avg = steady_state(params, phi0, +1).velocity
        results[label] = (traj, v)
        print(f"phi0 = {label:4s}: steady mean velocity (exact ODE, t in [{WINDOW[0]:g}, "
              f"{WINDOW[1]:g}]) = {v:.4f}; averaged model = {v_avg:.4f}; "
              f"{traj.n_switches} stick/slip switches, {elapsed * 1e3:.1f} ms")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed (pip install 'vibrobot[plot]'): no plot written")
        return 0
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, (traj, v) in results.items():
        ax.plot(traj.t, traj.X, label=f"phi0 = {label} (steady V = {v:.2f})")
    ax.set_xlabel("t (dimensionless)")
    ax.set_ylabel("X = (x1 + x2) / 2")
    ax.set_title("Prototype from rest, exact ODE (6)-(8), detuning +1")
    ax.legend()
    fig.tight_layout()
    path = out / "X_t.png"
    fig.savefig(path, dpi=120)
    print(f"wrote {path}")
    return 0
