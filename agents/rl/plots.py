"""The learning curve of a training run (from its ``eval_log.csv``)."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

__all__ = ["plot_learning_curve"]


def plot_learning_curve(
    csv_path: str | os.PathLike[str],
    png_path: str | os.PathLike[str],
    references: dict[str, float] | None = None,
    title: str = "",
) -> Path | None:
    """Eval-log learning curve: tracking error vs timesteps (and wall time); None if matplotlib
    is missing or the log is empty."""
    try:
        # deferred: matplotlib (plot extra) is optional
        import matplotlib

        matplotlib.use("Agg")
        # deferred: matplotlib (plot extra) is optional
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return None
    steps = np.array([float(r["timesteps"]) for r in rows])
    wall = np.array([float(r["wall_time_s"]) for r in rows])
    mae = np.array([float(r["mean_abs_error"]) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, mae, "o-", ms=3, label="PPO (deterministic, held-out eval seeds)")
    refs = dict(references or {})
    if "averaged" in refs:
        refs["0.6 x averaged (target)"] = 0.6 * refs["averaged"]
    for (name, level), style in zip(refs.items(), ("--", ":", "-.", (0, (5, 1, 1, 1))), strict=False):
        ax.axhline(
            level,
            ls=style,
            color="gray" if "target" not in name else "red",
            lw=1,
            label=f"{name}: {level:.3f}",
        )
    ax.set_xlabel("timesteps")
    ax.set_ylabel("mean |v - v_target| / v_top")
    ax.set_yscale("log")
    if steps.size >= 2 and wall[-1] > wall[0]:
        top = ax.secondary_xaxis(
            "top",
            functions=(
                lambda s: np.interp(s, steps, wall / 60.0),
                lambda m: np.interp(m, wall / 60.0, steps),
            ),
        )
        top.set_xlabel("wall time [min]")
    ax.set_title(title or "PPO learning curve")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)
    return Path(png_path)
