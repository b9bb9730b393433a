"""Learners over seeds on the held-out suite, with rliable's IQM and 95 % CIs: the DAgger
students, and any other run folders with a ``best_model.zip`` (the PPO runs of
``vibrobot train``: the privileged teacher, asymmetric PPO).

    python scripts/dagger_study.py --out docs/rl_study/dagger/study.json \\
        history=docs/rl_study/dagger/history_seed0,docs/rl_study/dagger/history_seed1 ...

Each ``NAME=RUN[,RUN...]`` is one learner; each run folder's ``best_model.zip`` (chosen on
validation: by :func:`agents.rl.dagger.distil`, or by ``vibrobot train``'s evaluation
callback) runs on the default suite
(``configs/benchmark/default.yaml``, one replicate) next to the feedback controller. Per
learner: the IQM over every (run, episode) pair with its stratified-bootstrap CI (as the RL
study, :func:`agents.benchmarking.statistics.aggregate_errors`), the ratio to the feedback
controller's overall error and to the MPC oracle's (the oracle's default-suite overall is
read from the committed benchmark, ``--reference``: its suite metrics are replicate 0's, the
suite's episodes, so they are what a run here would give), control changes, detuning-sign
changes and collisions. A model on the privileged Dict observation runs with its training
env's observation option (``SB3Policy.env_overrides``: the teacher's rows carry the
privileged part, the asymmetric actor's env has none). Writes the JSON and prints a
Markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.statistics import aggregate_errors
from agents.benchmarking.suite import default_suite
from agents.rl.policy import SB3Policy
from vibrobot_env.files import json_safe


def episode_errors(results: dict, name: str) -> np.ndarray:
    """Per-episode mean |v - r| / v_top of ``name`` over every group, in suite order."""
    groups = results["episodes"][name]
    return np.concatenate([np.asarray(groups[g]["mean_abs_error"], dtype=float) for g in groups])


def oracle_overall(reference: Path, groups: list[str]) -> float:
    """The MPC oracle's overall error on ``groups`` (the benchmark's overall: the mean of the
    groups' errors) from the committed benchmark ``reference``; ``ValueError`` naming the
    file if it has no oracle row for one of them."""
    rows = json.loads(reference.read_text())["results"].get("oracle", {})
    missing = [g for g in groups if g not in rows]
    if missing:
        raise ValueError(f"{reference}: no oracle result for the group(s) {missing}")
    return float(np.mean([rows[g]["mean_abs_error"] for g in groups]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("learners", nargs="+", metavar="NAME=RUN[,RUN...]")
    parser.add_argument("--out", required=True, help="JSON file to write")
    parser.add_argument(
        "--reference",
        default="docs/benchmark/results.json",
        help="committed benchmark results holding the oracle's row (default: %(default)s)",
    )
    args = parser.parse_args()
    learners = {}
    for item in args.learners:
        name, _, runs = item.partition("=")
        learners[name] = [Path(r) for r in runs.split(",") if r]
    policies = dict(standard_policies(include=["feedback"]))
    for name, runs in learners.items():
        for i, run in enumerate(runs):
            policies[f"{name}#{i}"] = SB3Policy.load(run / "best_model.zip")
    results, _ = run_benchmark(policies, default_suite(), command="scripts/dagger_study.py")
    feedback = results["results"]["feedback"]["overall"]["mean_abs_error"]
    oracle = oracle_overall(Path(args.reference), list(results["episodes"]["feedback"]))
    matrices = {
        name: np.stack([episode_errors(results, f"{name}#{i}") for i in range(len(runs))])
        for name, runs in learners.items()
    }
    stats = aggregate_errors(matrices)
    feedback_stats = aggregate_errors({"feedback": episode_errors(results, "feedback")[None, :]})["feedback"]
    report = {
        "feedback": {"overall": feedback, "mean": feedback_stats["mean"]},
        "oracle": {"overall": oracle, "source": args.reference},
        "learners": {},
    }
    print(
        "| learner | runs | IQM [95 % CI] | × feedback | × oracle | per run | control changes | "
        "sign changes | collisions (per run) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, runs in learners.items():
        rows = [results["results"][f"{name}#{i}"]["overall"] for i in range(len(runs))]
        iqm = stats[name]["iqm"]
        entry = {
            "runs": [str(r) for r in runs],
            "iqm": iqm,
            "ratio_to_feedback": iqm.point / feedback,
            "ratio_to_oracle": iqm.point / oracle,
            "per_run": [r["mean_abs_error"] for r in rows],
            "control_changes": float(np.mean([r["control_changes"] for r in rows])),
            "sign_changes": float(np.mean([r["sign_changes"] for r in rows])),
            "collisions": [int(r["collisions"]) for r in rows],
        }
        report["learners"][name] = entry
        per_run = ", ".join(f"{v:.4f}" for v in entry["per_run"])
        print(
            f"| {name} | {len(runs)} | {iqm.point:.4f} [{iqm.low:.4f}, {iqm.high:.4f}] | "
            f"{entry['ratio_to_feedback']:.2f} | {entry['ratio_to_oracle']:.2f} | {per_run} | "
            f"{entry['control_changes']:.1f} | {entry['sign_changes']:.2f} | "
            f"{sum(entry['collisions'])} ({', '.join(map(str, entry['collisions']))}) |"
        )
    fb = results["results"]["feedback"]["overall"]
    print(
        f"| feedback | 1 | {feedback:.4f} (overall) | 1 | {feedback / oracle:.2f} | | "
        f"{fb['control_changes']:.1f} | {fb['sign_changes']:.2f} | 0 |"
    )
    Path(args.out).write_text(json.dumps(json_safe(report), indent=1))


if __name__ == "__main__":
    main()
