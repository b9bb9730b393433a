"""Plot the exact steady-state map against the averaged theory and print the error table.

Usage::

    python scripts/plot_exact_map.py [--out out/exact_map.png]

Writes a two-panel figure (steady velocity and spring amplitude versus phi0, both detuning
signs, exact ODE vs the averaged equations (28)-(29)) and prints, as Markdown, where and by how
much the averaged model is off.  Needs matplotlib.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.paper import compare_with_averaged, comparison_markdown, plot_exact_vs_averaged


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out") / "exact_map.png")
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    vmap = exact_velocity_map()
    fig, (ax_v, ax_a) = plt.subplots(1, 2, figsize=(12, 4.5), constrained_layout=True)
    plot_exact_vs_averaged(ax_v, vmap, quantity="velocity")
    plot_exact_vs_averaged(ax_a, vmap, quantity="amplitude")
    ax_v.set_title("Steady average velocity: exact ODE (6)-(8) vs averaged theory")
    ax_a.set_title("Steady spring amplitude")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=130)
    print(f"wrote {args.out}")
    phis = (math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi)
    print()
    print(comparison_markdown(compare_with_averaged(vmap, phis)))
    print()
    print(comparison_markdown(compare_with_averaged(vmap, (0.0, math.pi / 6, math.pi / 3))))


if __name__ == "__main__":
    main()
