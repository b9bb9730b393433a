"""Former home of the benchmark; its names now live in :mod:`agents.evaluation` (benchmark,
suite, schema, report, registry)."""

from agents.evaluation.benchmark import METRICS, TARGETS, run_benchmark
from agents.evaluation.registry import standard_policies
from agents.evaluation.report import plot_results, results_table
from agents.evaluation.schema import JSON_SCHEMA, validate_results
from agents.evaluation.suite import Group, Suite, default_suite, load_suite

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
