"""Evaluate the MPC controllers on the benchmark suite, next to the averaged and feedback ones.

Runs :class:`~agents.controllers.mpc_oracle.MPCOracle` (bound to each rollout's engine),
:class:`~agents.controllers.averaged_mpc.AveragedMPCController`, the
:class:`~agents.controllers.FeedbackController` and the
:class:`~agents.controllers.AveragedModelController` on the suite of
:func:`agents.benchmarking.suite.default_suite` (same episodes, seeds and metric as ``vibrobot
benchmark``), and prints the per-group ``mean_abs_error`` table with the ratios to the
averaged controller, the feedback controller and the oracle, the sign flips and control
changes per episode, the largest spring deflection ``|x2 - x1|`` at interval ends and the wall
time of each row::

    PYTHONPATH=. python scripts/evaluate_mpc.py                  # the full default suite
    PYTHONPATH=. python scripts/evaluate_mpc.py --quick          # the quick suite
    PYTHONPATH=. python scripts/evaluate_mpc.py --max-episodes 4 # a timing sample
    PYTHONPATH=. python scripts/evaluate_mpc.py --json out/mpc.json --plot out/mpc_traces.png

With ``--max-episodes`` every group is cut to its first N episodes (the table is then not the
benchmark's), which with ``--policies`` gives a quick timing sample; the oracle's time per
decision (one copy, one control step) is printed from its own counters.  The benchmark's own
rows of these policies: ``vibrobot benchmark --policies averaged,feedback,averaged_mpc,oracle``;
this script adds the horizon override, the episode cap, the ratios, the envelope diagnostics
and the timing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from agents.benchmarking.suite import default_suite
from agents.controllers import AveragedModelController, FeedbackController
from agents.controllers.averaged_mpc import DEFAULT_SETTINGS, AveragedMPCController
from agents.controllers.mpc_common import MPCSettings, engine_rollout
from agents.controllers.mpc_oracle import MPCOracle
from agents.evaluation import tracking_metrics
from vibrobot_env.envs import VibroBotEngine

POLICIES = ("averaged", "feedback", "averaged_mpc", "oracle")


def policy_factory(name: str, nominal: VibroBotEngine, horizon: int | None, seed: int):
    """``engine -> policy`` for :func:`engine_rollout` (only the oracle uses the engine).

    Each MPC uses its own default settings (the averaged MPC's have a sign dwell), with the
    horizon replaced when ``horizon`` is given.
    """

    def settings(default):
        return default if horizon is None else dataclasses.replace(default, horizon=horizon)

    if name == "oracle":
        return lambda engine: MPCOracle.from_engine(engine, settings=settings(MPCSettings()), seed=seed)
    if name == "averaged":
        policy = AveragedModelController.from_env(nominal)
    elif name == "feedback":
        policy = FeedbackController.from_env(nominal)
    elif name == "averaged_mpc":
        policy = AveragedMPCController.from_env(nominal, settings=settings(DEFAULT_SETTINGS), seed=seed)
    else:
        raise ValueError(f"unknown policy {name!r}; known: {POLICIES}")
    return lambda engine: policy


def evaluate(names, suite, horizon=None, seed=0, max_episodes=None, progress=True):
    """Run the policies on the suite; returns ``(results, rollouts, timing)``."""
    nominal = VibroBotEngine(1, None)
    sc = nominal.scales
    v_range = (suite.range_fraction * sc.v_min, suite.range_fraction * sc.v_max)
    results, rollouts, timing = {}, {}, {}
    for name in names:
        results[name], rollouts[name] = {}, {}
        timing[name] = {"wall_s": 0.0, "decisions": 0, "candidate_steps": 0}
        for group in suite.groups:
            episodes = group.episodes(v_range, suite.seed_base)[:max_episodes]
            factory = policy_factory(name, nominal, horizon, seed)
            made = {}

            def build(engine, factory=factory, made=made):
                made["policy"] = factory(engine)
                return made["policy"]

            t0 = time.perf_counter()
            ro, diag = engine_rollout(build, episodes, group.config, steps=group.steps)
            wall = time.perf_counter() - t0
            m = tracking_metrics(ro, suite.settle_band, suite.steady_window, suite.phase_change_tol)
            results[name][group.name] = {
                **{k: float(np.mean(v)) for k, v in m.items()},
                "max_deflection": float(diag["max_deflection"].max()),
                "terminal_events": int(diag["terminal_events"].sum()),
                "n_episodes": len(episodes),
                "wall_s": wall,
            }
            rollouts[name][group.name] = ro
            timing[name]["wall_s"] += wall
            timing[name]["decisions"] += len(episodes) * group.steps
            stats = getattr(made["policy"], "stats", None)
            if stats:
                timing[name]["candidate_steps"] += stats["candidate_steps"]
            if progress:
                print(
                    f"  {name:13s} {group.name:12s} {len(episodes):3d} episodes  "
                    f"mae {results[name][group.name]['mean_abs_error']:.4f}  {wall:6.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
        groups = [g.name for g in suite.groups]
        results[name]["overall"] = {
            k: float(np.mean([results[name][g][k] for g in groups]))
            for k in ("mean_abs_error", "steady_state_error", "sign_changes", "control_changes")
        }
        results[name]["overall"]["max_deflection"] = max(results[name][g]["max_deflection"] for g in groups)
    return results, rollouts, timing


def ratios(results, ref):
    """``mean_abs_error`` of every policy and group divided by policy ``ref``'s."""
    if ref not in results:
        return {}
    return {
        name: {g: res[g]["mean_abs_error"] / results[ref][g]["mean_abs_error"] for g in res}
        for name, res in results.items()
    }


def table(results, timing, groups) -> str:
    """The markdown table of the report."""
    refs = [r for r in ("averaged", "feedback", "oracle") if r in results]
    head = [
        "policy",
        *groups,
        "overall",
        *[f"x {r}" for r in refs],
        "steady",
        "sign flips",
        "changes",
        "max abs(x2-x1)",
        "wall s",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rat = {r: ratios(results, r) for r in refs}
    for name, res in results.items():
        row = [
            name,
            *[f"{res[g]['mean_abs_error']:.4f}" for g in groups],
            f"{res['overall']['mean_abs_error']:.4f}",
            *[f"{rat[r][name]['overall']:.2f}" for r in refs],
            f"{res['overall']['steady_state_error']:.4f}",
            f"{res['overall']['sign_changes']:.1f}",
            f"{res['overall']['control_changes']:.1f}",
            f"{res['overall']['max_deflection']:.1f}",
            f"{timing[name]['wall_s']:.0f}",
        ]
        lines.append("| " + " | ".join(row) + " |")
    if "oracle" in results:
        lines.append("")
        lines.append(
            "per-group x oracle: "
            + "; ".join(
                f"{name}: " + " / ".join(f"{rat['oracle'][name][g]:.2f}" for g in groups) for name in results
            )
        )
    return "\n".join(lines)


def plot_traces(rollouts, group, episode, path):
    """Velocity traces of one episode for every policy (oracle highlighted)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4))
    first = next(iter(rollouts.values()))[group]
    vt = first.v_top
    ax.step(
        np.arange(first.target.shape[1]),
        first.target[episode] / vt,
        "k--",
        where="post",
        label="target",
        lw=1,
    )
    for name, ros in rollouts.items():
        ro = ros[group]
        ax.plot(ro.velocity[episode] / vt, label=name, lw=2.0 if name == "oracle" else 1.0)
    ax.set_xlabel("control step")
    ax.set_ylabel("mean velocity / v_top")
    ax.set_title(f"{group}, episode {episode}: {first.episodes[episode].label}")
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick suite")
    ap.add_argument(
        "--policies", default=",".join(POLICIES), help=f"comma-separated subset of {','.join(POLICIES)}"
    )
    ap.add_argument(
        "--max-episodes",
        type=int,
        default=None,
        help="only the first N episodes of every group (a timing sample)",
    )
    ap.add_argument("--horizon", type=int, default=None, help="MPC horizon (intervals)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the MPC sampling")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    ap.add_argument("--plot", default=None, help="write velocity traces to this PNG")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    suite = default_suite(quick=args.quick)
    t0 = time.perf_counter()
    results, rollouts, timing = evaluate(names, suite, args.horizon, args.seed, args.max_episodes)
    groups = [g.name for g in suite.groups]
    print(table(results, timing, groups))
    for name, t in timing.items():
        if t["candidate_steps"]:
            print(
                f"{name}: {t['decisions']} decisions, {t['candidate_steps']} simulated "
                f"candidate intervals ({t['candidate_steps'] / t['decisions']:.0f} per "
                f"decision), {1e3 * t['wall_s'] / t['decisions']:.2f} ms wall per decision"
            )
    print(
        f"total wall time {time.perf_counter() - t0:.0f} s; horizon {args.horizon or MPCSettings().horizon}"
    )
    if args.json:
        out = {
            "horizon": args.horizon or MPCSettings().horizon,
            "results": results,
            "timing": timing,
            **{f"ratio_to_{r}": ratios(results, r) for r in ("averaged", "feedback", "oracle")},
        }
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    if args.plot:
        plot_traces(rollouts, "steps", 0, args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
