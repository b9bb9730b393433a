"""The DAgger students switched with the feedback controller (agents.rl.switched), over seeds.

    python scripts/switched_student.py --out docs/rl_study/switched --workers 2 \\
        docs/rl_study/dagger/history_seed0 docs/rl_study/dagger/history_seed1 ...

A run is a DAgger run folder, or several joined by ``+``: the ensemble of their students
(:class:`agents.rl.ensemble.EnsemblePolicy`, the mean of their actions), switched as one.

1. **Selection on the tuning episodes.**  ``transient_steps`` is a gain of the composition,
   chosen as the feedback controller's gains were: on the tuning scenarios
   (:func:`agents.controllers.tuning.training_scenarios`: the suite's four groups with the
   seeds :data:`~agents.evaluation.scenarios.TUNING_SEED`, disjoint from the suite's).  For
   every value in :data:`CANDIDATES` (the largest, longer than any episode, is the student
   alone; 0 is the feedback controller) and both handovers (plain, and bumpless:
   :class:`~agents.rl.switched.SwitchedPolicy`'s ``bumpless``), every run's
   ``best_model.zip`` switched with the feedback controller runs on them; the pair with the
   lowest mean error over the runs (the mean over the four groups, as the benchmark's
   overall) is kept.  Every candidate has the amplitude guard
   (:class:`~agents.rl.switched.SwitchedPolicy`'s ``amplitude_guard``) at the largest spring
   amplitude the feedback controller itself shows on the tuning scenarios (a rule, not a
   fit: the student may not take the spring further than the controller that takes over
   does).  The suite is not used to choose.
2. **The suite.**  The feedback controller and every run's switched policy (``switched#<i>``)
   on the default suite, two replicates; the statistics as ``scripts/dagger_study.py`` (IQM
   over (run, episode) pairs with its 95 % CI).

Writes ``<out>/selection.json``, ``<out>/results.json`` and ``<out>/study.json`` and prints
the selection and the table (``tests/test_dagger_study.py`` checks the docs table, the
statistics and a fresh run, as for the DAgger study).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import json
from pathlib import Path
from typing import Any

import numpy as np

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.suite import default_suite
from agents.controllers.feedback import FeedbackController
from agents.controllers.tuning import training_scenarios
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import rollout
from agents.rl.switched import SwitchedPolicy
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.files import json_safe

#: Candidate ``transient_steps``: 0 is the feedback controller, 1000 the student alone.
CANDIDATES = (0, 4, 8, 12, 16, 20, 30, 1000)
#: The handovers compared: the feedback controller's own state, or bumpless.
HANDOVERS = {"plain": False, "bumpless": True}
#: The learner's name (its rows are ``<name>#<i>``) unless ``--name`` gives another.
NAME = "switched"


@functools.cache
def _dagger_study():
    spec = importlib.util.spec_from_file_location("dagger_study", Path(__file__).with_name("dagger_study.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def tuning_error(policy: SwitchedPolicy) -> float:
    """``policy``'s mean |v - r| / v_top on the tuning scenarios (mean over the groups)."""
    errors = []
    for _, config, episodes, steps in training_scenarios():
        ro = rollout(policy, episodes, config, steps=steps)
        errors.append(float(np.mean(tracking_metrics(ro)["mean_abs_error"])))
    return float(np.mean(errors))


def feedback_amplitude() -> float:
    """The largest spring amplitude the feedback controller's observations show on the tuning
    scenarios (in the observation's units: the amplitude over the env's ``a_scale``)."""
    largest = 0.0
    for _, config, episodes, steps in training_scenarios():
        ro = rollout(FeedbackController(), episodes, config, steps=steps)
        a_scale = VibroBotEngine(1, config).scales.amplitude
        largest = max(largest, float(ro.amplitude.max()) / a_scale)
    return largest


def select(runs: list[str], root: Path = Path(".")) -> dict[str, Any]:
    """Tuning error per handover, candidate and run, and the chosen ``transient_steps`` and
    handover (``bumpless``), all with the amplitude guard of :func:`feedback_amplitude`;
    ties go to the plain handover and the fewer steps."""
    students = [_dagger_study().load_student(run, root) for run in runs]
    guard = feedback_amplitude()
    table = {
        handover: {
            str(k): [
                tuning_error(SwitchedPolicy(s, k, bumpless=bumpless, amplitude_guard=guard)) for s in students
            ]
            for k in CANDIDATES
        }
        for handover, bumpless in HANDOVERS.items()
    }
    pairs = [(h, k) for h in HANDOVERS for k in CANDIDATES]
    handover, chosen = min(
        pairs, key=lambda p: (float(np.mean(table[p[0]][str(p[1])])), p[0] != "plain", p[1])
    )
    return {
        "candidates": list(CANDIDATES),
        "tuning_error": table,
        "transient_steps": chosen,
        "bumpless": HANDOVERS[handover],
        "amplitude_guard": guard,
    }


def evaluate(
    runs: list[str],
    transient_steps: int,
    root: Path = Path("."),
    workers: int = 1,
    replicates: int = 2,
    bumpless: bool = False,
    amplitude_guard: float = float("inf"),
    name: str = NAME,
) -> dict[str, Any]:
    """The suite's results of the feedback controller and ``<name>#<i>`` for every run."""
    policies = dict(standard_policies(include=["feedback"]))
    for i, run in enumerate(runs):
        policies[f"{name}#{i}"] = SwitchedPolicy(
            _dagger_study().load_student(run, root),
            transient_steps,
            bumpless=bumpless,
            amplitude_guard=amplitude_guard,
        )
    results, _ = run_benchmark(
        policies,
        default_suite(),
        command="scripts/switched_student.py",
        replicates=replicates,
        workers=workers,
    )
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help="DAgger run folders (their best_model.zip), or folders joined by + (an ensemble)",
    )
    parser.add_argument("--out", required=True, help="folder for selection.json, results.json, study.json")
    parser.add_argument("--workers", type=int, default=1, help="benchmark worker processes")
    parser.add_argument("--name", default=NAME, help=f"the learner's name (default {NAME})")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    selection = select(args.runs)
    (out / "selection.json").write_text(json.dumps(json_safe(selection), indent=1) + "\n")
    for handover in HANDOVERS:
        for k in CANDIDATES:
            errors = selection["tuning_error"][handover][str(k)]
            runs = ", ".join(f"{e:.4f}" for e in errors)
            print(f"{handover:8s} transient_steps {k:4d}: tuning error {np.mean(errors):.4f} (runs {runs})")
    print(
        f"chosen: {selection['transient_steps']}, bumpless {selection['bumpless']}, "
        f"amplitude guard {selection['amplitude_guard']:.4f}"
    )
    results = evaluate(
        args.runs,
        selection["transient_steps"],
        workers=args.workers,
        bumpless=selection["bumpless"],
        amplitude_guard=selection["amplitude_guard"],
        name=args.name,
    )
    study_module = _dagger_study()
    oracle = study_module.oracle_overall(study_module.REFERENCE, list(results["episodes"]["feedback"]))
    report = study_module.study(results, {args.name: list(args.runs)}, oracle)
    (out / "results.json").write_text(json.dumps(json_safe(results), indent=1) + "\n")
    (out / "study.json").write_text(json.dumps(report, indent=1) + "\n")
    print(study_module.table(report), end="")


if __name__ == "__main__":
    main()
