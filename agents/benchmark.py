"""Former home of the benchmark; its names now live in :mod:`agents.evaluation` (benchmark,
suite, schema, report, registry)."""

from agents.benchmarking.benchmark import METRICS, TARGETS, run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.report import plot_results, results_table
from agents.benchmarking.schema import JSON_SCHEMA, validate_results
from agents.benchmarking.suite import Group, Suite, default_suite, load_suite

__all__ = [
    "JSON_SCHEMA",
    "METRICS",
    "TARGETS",
    "Group",
    "Suite",
    "default_suite",
    "load_suite",
    "plot_results",
    "results_table",
    "run_benchmark",
    "standard_policies",
    "validate_results",
]
