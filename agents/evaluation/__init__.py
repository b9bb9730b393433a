"""Evaluation of policies on the exact plant: rollouts, metrics, scenarios and the benchmark.

* :mod:`~agents.evaluation.rollout` -- :func:`rollout`: N episodes at once in one batched core;
* :mod:`~agents.evaluation.metrics` -- :func:`tracking_metrics` of a :class:`Rollout`;
* :mod:`~agents.evaluation.scenarios` -- constant and step-change episodes, the seed ranges;
* :mod:`~agents.evaluation.suite` -- benchmark suites (``agents/configs/benchmark/*.yaml``);
* :mod:`~agents.evaluation.registry` -- the named policies (benchmark line-up, sweep baselines);
* :mod:`~agents.evaluation.benchmark` -- :func:`run_benchmark` and the metric definitions;
* :mod:`~agents.evaluation.schema` -- the results' JSON Schema, checked with ``jsonschema``;
* :mod:`~agents.evaluation.report` -- the results table and the plots;
* :mod:`~agents.evaluation.statistics` -- rliable's IQM, bootstrap CIs, profiles and curves.

The names of the former module ``agents.evaluation`` are re-exported here.
"""

import importlib
from typing import Any

#: Names re-exported (lazily: importing the package stays cheap) -> their module.
_EXPORTS = {
    "PHASE_CHANGE_TOL": "metrics",
    "SETTLE_BAND": "metrics",
    "STEADY_WINDOW": "metrics",
    "segments": "metrics",
    "tracking_metrics": "metrics",
    "Episode": "rollout",
    "Rollout": "rollout",
    "rollout": "rollout",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"agents.evaluation.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'agents.evaluation' has no attribute {name!r}")
