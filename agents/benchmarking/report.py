"""The benchmark results as a rich table and as PNG plots."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.rollout import Rollout

__all__ = ["DISPLAY_NAMES", "markdown_statistics_table", "markdown_table", "plot_results", "results_table"]


def _num(value: float | None, fmt: str) -> str:
    """``value`` formatted, or an en dash for a metric the group does not define."""
    return "–" if value is None else format(value, fmt)


def results_table(data: dict[str, Any]) -> Any:
    """A rich Table: one row per policy and group (+ overall)."""
    from rich.table import Table

    suite = data["suite"]
    table = Table(
        title=f"vibrobot benchmark '{suite['name']}' (v_top = {suite['v_top']:.3f}; "
        f"errors / v_top; settling band {suite['settle_band']:g})"
    )
    for col, just in (
        ("policy", "left"),
        ("group", "left"),
        ("mean |e|", "right"),
        ("x averaged", "right"),
        ("steady |e|", "right"),
        ("settle t", "right"),
        ("settled", "right"),
        ("changes", "right"),
        ("sign flips", "right"),
        ("collisions", "right"),
        ("max |x2-x1|", "right"),
    ):
        table.add_column(col, justify=just)
    groups = [g["name"] for g in suite["groups"]] + ["overall"]
    for pi, (pname, res) in enumerate(data["results"].items()):
        for gi, gname in enumerate(groups):
            r = res[gname]
            ratio = data["ratio_to_averaged"].get(pname, {}).get(gname)
            style = "bold" if gname == "overall" else None
            table.add_row(
                pname if gi == 0 else "",
                gname,
                f"{r['mean_abs_error']:.4f}",
                "" if ratio is None else f"{ratio:.2f}",
                _num(r["steady_state_error"], ".4f"),
                _num(r["settling_time"], ".0f"),
                "–" if r["settled_fraction"] is None else f"{100 * r['settled_fraction']:.0f}%",
                f"{r['control_changes']:.1f}",
                f"{r['sign_changes']:.1f}",
                f"{r['collisions']:.0f}",
                f"{r['max_deflection']:.1f}",
                style=style,
                end_section=gi == len(groups) - 1 and pi < len(data["results"]) - 1,
            )
    return table


#: Display names of the registry's policies in the README table.
DISPLAY_NAMES = {
    "averaged": "AveragedModelController",
    "exact_map": "ExactMapController",
    "feedback": "FeedbackController",
    "feedback_averaged": "FeedbackController, averaged feedforward",
    "ppo": "PPO (study's selected run)",
    "ppo_memory": "PPO + error integral (study's selected run)",
    "sac": "SAC (study's selected run)",
    "ppo_residual": "PPO residual on FeedbackController (study's selected run)",
    "ppo_large": "PPO, 256-256 network (study's selected run)",
    "ppo_memory_large": "PPO + error integral, 256-256 network (study's selected run)",
    "dagger": "DAgger student of the oracle, history 4 (selected run)",
    "switched": "DAgger student, then FeedbackController (selected run)",
    "switched_ensemble": "4 DAgger students averaged, then FeedbackController (selected run)",
    "distilled": "one student distilled from the 4 averaged (selected run)",
    "switched_distilled": "the distilled student, then FeedbackController (selected run)",
    "corrected": "CorrectedAveragedController",
    "averaged_mpc": "AveragedMPCController",
    "corrected_mpc": "CorrectedMPCController",
    "oracle": "MPCOracle (a bound, privileged)",
    "random": "RandomPolicy",
    "constant": "ConstantPolicy",
}


def markdown_table(data: dict[str, Any]) -> str:
    """The README's benchmark table: mean |e| per group and overall, the ratios, the steady
    state error, control changes per episode, collisions and the largest spring deflection."""
    groups = [g["name"] for g in data["suite"]["groups"]]
    ratio_keys = [k for k in ("ratio_to_averaged", "ratio_to_oracle") if k in data]
    head = [
        "policy",
        *groups,
        "overall [95 % CI]",
        *(("× averaged" if k == "ratio_to_averaged" else "× oracle") for k in ratio_keys),
        "steady-state error",
        "control changes / episode",
        "collisions",
        r"max \|x2 − x1\|",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, res in data["results"].items():
        cells = [DISPLAY_NAMES.get(name, name)]
        cells += [f"{res[g]['mean_abs_error']:.4f}" for g in groups]
        lo, hi = data["statistics"][name]["mean_abs_error_ci"]["overall"]
        cells.append(f"{res['overall']['mean_abs_error']:.4f} [{lo:.4f}, {hi:.4f}]")
        for key in ratio_keys:
            r = data[key].get(name, {}).get("overall")
            cells.append("" if r is None else f"{r:.2f}")
        o = res["overall"]
        cells += [
            _num(o["steady_state_error"], ".3f"),
            f"{o['control_changes']:.1f}",
            f"{o['collisions']:.0f}",
            f"{o['max_deflection']:.1f} l",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_statistics_table(data: dict[str, Any]) -> str:
    """The README's table of what the benchmark resolves, per policy: the paired difference
    of overall mean |e| from the feedback controller and from the averaged controller with
    its 95 % CI and verdict (``lower``, ``higher``, ``tie``), the overall mean |e| of each
    perturbation replicate and its standard error, and collisions per 1000 episodes (all
    replicates) with the exact binomial 95 % CI."""
    refs = [r for r in ("feedback", "averaged") if r in data["results"]]
    k = data["replicates"]["k"]
    head = [
        "policy",
        *(f"− {DISPLAY_NAMES.get(r, r)} [95 % CI]" for r in refs),
        f"overall of {k} replicates (standard error)",
        "collisions / 1000 episodes [95 % CI]",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in data["results"]:
        cells = [DISPLAY_NAMES.get(name, name)]
        for ref in refs:
            c = data["comparisons"][name][ref]["overall"]
            if name == ref:
                cells.append("")
                continue
            cells.append(f"{c['difference']:+.4f} [{c['ci'][0]:+.4f}, {c['ci'][1]:+.4f}] {c['verdict']}")
        rep = data["statistics"][name]["replicates"]["overall"]
        values = ", ".join(f"{v:.4f}" for v in rep["mean_abs_error"])
        cells.append(f"{values} ({rep['standard_error']:.5f})")
        rate = data["statistics"][name]["collision_rate"]
        cells.append(f"{rate['per_1000']:.1f} [{rate['ci'][0]:.1f}, {rate['ci'][1]:.1f}]")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _plot_group(ax: Any, ro: Rollout, group: dict[str, Any], result: dict[str, Any], window: int) -> None:
    """One group's panel: steady velocity vs target (constant targets), else velocity and
    target vs time for the first two episodes."""
    if group["kind"] == "constant":
        tgt = ro.target[:, -1]
        v = ro.velocity[:, -window:].mean(axis=1)
        lim = [min(tgt.min(), v.min()) - 0.2, max(tgt.max(), v.max()) + 0.2]
        ax.plot(lim, lim, color="gray", lw=0.8, ls="--", label="v = target")
        ax.plot(tgt, v, "o", ms=4, label=f"steady mean velocity (last {window} steps)")
        ax.set_xlabel("target velocity")
        ax.set_ylabel("mean velocity")
    else:
        t = np.arange(ro.velocity.shape[1])
        for i in range(min(2, ro.n_episodes)):
            (line,) = ax.plot(t, ro.velocity[i], lw=1.2, label=f"velocity, episode {i}")
            ax.plot(t, ro.target[i], ls="--", lw=1.0, color=line.get_color(), label=f"target, episode {i}")
        ax.set_xlabel("control step")
        ax.set_ylabel("mean velocity per interval")
    ax.set_title(
        f"{group['name']} ({group['plant']}): mean |e| = {result['mean_abs_error']:.3f}", fontsize=10
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_results(
    rollouts: dict[str, dict[str, Rollout]], data: dict[str, Any], out_dir: str | Path
) -> list[Path]:
    """PNG plots: per policy ``velocity_<policy>.png`` (steady velocity vs target for the
    constant groups, velocity and target vs time for the first episodes of the step groups),
    and ``steady_velocity_vs_target.png`` comparing all policies.  Returns the paths written
    (none without matplotlib)."""
    try:
        # deferred: matplotlib (plot extra) is optional
        import matplotlib

        matplotlib.use("Agg")
        # deferred: matplotlib (plot extra) is optional
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    window = int(data["suite"]["steady_window"])
    written = []
    groups = data["suite"]["groups"]
    for pname, by_group in rollouts.items():
        rows = math.ceil(len(groups) / 2)
        fig, axes = plt.subplots(rows, 2, figsize=(11, 3.6 * rows), squeeze=False)
        for ax, g in zip(axes.flat, groups, strict=False):
            _plot_group(ax, by_group[g["name"]], g, data["results"][pname][g["name"]], window)
        for ax in list(axes.flat)[len(groups) :]:
            ax.set_visible(False)
        fig.suptitle(f"{pname}: mean velocity vs target")
        written.append(_save(fig, out / f"velocity_{pname}.png", plt))
    const = [g["name"] for g in groups if g["kind"] == "constant"]
    if const:
        fig, axes = plt.subplots(1, len(const), figsize=(5.5 * len(const), 4.5), squeeze=False)
        for ax, gname in zip(axes.flat, const, strict=True):
            lim = None
            for pname, by_group in rollouts.items():
                ro = by_group[gname]
                tgt = ro.target[:, -1]
                v = ro.velocity[:, -window:].mean(axis=1)
                order = np.argsort(tgt)
                ax.plot(tgt[order], v[order], "o-", ms=3, lw=1, label=pname)
                lim = [tgt.min(), tgt.max()] if lim is None else lim
            ax.plot(lim, lim, color="gray", lw=0.8, ls="--")
            ax.set_xlabel("target velocity")
            ax.set_ylabel("steady mean velocity")
            ax.set_title(gname)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        written.append(_save(fig, out / "steady_velocity_vs_target.png", plt))
    return written
