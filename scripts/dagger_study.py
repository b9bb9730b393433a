"""Learners over seeds on the held-out suite, with rliable's IQM and 95 % CIs: the DAgger
students, and any other run folders with a ``best_model.zip`` (the PPO runs of ``vibrobot
train``: the privileged teacher, asymmetric PPO).

    python scripts/dagger_study.py --out docs/rl_study/dagger \\
        history=docs/rl_study/dagger/history_seed0,docs/rl_study/dagger/history_seed1 ...

Each ``NAME=RUN[,RUN...]`` is one learner; a run is a folder, or several joined by ``+``: the
ensemble of their students (:class:`agents.rl.ensemble.EnsemblePolicy`, the mean of their
actions).  Each run folder's ``best_model.zip`` (chosen on
validation: by :func:`agents.rl.dagger.distil`, or by ``vibrobot train``'s evaluation
callback) runs on the default suite
(``configs/benchmark/default.yaml``, two replicates as the committed benchmark) next to the
feedback controller. Per learner: the IQM over every (run, episode) pair of the first
replicate with its stratified-bootstrap CI (as the RL study,
:func:`agents.benchmarking.statistics.aggregate_errors`), the ratio to the feedback
controller's overall error and to the MPC oracle's (the oracle's default-suite overall is
the mean of its first four groups in the committed benchmark, ``docs/benchmark/results.json``:
its suite metrics are replicate 0's, so they are what a run here would give), control
changes, detuning-sign changes and collisions.  A model on the privileged Dict observation
runs with its training env's observation option (``SB3Policy.env_overrides``: the teacher's
rows carry the privileged part, the asymmetric actor's env has none).

Writes ``<out>/results.json`` (the benchmark's results, both replicates) and
``<out>/study.json`` (the statistics, a function of the results) and prints the Markdown
table that ``docs/rl_study.md`` holds between ``<!-- dagger-study:begin/end -->``.
``tests/test_dagger_study.py`` checks that table, the statistics and, within the replicate
spread, the results against a fresh run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.statistics import aggregate_errors
from agents.benchmarking.suite import default_suite
from agents.rl.ensemble import EnsemblePolicy
from agents.rl.policy import SB3Policy
from vibrobot_env.files import json_safe

REPLICATES = 2
#: The committed benchmark, whose oracle row gives the "× oracle" ratio.
REFERENCE = Path(__file__).resolve().parents[1] / "docs" / "benchmark" / "results.json"
#: How the table names the learners of the committed study.
LABELS = {
    "privileged": "privileged PPO teacher (not deployable)",
    "asymmetric": "asymmetric PPO (critic privileged, actor deployable)",
    "history": "DAgger, memory + history 4",
    "memory": "DAgger, memory",
    "switched": "history student, then the feedback controller (scripts/switched_student.py)",
    "history_age": "DAgger, memory + history 4 + target age",
    "switched_age": "history + target-age student, then the feedback controller, amplitude guard",
    "ensemble3": "ensemble of 3 DAgger history students (the mean of their actions)",
    "switched_ensemble3": "ensemble of 3 history students, then the feedback controller, amplitude guard",
    "ensemble4": "ensemble of 4 DAgger history students (the mean of their actions)",
    "switched_ensemble4": "ensemble of 4 history students, then the feedback controller, amplitude guard",
    "distilled": "one history student distilled from the packaged ensemble of 4 (DAgger)",
    "switched_distilled": "the distilled student, then the feedback controller, amplitude guard",
    "ppo_memory_terminal20": "PPO with memory, terminal penalty 20",
}
#: Joins the run folders of an ensemble in a run's name.
ENSEMBLE_JOIN = "+"


def run_folders(run: str) -> list[str]:
    """The run folders of ``run``: itself, or an ensemble's members (joined by ``+``)."""
    return run.split(ENSEMBLE_JOIN)


def load_student(run: str, root: Path = Path(".")):
    """The ``best_model.zip`` of the run folder ``run`` (relative to ``root``), or, for folders
    joined by ``+``, the ensemble of theirs."""
    students = [SB3Policy.load(root / folder / "best_model.zip") for folder in run_folders(run)]
    return students[0] if len(students) == 1 else EnsemblePolicy(students)


def parse_learners(items: list[str]) -> dict[str, list[str]]:
    """``NAME=RUN[,RUN...]`` items as ``{name: [run folder, ...]}``."""
    learners = {}
    for item in items:
        name, _, runs = item.partition("=")
        learners[name] = [r for r in runs.split(",") if r]
    return learners


def evaluate(
    learners: dict[str, list[str]], root: Path = Path("."), workers: int = 1, replicates: int = REPLICATES
) -> dict[str, Any]:
    """The benchmark results of the feedback controller and every run's ``best_model.zip``
    (policy ``<name>#<i>``) on the default suite; run folders relative to ``root``."""
    policies = dict(standard_policies(include=["feedback"]))
    for name, runs in learners.items():
        for i, run in enumerate(runs):
            policies[f"{name}#{i}"] = load_student(run, root)
    results, _ = run_benchmark(
        policies, default_suite(), command="scripts/dagger_study.py", replicates=replicates, workers=workers
    )
    return results


