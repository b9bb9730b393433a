"""Probe (issue 22): does averaging the five DAgger students' actions beat each student?

    python docs/rl_study/probes/ensemble/ensemble_probe.py --out docs/rl_study/probes/ensemble/results.json

The five history students (docs/rl_study/dagger/history_seed0-4) differ by seed only, and the
suite's per-run spread (0.039-0.042 switched) is larger than the levers tried so far; an
average of their actions removes the part of each student's error that is its own seed's.
:class:`agents.rl.ensemble.EnsemblePolicy` averages the members' deterministic actions (both
components; the direction is then the sign of the mean, a vote weighted by confidence).  Each
candidate runs switched as the benchmark's row (20 intervals, bumpless, the amplitude guard) on
the tuning scenarios (scripts/switched_student.py's ``tuning_error``), never on the suite: the
five students one by one, the ensemble of all five, the five leave-one-out ensembles of four,
and every ensemble of two and of three (the students and the five-student ensemble also alone).
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import time
from pathlib import Path

import numpy as np

from agents.rl.ensemble import EnsemblePolicy
from agents.rl.policy import SB3Policy
from agents.rl.switched import (
    SELECTED_AMPLITUDE_GUARD,
    SELECTED_BUMPLESS,
    SELECTED_TRANSIENT_STEPS,
    SwitchedPolicy,
)

ROOT = Path(__file__).resolve().parents[4]
RUNS = [ROOT / f"docs/rl_study/dagger/history_seed{i}" for i in range(5)]


def _switched_student():
    path = ROOT / "scripts" / "switched_student.py"
    spec = importlib.util.spec_from_file_location("switched_student", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def switched(policy):
    return SwitchedPolicy(
        policy,
        SELECTED_TRANSIENT_STEPS,
        bumpless=SELECTED_BUMPLESS,
        amplitude_guard=SELECTED_AMPLITUDE_GUARD,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    tuning_error = _switched_student().tuning_error
    students = [SB3Policy.load(run / "best_model.zip") for run in RUNS]
    results = {}
    t0 = time.perf_counter()
    results["students"] = [tuning_error(switched(s)) for s in students]
    print("students", results["students"], np.mean(results["students"]), time.perf_counter() - t0, flush=True)
    results["ensemble_of_5"] = tuning_error(switched(EnsemblePolicy(students)))
    print("ensemble of 5", results["ensemble_of_5"], flush=True)
    results["ensemble_of_5_alone"] = tuning_error(SwitchedPolicy(EnsemblePolicy(students), 1000))
    results["students_alone"] = [tuning_error(SwitchedPolicy(s, 1000)) for s in students]
    print("alone", results["ensemble_of_5_alone"], results["students_alone"], flush=True)
    results["leave_one_out"] = [
        tuning_error(switched(EnsemblePolicy(students[:i] + students[i + 1 :]))) for i in range(5)
    ]
    print("leave one out", results["leave_one_out"], np.mean(results["leave_one_out"]), flush=True)
    for size in (2, 3):
        groups = list(itertools.combinations(range(5), size))
        results[f"ensembles_of_{size}"] = {
            ",".join(map(str, g)): tuning_error(switched(EnsemblePolicy([students[i] for i in g])))
            for g in groups
        }
        errors = list(results[f"ensembles_of_{size}"].values())
        print(f"ensembles of {size}", np.mean(errors), min(errors), max(errors), flush=True)
    Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
