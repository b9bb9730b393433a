"""The Stable-Baselines3 algorithms that ``vibrobot train`` and ``vibrobot sweep`` can train.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/algorithms.py``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

__all__ = ["ALGORITHMS", "Algorithm", "algorithm", "algorithm_class", "algorithm_name"]


@dataclass(frozen=True)
class Algorithm:
    """One trainable algorithm: where its class lives and how its zoo entry is read."""

    name: str
    module: str
    class_name: str
    schedules: tuple[str, ...]
    integers: tuple[str, ...]
    off_policy: bool

    @property
    def recurrent(self) -> bool:
        """Whether the policy carries a hidden state from step to step (RecurrentPPO)."""
        return self.class_name == "RecurrentPPO"


_OFF_POLICY_INTS = ("buffer_size", "learning_starts", "batch_size", "gradient_steps", "policy_delay")
#: PPO's schedules and integer settings (RecurrentPPO's too).
_PPO_SCHEDULES = ("learning_rate", "clip_range", "clip_range_vf")
_PPO_INTS = ("batch_size", "n_steps", "n_epochs")

#: The algorithms by zoo name.
ALGORITHMS: dict[str, Algorithm] = {
    "ppo": Algorithm("ppo", "stable_baselines3", "PPO", _PPO_SCHEDULES, _PPO_INTS, False),
    # sb3-contrib's RecurrentPPO (an LSTM before the actor's and the critic's MLPs), under
    # rl-baselines3-zoo's name for it (rl_zoo3.utils.ALGOS["ppo_lstm"])
    "ppo_lstm": Algorithm("ppo_lstm", "sb3_contrib", "RecurrentPPO", _PPO_SCHEDULES, _PPO_INTS, False),
    "sac": Algorithm("sac", "stable_baselines3", "SAC", ("learning_rate",), _OFF_POLICY_INTS, True),
    "td3": Algorithm("td3", "stable_baselines3", "TD3", ("learning_rate",), _OFF_POLICY_INTS, True),
    "tqc": Algorithm("tqc", "sb3_contrib", "TQC", ("learning_rate",), _OFF_POLICY_INTS, True),
}


#: The algorithms by the lower-case name of their class (a model's metadata records the class:
#: ``RecurrentPPO`` for ``ppo_lstm``).
_BY_CLASS = {spec.class_name.lower(): spec for spec in ALGORITHMS.values()}


def algorithm(name: Any) -> Algorithm:
    """The :class:`Algorithm` called ``name``, its zoo name or its class's (case-insensitive:
    ``ppo_lstm`` or ``RecurrentPPO``); ``ValueError`` naming the known ones otherwise."""
    key = str(name).lower() if isinstance(name, str) else None
    if key in ALGORITHMS:
        return ALGORITHMS[key]
    if key in _BY_CLASS:
        return _BY_CLASS[key]
    raise ValueError(f"unknown algorithm {name!r}; known: {sorted(ALGORITHMS)}")


def algorithm_class(name: Any) -> Any:
    """The SB3 class of the algorithm ``name`` (imports stable-baselines3 / sb3-contrib)."""
    algo = algorithm(name)
    return getattr(importlib.import_module(algo.module), algo.class_name)


def algorithm_name(recorded: Any) -> str:
    """The zoo name of the algorithm a model's metadata records by its class
    (``RecurrentPPO`` -> ``ppo_lstm``, ``PPO`` -> ``ppo``); the record in lower case for a
    class outside :data:`ALGORITHMS`."""
    try:
        return algorithm(recorded).name
    except ValueError:
        return str(recorded).lower()
