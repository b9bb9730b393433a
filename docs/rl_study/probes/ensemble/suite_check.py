"""Probe (issue 22): the ensembles of ensemble_probe.py on the default suite (two replicates).

    python docs/rl_study/probes/ensemble/suite_check.py --out docs/rl_study/probes/ensemble/suite.json

Rows: the feedback controller; the ensemble of the five history students, switched as the
benchmark's row and alone; the five leave-one-out ensembles of four, switched.  The
leave-one-out ensembles share students, so they are not independent runs: this says whether
the tuning scenarios' gain carries over to the suite, not what an ensemble learner's IQM is.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import time
from pathlib import Path

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.suite import default_suite
from agents.rl.ensemble import EnsemblePolicy
from agents.rl.policy import SB3Policy
from agents.rl.switched import SwitchedPolicy
from vibrobot_env.files import json_safe

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[3]


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    probe = _load("ensemble_probe", HERE / "ensemble_probe.py")
    students = [SB3Policy.load(run / "best_model.zip") for run in probe.RUNS]
    policies = dict(standard_policies(include=["feedback"]))
    policies["ensemble5_switched"] = probe.switched(EnsemblePolicy(students))
    policies["ensemble5_alone"] = SwitchedPolicy(EnsemblePolicy(students), 1000)
    for i in range(5):
        policies[f"loo#{i}"] = probe.switched(EnsemblePolicy(students[:i] + students[i + 1 :]))
    t0 = time.perf_counter()
    results, _ = run_benchmark(policies, default_suite(), command="suite_check.py", replicates=2)
    print(f"{time.perf_counter() - t0:.0f} s")
    study_module = _load("dagger_study", ROOT / "scripts" / "dagger_study.py")
    oracle = study_module.oracle_overall(study_module.REFERENCE, list(results["episodes"]["feedback"]))
    report = study_module.study(results, {"loo": [f"without seed {i}" for i in range(5)]}, oracle)
    for name in ("feedback", "ensemble5_switched", "ensemble5_alone"):
        row = results["results"][name]["overall"]
        keys = ("mean_abs_error", "control_changes", "steady_state_error", "collisions")
        report.setdefault("overall_rows", {})[name] = {k: row[k] for k in keys}
        print(name, report["overall_rows"][name])
    print(study_module.table(report), end="")
    Path(args.out).write_text(json.dumps(json_safe(report), indent=1) + "\n")


if __name__ == "__main__":
    main()
