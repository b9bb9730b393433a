"""The low evaluation layer: rollouts of a policy on the exact plant, metrics and scenarios.

Design notes and rationale: docs/agents_design.md, section ``agents/evaluation/__init__.py``.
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
