"""The summary of a sweep: seed statistics per configuration, the table, the plot, the files."""

from __future__ import annotations

import io
import itertools
import json
import os
import time
from pathlib import Path
from typing import Any

from agents.benchmarking.schema import METRICS
from agents.distributed.sweep_spec import SweepSpec, config_label
from vibrobot_env.files import json_safe

__all__ = [
    "PLOT_FILE",
    "RESULTS_FILE",
    "SCHEMA_VERSION",
    "TABLE_FILE",
    "plot_sweep",
    "summarize",
    "sweep_table",
    "write_outputs",
]

SCHEMA_VERSION = 1
RESULTS_FILE = "sweep_results.json"
TABLE_FILE = "sweep_table.txt"
PLOT_FILE = "sweep.png"


def _stats(values: list[float]) -> dict[str, Any]:
    import numpy as np

    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0, "values": []}
    return {
        "mean": float(v.mean()),
        "std": float(v.std(ddof=1)) if v.size > 1 else None,
        "min": float(v.min()),
        "max": float(v.max()),
        "n": int(v.size),
        "values": [float(x) for x in v],
    }


def summarize(
    spec: SweepSpec,
    trials: list[dict[str, Any]],
    baselines: dict[str, Any],
    experiment_path: str | os.PathLike[str] = "",
    command: str = "",
) -> dict[str, Any]:
    """Group trials by configuration (hyperparameters x env setting) and compute the seed
    statistics; returns the ``sweep_results.json`` content (docs/agents_design.md)."""

    groups = [g["name"] for g in spec.suite["groups"]] + ["overall"]
    base_res = baselines.get("results", {})
    n_set = len(spec.env_configs)
    configs = []
    algorithms = list(spec.algorithms) or [None]
    for algorithm, combo, sname in itertools.product(algorithms, spec.hyperparam_combos(), spec.env_configs):
        label = config_label(combo, sname, n_set, algorithm)
        mine = sorted(
            (
                t
                for t in trials
                if t["hyperparams"] == combo and t["env_setting"] == sname and t.get("algorithm") == algorithm
            ),
            key=lambda t: t["seed"],
        )
        for t in mine:
            t["label"] = label
        ok = [t for t in mine if t["status"] == "ok"]
        block = {
            g: {
                m: _stats([t["metrics"][f"{g}/{m}"] for t in ok if f"{g}/{m}" in t["metrics"]])
                for m in METRICS
            }
            for g in groups
        }
        ratio_to = {}
        for name, res in base_res.items():
            ref = res["overall"]["mean_abs_error"]
            if ref > 0:
                ratio_to[name] = _stats([t["metrics"]["overall/mean_abs_error"] / ref for t in ok])
        configs.append(
            {
                "label": label,
                "algorithm": algorithm,
                "hyperparams": combo,
                "env_setting": sname,
                "seeds": [t["seed"] for t in ok],
                "n_ok": len(ok),
                "failed_seeds": [t["seed"] for t in mine if t["status"] == "error"],
                "unfinished_seeds": [t["seed"] for t in mine if t["status"] == "unfinished"],
                "metrics": block,
                "ratio_to": ratio_to,
            }
        )
    counts = {s: sum(t["status"] == s for t in trials) for s in ("ok", "error", "unfinished")}
    return {
        "schema": "vibrobot-sweep",
        "schema_version": SCHEMA_VERSION,
        "name": spec.name,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "command": command,
        "experiment_path": str(experiment_path),
        "complete": counts["unfinished"] == 0 and len(trials) == spec.n_trials,
        "metrics": list(METRICS),
        "groups": groups,
        "baselines": {
            name: {g: {m: res[g][m] for m in METRICS} for g in groups} for name, res in base_res.items()
        },
        "configs": configs,
        "trials": [
            {k: v for k, v in t.items() if k != "metrics"}
            | {"overall": {m: t["metrics"].get(f"overall/{m}") for m in METRICS} if t["metrics"] else None}
            for t in sorted(trials, key=lambda t: (t.get("label", ""), t["seed"]))
        ],
        "n_trials": spec.n_trials,
        "n_ok": counts["ok"],
        "n_error": counts["error"],
        "n_unfinished": spec.n_trials - counts["ok"] - counts["error"],
    }


def _pm(stats: dict[str, Any], fmt: str = ".4f") -> str:
    if stats["mean"] is None:
        return "—"
    text = format(stats["mean"], fmt)
    return text if stats["std"] is None else f"{text} ± {format(stats['std'], fmt)}"


