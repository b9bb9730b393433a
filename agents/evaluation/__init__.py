"""Evaluation of policies on the exact plant: rollouts, metrics, scenarios and the benchmark.

* :mod:`~agents.evaluation.rollout` -- :func:`rollout`: N episodes at once in one batched core;
* :mod:`~agents.evaluation.metrics` -- :func:`tracking_metrics` of a :class:`Rollout`;
* :mod:`~agents.evaluation.scenarios` -- constant and step-change episodes, the seed ranges;
* :mod:`~agents.evaluation.suite` -- benchmark suites (``configs/benchmark/*.yaml``);
* :mod:`~agents.evaluation.registry` -- the named policies (benchmark line-up, sweep baselines);
* :mod:`~agents.evaluation.benchmark` -- :func:`run_benchmark` and the metric definitions;
* :mod:`~agents.evaluation.schema` -- the results' JSON Schema, checked with ``jsonschema``;
* :mod:`~agents.evaluation.report` -- the results table and the plots;
* :mod:`~agents.evaluation.statistics` -- rliable's IQM, bootstrap CIs, profiles and curves.

The names of the former module ``agents.evaluation`` are re-exported here.
"""

# Eager, not lazy: a lazy module __getattr__ is bypassed once ``agents.evaluation.rollout``
# (the submodule) is imported, since the import system then sets the package attribute
# ``rollout`` to the module; importing the names here binds ``rollout`` to the function.
from agents.evaluation.metrics import (
    PHASE_CHANGE_TOL,
    SETTLE_BAND,
    STEADY_WINDOW,
    segments,
    tracking_metrics,
)
from agents.evaluation.rollout import Episode, Rollout, rollout

__all__ = [
    "PHASE_CHANGE_TOL",
    "SETTLE_BAND",
    "STEADY_WINDOW",
    "Episode",
    "Rollout",
    "rollout",
    "segments",
    "tracking_metrics",
]
