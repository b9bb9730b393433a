"""The corrected averaged theory's open-loop controller on the full benchmark suite, beside the
paper's averaged controller and the measured exact map (issue 23; not yet a committed row).

    python scripts/corrected_controller_benchmark.py

Prints each row's mean |v - r| / v_top per group and overall, and the steady-state error.
"""

from __future__ import annotations

from agents.benchmarking.benchmark import run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.suite import full_suite
from agents.controllers import CorrectedAveragedController
from vibrobot_env.envs import VibroBotEngine


def main() -> None:
    policies = dict(standard_policies(include=["averaged", "exact_map"]))
    policies["corrected"] = CorrectedAveragedController.from_env(VibroBotEngine(1))
    results, _ = run_benchmark(policies, full_suite(), replicates=2, workers=2)
    for name in ("averaged", "corrected", "exact_map"):
        row = results["results"][name]
        groups = " ".join(f"{g} {v['mean_abs_error']:.4f}" for g, v in row.items())
        print(f"{name}: {groups}; steady {row['overall']['steady_state_error']:.4f}")


if __name__ == "__main__":  # the worker processes import this module
    main()
