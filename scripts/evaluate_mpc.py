"""The MPCs next to the averaged and feedback controllers on the benchmark suite, with diagnostics.

The benchmark's own rows of these policies: ``vibrobot benchmark --policies
averaged,feedback,averaged_mpc,oracle``.  This script adds a horizon override, an episode cap
per group (``--max-episodes``: a timing sample, not the benchmark's table), the ratios to the
averaged, feedback and oracle rows, the largest spring deflection ``|x2 - x1|`` at interval
ends and the oracle's time per decision::

    PYTHONPATH=. python scripts/evaluate_mpc.py [--quick] [--max-episodes 4] [--json out/mpc.json]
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
REFERENCES = ("averaged", "feedback", "oracle")
OVERALL = ("mean_abs_error", "steady_state_error", "sign_changes", "control_changes")


def policy_factory(name: str, nominal: VibroBotEngine, horizon: int | None, seed: int):
    """``engine -> policy`` for :func:`engine_rollout` (only the oracle uses the engine); each
    MPC with its default settings, the horizon replaced when ``horizon`` is given."""

    def settings(default):
        return default if horizon is None else dataclasses.replace(default, horizon=horizon)

    if name == "oracle":
        return lambda engine: MPCOracle.from_engine(engine, settings=settings(MPCSettings()), seed=seed)
    made = {
        "averaged": lambda: AveragedModelController.from_env(nominal),
        "feedback": lambda: FeedbackController.from_env(nominal),
        "averaged_mpc": lambda: AveragedMPCController.from_env(
            nominal, settings=settings(DEFAULT_SETTINGS), seed=seed
        ),
    }
    if name not in made:
        raise ValueError(f"unknown policy {name!r}; known: {POLICIES}")
    policy = made[name]()
    return lambda engine: policy


def evaluate(names, suite, horizon=None, seed=0, max_episodes=None):
    """Run the policies on the suite; returns ``(results, timing)``."""
    nominal = VibroBotEngine(1, None)
    v_range = (suite.range_fraction * nominal.scales.v_min, suite.range_fraction * nominal.scales.v_max)
    results, timing = {}, {}
    for name in names:
        res = results[name] = {}
        tm = timing[name] = {"wall_s": 0.0, "decisions": 0, "candidate_steps": 0}
        for group in suite.groups:
            episodes = group.episodes(v_range, suite.seed_base)[:max_episodes]
            factory, made = policy_factory(name, nominal, horizon, seed), []

            def build(engine, factory=factory, made=made):
                made.append(factory(engine))  # kept for its counters
                return made[-1]

            t0 = time.perf_counter()
            ro, diag = engine_rollout(build, episodes, group.config, steps=group.steps)
            wall = time.perf_counter() - t0
            m = tracking_metrics(ro, suite.settle_band, suite.steady_window, suite.phase_change_tol)
            res[group.name] = {
                **{k: float(np.mean(v)) for k, v in m.items()},
                "max_deflection": float(diag["max_deflection"].max()),
                "terminal_events": int(diag["terminal_events"].sum()),
                "n_episodes": len(episodes),
                "wall_s": wall,
            }
            tm["wall_s"] += wall
            tm["decisions"] += len(episodes) * group.steps
            tm["candidate_steps"] += (getattr(made[-1], "stats", None) or {}).get("candidate_steps", 0)
            print(f"  {name:13s} {group.name:12s} mae {res[group.name]['mean_abs_error']:.4f}  {wall:6.1f} s",
                  file=sys.stderr, flush=True)  # fmt: skip
        groups = [g.name for g in suite.groups]
        res["overall"] = {k: float(np.mean([res[g][k] for g in groups])) for k in OVERALL}
        res["overall"]["max_deflection"] = max(res[g]["max_deflection"] for g in groups)
    return results, timing


def ratios(results, ref):
    """``mean_abs_error`` of every policy and group divided by policy ``ref``'s."""
    if ref not in results:
        return {}
    return {
        n: {g: r[g]["mean_abs_error"] / results[ref][g]["mean_abs_error"] for g in r}
        for n, r in results.items()
    }


def table(results, timing, groups) -> str:
    """The markdown table of the report."""
    refs = [r for r in REFERENCES if r in results]
    rat = {r: ratios(results, r) for r in refs}
    head = ["policy", *groups, "overall", *[f"x {r}" for r in refs], "steady", "sign flips", "changes"]
    lines = ["| " + " | ".join([*head, "max abs(x2-x1)", "wall s"]) + " |", "|" + "---|" * (len(head) + 2)]
    for name, res in results.items():
        o = res["overall"]
        row = [name, *[f"{res[g]['mean_abs_error']:.4f}" for g in [*groups, "overall"]]]
        row += [f"{rat[r][name]['overall']:.2f}" for r in refs]
        row += [f"{o['steady_state_error']:.4f}", f"{o['sign_changes']:.1f}", f"{o['control_changes']:.1f}"]
        row += [f"{o['max_deflection']:.1f}", f"{timing[name]['wall_s']:.0f}"]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick suite")
    ap.add_argument("--policies", default=",".join(POLICIES), help=f"a comma-separated subset of {POLICIES}")
    ap.add_argument("--max-episodes", type=int, default=None, help="the first N episodes of every group")
    ap.add_argument("--horizon", type=int, default=None, help="MPC horizon (intervals)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the MPC sampling")
    ap.add_argument("--json", default=None, help="write the results to this JSON file")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    suite = default_suite(quick=args.quick)
    results, timing = evaluate(names, suite, args.horizon, args.seed, args.max_episodes)
    print(table(results, timing, [g.name for g in suite.groups]))
    for name, t in timing.items():
        if t["candidate_steps"]:
            per = t["candidate_steps"] / t["decisions"]
            print(f"{name}: {t['decisions']} decisions, {per:.0f} simulated candidate intervals and "
                  f"{1e3 * t['wall_s'] / t['decisions']:.2f} ms wall per decision")  # fmt: skip
    horizon = args.horizon or MPCSettings().horizon
    if args.json:
        out = {"horizon": horizon, "results": results, "timing": timing}
        out.update({f"ratio_to_{r}": ratios(results, r) for r in REFERENCES})
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
