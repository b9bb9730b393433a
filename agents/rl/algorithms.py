"""The Stable-Baselines3 algorithms that ``vibrobot train`` and ``vibrobot sweep`` can train.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/algorithms.py``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

__all__ = ["ALGORITHMS", "Algorithm", "algorithm", "algorithm_class"]


@dataclass(frozen=True)
class Algorithm:
    """One trainable algorithm: where its class lives and how its zoo entry is read."""

    name: str
    module: str
    class_name: str
    schedules: tuple[str, ...]
    integers: tuple[str, ...]
    off_policy: bool


_OFF_POLICY_INTS = ("buffer_size", "learning_starts", "batch_size", "gradient_steps", "policy_delay")

#: The algorithms by zoo name.
ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm(
        "ppo",
        "stable_baselines3",
        "PPO",
        ("learning_rate", "clip_range", "clip_range_vf"),
        ("batch_size", "n_steps", "n_epochs"),
        False,
    ),
    "sac": Algorithm("sac", "stable_baselines3", "SAC", ("learning_rate",), _OFF_POLICY_INTS, True),
    "td3": Algorithm("td3", "stable_baselines3", "TD3", ("learning_rate",), _OFF_POLICY_INTS, True),
    "tqc": Algorithm("tqc", "sb3_contrib", "TQC", ("learning_rate",), _OFF_POLICY_INTS, True),
}


def algorithm(name: Any) -> Algorithm:
    """The :class:`Algorithm` called ``name`` (case-insensitive); ``ValueError`` naming the
    known ones otherwise."""
    key = str(name).lower() if isinstance(name, str) else None
    if key not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}")
    return ALGORITHMS[key]


def algorithm_class(name: Any) -> Any:
    """The SB3 class of the algorithm ``name`` (imports stable-baselines3 / sb3-contrib)."""
    algo = algorithm(name)
    return getattr(importlib.import_module(algo.module), algo.class_name)