def episode_errors(results: dict[str, Any], name: str) -> np.ndarray:
    """Per-episode mean |v - r| / v_top of ``name`` over every group, in suite order."""
    groups = results["episodes"][name]
    return np.concatenate([np.asarray(groups[g]["mean_abs_error"], dtype=float) for g in groups])


def oracle_overall(reference: Path, groups: list[str]) -> float:
    """The MPC oracle's overall error on ``groups`` (the mean of the groups' errors, as the
    benchmark's overall) in the benchmark results ``reference``; ``ValueError`` naming the
    file if it has no oracle row for one of them."""
    rows = json.loads(Path(reference).read_text())["results"].get("oracle", {})
    missing = [g for g in groups if g not in rows]
    if missing:
        raise ValueError(f"{reference}: no oracle result for the group(s) {missing}")
    return float(np.mean([rows[g]["mean_abs_error"] for g in groups]))


def study(results: dict[str, Any], learners: dict[str, list[str]], oracle: float) -> dict[str, Any]:
    """The statistics of :func:`evaluate`'s ``results`` (seeded bootstrap: deterministic);
    ``oracle``: the oracle's overall error on the same groups (:func:`oracle_overall`)."""
    feedback = results["results"]["feedback"]["overall"]
    matrices = {
        name: np.stack([episode_errors(results, f"{name}#{i}") for i in range(len(runs))])
        for name, runs in learners.items()
    }
    stats = aggregate_errors(matrices)
    report: dict[str, Any] = {
        "feedback": {
            "overall": feedback["mean_abs_error"],
            "control_changes": feedback["control_changes"],
            "sign_changes": feedback["sign_changes"],
            "steady_state_error": feedback["steady_state_error"],
        },
        "oracle": {"overall": oracle},
        "learners": {},
    }
    for name, runs in learners.items():
        rows = [results["results"][f"{name}#{i}"]["overall"] for i in range(len(runs))]
        iqm = stats[name]["iqm"]
        report["learners"][name] = {
            "runs": list(runs),
            "iqm": iqm,
            "ratio_to_feedback": iqm.point / feedback["mean_abs_error"],
            "ratio_to_oracle": iqm.point / oracle,
            "per_run": [r["mean_abs_error"] for r in rows],
            "control_changes": float(np.mean([r["control_changes"] for r in rows])),
            "sign_changes": float(np.mean([r["sign_changes"] for r in rows])),
            "steady_state_error": float(np.mean([r["steady_state_error"] for r in rows])),
            "collisions": [int(r["collisions"]) for r in rows],
        }
    return json_safe(report)


def table(report: dict[str, Any]) -> str:
    """The Markdown table of a :func:`study` report."""
    lines = [
        "| learner | runs | IQM [95 % CI] | × feedback | × oracle | per run (mean) | steady "
        "| control changes | sign changes | collisions (per run) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, e in report["learners"].items():
        iqm = e["iqm"]
        interval = (
            f"{iqm['point']:.4f} [{iqm['low']:.4f}, {iqm['high']:.4f}]"
            if len(e["runs"]) > 1
            else f"{iqm['point']:.4f}"
        )
        lines.append(
            f"| {LABELS.get(name, name)} | {len(e['runs'])} | {interval} | {e['ratio_to_feedback']:.2f} "
            f"| {e['ratio_to_oracle']:.2f} "
            f"| {', '.join(f'{v:.4f}' for v in e['per_run'])} | {e['steady_state_error']:.4f} "
            f"| {e['control_changes']:.1f} | {e['sign_changes']:.1f} "
            f"| {sum(e['collisions'])} ({', '.join(map(str, e['collisions']))}) |"
        )
    fb = report["feedback"]
    lines.append(
        f"| feedback controller | – | {fb['overall']:.4f} (mean) | 1 "
        f"| {fb['overall'] / report['oracle']['overall']:.2f} | | {fb['steady_state_error']:.4f} "
        f"| {fb['control_changes']:.1f} "
        f"| {fb['sign_changes']:.1f} | 0 |"
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("learners", nargs="+", metavar="NAME=RUN[,RUN...]")
    parser.add_argument("--out", required=True, help="folder for results.json and study.json")
    parser.add_argument("--workers", type=int, default=1, help="benchmark worker processes")
    args = parser.parse_args()
    learners = parse_learners(args.learners)
    out = Path(args.out)
    results = evaluate(learners, workers=args.workers)
    report = study(results, learners, oracle_overall(REFERENCE, list(results["episodes"]["feedback"])))
    (out / "results.json").write_text(json.dumps(json_safe(results), indent=1) + "\n")
    (out / "study.json").write_text(json.dumps(report, indent=1) + "\n")
    print(table(report), end="")


if __name__ == "__main__":
    main()
