"""The low evaluation layer: rollouts of a policy on the exact plant, metrics and scenarios.

* :mod:`~agents.evaluation.rollout` -- :func:`rollout`: N episodes at once in one batched core,
  and :class:`~agents.evaluation.rollout.EngineBound` (a policy built for the rollout's engine);
* :mod:`~agents.evaluation.metrics` -- :func:`tracking_metrics` of a :class:`Rollout`;
* :mod:`~agents.evaluation.scenarios` -- constant and step-change episodes, the seed ranges.

It imports only ``vibrobot_env``; the benchmark built on it is :mod:`agents.benchmarking`.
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