def sweep_table(summary: dict[str, Any]) -> Any:
    """A rich Table: one row per configuration (mean ± std over seeds) and per baseline."""
    from rich.table import Table

    table = Table(
        title=f"vibrobot sweep '{summary['name']}': benchmark 'overall', mean ± std "
        f"over seeds (errors / v_top)"
    )
    names = list(summary["baselines"])
    cols = [("configuration", "left"), ("seeds ok", "right"), ("mean |e|", "right")]
    cols += [(f"x {n}", "right") for n in names]
    cols += [("steady |e|", "right"), ("settle t", "right"), ("settled", "right"), ("changes", "right")]
    for col, just in cols:
        table.add_column(col, justify=just)
    for c in summary["configs"]:
        o = c["metrics"]["overall"]
        n_all = c["n_ok"] + len(c["failed_seeds"]) + len(c.get("unfinished_seeds", []))
        settled = o["settled_fraction"]
        table.add_row(
            c["label"],
            f"{c['n_ok']}/{n_all}",
            _pm(o["mean_abs_error"]),
            *[_pm(c["ratio_to"][n], ".2f") if n in c["ratio_to"] else "—" for n in names],
            _pm(o["steady_state_error"]),
            _pm(o["settling_time"], ".0f"),
            "—" if settled["mean"] is None else f"{100 * settled['mean']:.0f}%",
            _pm(o["control_changes"], ".1f"),
        )
    for i, (name, res) in enumerate(summary["baselines"].items()):
        o = res["overall"]
        ref = {n: summary["baselines"][n]["overall"]["mean_abs_error"] for n in names}
        table.add_row(
            f"baseline: {name}",
            "—",
            f"{o['mean_abs_error']:.4f}",
            *[f"{o['mean_abs_error'] / ref[n]:.2f}" if ref[n] > 0 else "—" for n in names],
            f"{o['steady_state_error']:.4f}",
            f"{o['settling_time']:.0f}",
            f"{100 * o['settled_fraction']:.0f}%",
            f"{o['control_changes']:.1f}",
            style="dim",
            end_section=False if i else None,
        )
    return table


def plot_sweep(summary: dict[str, Any], path: str | os.PathLike[str]) -> Path | None:
    """Overall mean tracking error per configuration: each seed, mean ± std, baselines as
    horizontal lines.  None without matplotlib."""
    try:
        # deferred: matplotlib (plot extra) is optional
        import matplotlib

        matplotlib.use("Agg")
        # deferred: matplotlib (plot extra) is optional
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    configs = summary["configs"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(configs) + 3), 4.5))
    for i, c in enumerate(configs):
        st = c["metrics"]["overall"]["mean_abs_error"]
        if st["n"]:
            jitter = [i + 0.08 * (k - (st["n"] - 1) / 2) for k in range(st["n"])]
            ax.plot(
                jitter,
                st["values"],
                "o",
                color="tab:blue",
                ms=4,
                alpha=0.6,
                label="one seed" if i == 0 else None,
            )
            ax.errorbar(
                [i + 0.3],
                [st["mean"]],
                yerr=[[st["std"] or 0.0], [st["std"] or 0.0]],
                fmt="s",
                color="tab:blue",
                capsize=4,
                label="mean ± std over seeds" if i == 0 else None,
            )
    for (name, res), style in zip(summary["baselines"].items(), ("--", ":", "-.", "-"), strict=False):
        level = res["overall"]["mean_abs_error"]
        ax.axhline(level, ls=style, color="gray", lw=1, label=f"{name}: {level:.3f}")
    ax.set_xticks(range(len(configs)), [c["label"] for c in configs], rotation=20, ha="right", fontsize=8)
    ax.set_xlim(-0.6, len(configs) - 0.4)
    ax.set_ylabel("benchmark overall mean |v - v_target| / v_top")
    ax.set_yscale("log")
    ax.set_title(f"vibrobot sweep '{summary['name']}' ({summary['n_ok']}/{summary['n_trials']} trials ok)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_outputs(summary: dict[str, Any], exp: str | os.PathLike[str]) -> list[Path]:
    """Write ``sweep_results.json``, ``sweep_table.txt`` and ``sweep.png`` into ``exp``."""
    from rich.console import Console

    exp = Path(exp)
    out = [exp / RESULTS_FILE]
    out[0].write_text(json.dumps(json_safe(summary), indent=1, allow_nan=False))
    console = Console(width=160, record=True, file=io.StringIO())
    console.print(sweep_table(summary))
    (exp / TABLE_FILE).write_text(console.export_text())
    out.append(exp / TABLE_FILE)
    png = plot_sweep(summary, exp / PLOT_FILE)
    if png is not None:
        out.append(png)
    return out
