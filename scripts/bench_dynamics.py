"""Speed of the exact stick-slip core, against the scipy reference, in one run.

Prints, at the prototype parameters in steady motion (phi0 = pi, detuning +1):

* periods per second of the fast core on one thread (``advance``, no sampling);
* periods per second of the scipy reference (solve_ivp DOP853, rtol 1e-11, tests/reference_solver.py);
* their ratio (both timed in this run);
* periods per second of the batched stepper at N = 1, 64 and 1024 on all cores;
* the largest deviation of the core from the reference over t in [0, 1000] from rest, and
  the relative deviation of X(1000);
* cold start (numba compiles, empty cache) and warm start (cache populated) of a first
  ``simulate`` call, each in a fresh interpreter.

Usage: ``python scripts/bench_dynamics.py [--quick]``
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from reference_solver import reference_advance, reference_simulate  # noqa: E402

from vibrobot_env import VibroParams, advance, advance_batch, rest_state, simulate  # noqa: E402

START_SNIPPET = (
    "import time; t0 = time.perf_counter()\n"
    "import numpy as np\n"
    "from vibrobot_env import VibroParams, simulate\n"
    "t1 = time.perf_counter()\n"
    "simulate(VibroParams.prototype(), np.pi, 1, np.linspace(0, 10, 11))\n"
    "t2 = time.perf_counter()\n"
    "print(f'{t1 - t0:.3f} {t2 - t1:.3f}')\n"
)


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def start_times() -> dict[str, tuple[float, float]]:
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("cold", "warm"):
            res = subprocess.run(
                [sys.executable, "-c", START_SNIPPET], env=env, check=True, capture_output=True, text=True
            )
            imp, first = (float(x) for x in res.stdout.split())
            out[label] = (imp, first)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="shorter timings")
    args = parser.parse_args()
    quick = args.quick
    params = VibroParams.prototype()
    nu = params.rotor_speed(+1)
    period = 2 * np.pi / nu
    speeds = [[nu, nu]]
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, numpy {np.__version__}"
    )
    steady = advance(params, rest_state(params, np.pi, +1), speeds, 500 * period).state

    # --- fast core, one thread
    n_core = 20_000 if quick else 100_000
    t_core = best_of(lambda: advance(params, steady, speeds, n_core * period), 3)
    core_pps = n_core / t_core

    # --- scipy reference, from the same steady state
    n_ref = 20 if quick else 60
    t_ref = best_of(
        lambda: reference_advance(
            params.eps, params.alpha, params.beta, steady, np.array(speeds), np.array([n_ref * period])
        ),
        1,
    )
    ref_pps = n_ref / t_ref
    print(f"fast core, 1 thread      : {core_pps:12,.0f} periods/s")
    print(f"scipy reference (DOP853) : {ref_pps:12,.1f} periods/s")
    print(f"ratio core / reference   : {core_pps / ref_pps:12,.0f} x")

    # --- batched, all cores
    for n in (1, 64, 1024):
        states = np.tile(steady, (n, 1))
        advance_batch(params, states, speeds, [period])  # compile / warm
        per = max(1, (50_000 if quick else 400_000) // n)
        t_b = best_of(lambda states=states, per=per: advance_batch(params, states, speeds, [per * period]), 2)
        print(f"batched N = {n:5d}         : {n * per / t_b:12,.0f} periods/s")

    # --- accuracy against the reference over [0, 1000] from rest
    t = np.linspace(0.0, 1000.0, 2001)
    t0 = time.perf_counter()
    ref = reference_simulate(params.eps, params.alpha, params.beta, nu, nu, 0.0, np.pi, t)
    t_ref_full = time.perf_counter() - t0
    t0 = time.perf_counter()
    traj = simulate(params, np.pi, +1, t)
    t_core_full = time.perf_counter() - t0
    x_ref = 0.5 * (ref["x1"] + ref["x2"])
    dev = max(
        np.abs(traj.X - x_ref).max(), np.abs(traj.v1 - ref["v1"]).max(), np.abs(traj.v2 - ref["v2"]).max()
    )
    rel_x = abs(traj.X[-1] - x_ref[-1]) / abs(x_ref[-1])
    print(f"max |core - reference| on X, v1, v2 over t in [0, 1000]: {dev:.2e}")
    print(f"relative deviation of X(1000): {rel_x:.2e}  (X(1000) = {traj.X[-1]:.6f})")
    print(f"t in [0, 1000] with 2001 samples: core {t_core_full * 1e3:.1f} ms, reference {t_ref_full:.2f} s")

    # --- cold / warm start
    starts = start_times()
    for label, (imp, first) in starts.items():
        print(f"{label} start: import vibrobot_env {imp:.2f} s, first simulate() {first:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
