"""Regenerate the packaged exact steady-state map of the prototype.

Usage::

    python scripts/make_exact_map.py [--out PATH]

Computes :func:`vibrobot_env.exact_map.compute_velocity_map` for
``VibroParams.prototype()`` with the default grid and settings and writes
``vibrobot_env/data/exact_map_prototype_v<FORMAT_VERSION>.npz`` (or ``--out``).  Prints the
runtime and a summary (key velocities, settling times, convergence, uniqueness).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

from vibrobot_env.exact_map import DATA_FILE, SIGNS, compute_velocity_map, load_velocity_map
from vibrobot_env.params import VibroParams

DEFAULT_OUT = Path(__file__).resolve().parents[1] / "vibrobot_env" / "data" / DATA_FILE


def summary(vmap) -> str:
    lines = []
    g = vmap.phi0_grid
    for s in SIGNS:
        r = vmap.row(s)
        lo, hi = vmap.branch_range(s)
        (p_lo, p_hi), (v_lo, v_hi) = vmap.monotone_part(s)
        lines.append(f"detuning sign {s:+d} (nu = {vmap.params.rotor_speed(s):.6f}):")
        for name, phi in (("pi", math.pi), ("pi/2", math.pi / 2), ("0", 0.0)):
            i = int(np.argmin(np.abs(g - phi)))
            lines.append(
                f"  phi0 = {name:>4}: V = {vmap.velocity(phi, s):+.5f}, "
                f"a = {vmap.amplitude(phi, s):.5f}, settle_time = {vmap.settle_time[r, i]:.0f}, "
                f"converge_time = {vmap.converge_time[r, i]:.0f}"
            )
        lines.append(
            f"  velocity range [{lo:+.5f}, {hi:+.5f}]; monotone part phi0 in "
            f"[{p_lo:.4f}, {p_hi:.4f}] -> V in [{v_lo:+.5f}, {v_hi:+.5f}]"
        )
        lines.append(
            f"  converged {int(vmap.converged[r].sum())}/{g.size}, unique "
            f"{int(vmap.unique[r].sum())}/{g.size}, max settle_time "
            f"{np.max(vmap.settle_time[r]):.0f}, max converge_time "
            f"{np.nanmax(vmap.converge_time[r]):.0f}, max residual "
            f"{np.max(vmap.residual[r]):.2e}, stick-slip at "
            f"{int((vmap.stuck_fraction[r].max(axis=1) > 0).sum())} node(s)"
        )
    lines.append(f"reachable velocity range [v_min, v_max] = [{vmap.v_min:+.5f}, {vmap.v_max:+.5f}]")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output .npz path")
    args = parser.parse_args()
    t0 = time.perf_counter()
    vmap = compute_velocity_map(VibroParams.prototype(), progress=True)
    t_compute = time.perf_counter() - t0
    vmap.save(args.out)
    check = load_velocity_map(args.out)
    assert np.array_equal(check.velocity_grid, vmap.velocity_grid)
    print(summary(vmap))
    print(f"wrote {args.out} ({args.out.stat().st_size} bytes, {vmap.phi0_grid.size} nodes)")
    print(f"runtime: {t_compute:.2f} s compute (incl. JIT load), {time.perf_counter() - t0:.2f} s total")


if __name__ == "__main__":
    main()
