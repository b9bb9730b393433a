"""Benchmark suites: groups of seeded scenarios (see :mod:`agents.benchmarking.benchmark`).

Design notes and rationale: docs/agents_design.md, section ``agents/benchmarking/suite.py``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.metrics import PHASE_CHANGE_TOL, SETTLE_BAND, STEADY_WINDOW
from agents.evaluation.rollout import Episode
from agents.evaluation.scenarios import (
    BENCHMARK_SEED,
    constant_episodes,
    ramp_episodes,
    sine_episodes,
    step_episodes,
)
from vibrobot_env.config import load_overrides, make_config
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import CONFIGS_PACKAGE, deep_merge, find_file, packaged_file, read_yaml

__all__ = [
    "GROUP_KINDS",
    "PACKAGED_SUITE_SOURCE",
    "Group",
    "Suite",
    "default_suite",
    "full_suite",
    "load_suite",
]

#: The scenario families of a group (see :mod:`agents.benchmarking.benchmark`).
GROUP_KINDS = ("constant", "steps", "ramp", "sine")
#: The recorded ``source`` of a shipped suite (``configs/benchmark/<name>.yaml``), formatted
#: with the file name.  It keeps the name the suites had when they shipped in
#: ``agents/configs/``, so that results recorded before the move (docs/benchmark/results.json,
#: docs/rl_study/runs/*/benchmark.json) compare equal to new ones.
PACKAGED_SUITE_SOURCE = "agents:configs/benchmark/{}"


@dataclass
class Group:
    """One scenario group (docs/agents_design.md, section ``agents/benchmarking/suite.py``)."""

    name: str
    kind: str = "constant"
    n_episodes: int = 16
    steps: int = 100
    seed_offset: int = 0
    n_changes: int = 3
    reversal_probability: float = 0.5
    fixed: bool = False
    env_overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if self.kind not in GROUP_KINDS:
            raise UserInputError(
                f"group {self.name!r}: kind must be one of {list(GROUP_KINDS)}, got {self.kind!r}"
            )
        if int(self.n_episodes) < 1 or int(self.steps) < 1:
            raise UserInputError(f"group {self.name!r}: n_episodes and steps must be >= 1")
        self.n_episodes, self.steps = int(self.n_episodes), int(self.steps)

    @property
    def config(self) -> dict[str, Any]:
        return make_config(self.env_overrides)

    @property
    def randomized(self) -> bool:
        return any(v is not None for v in self.config["domain_randomization"].values())

    def episodes(self, v_range: tuple[float, float], seed_base: int = BENCHMARK_SEED) -> list[Episode]:
        seed = seed_base + self.seed_offset
        lo, hi = v_range
        if self.kind == "constant":
            if self.n_episodes == 1:
                return constant_episodes([0.5 * hi], seed)
            return constant_episodes(np.linspace(lo, hi, self.n_episodes), seed)
        fixed = (
            [
                [hi, lo, 0.5 * hi, 0.5 * lo],
                [lo, hi, lo / 3, hi / 3],
                [hi / 3, hi, hi / 3, 0.0],
                [lo / 3, lo, 0.0, hi / 3],
            ]
            if self.fixed
            else None
        )
        if self.kind == "ramp":
            return ramp_episodes(self.n_episodes, seed, v_range, self.steps)
        if self.kind == "sine":
            return sine_episodes(self.n_episodes, seed, v_range, self.steps)
        fixed = [f[: self.n_changes + 1] for f in fixed] if fixed else None
        return step_episodes(
            self.n_episodes, seed, v_range, self.steps, self.n_changes, self.reversal_probability, fixed=fixed
        )


@dataclass
class Suite:
    """A benchmark suite: groups plus metric settings."""

    name: str
    groups: list[Group]
    range_fraction: float = 0.9
    settle_band: float = SETTLE_BAND
    steady_window: int = STEADY_WINDOW
    phase_change_tol: float = PHASE_CHANGE_TOL
    seed_base: int = BENCHMARK_SEED
    source: str | None = None


def default_suite(quick: bool = False) -> Suite:
    """The RL study's suite: ``configs/benchmark/default.yaml`` (or ``quick.yaml``), the
    four groups of constants and steps on the nominal and the randomised plant."""
    return load_suite("quick" if quick else "default")


def full_suite(quick: bool = False) -> Suite:
    """The suite of ``vibrobot benchmark``: ``configs/benchmark/full.yaml`` (or
    ``quick.yaml``), :func:`default_suite`'s groups plus ramps, sinusoids and step changes on a
    plant outside the randomisation box."""
    return load_suite("quick" if quick else "full")


def load_suite(path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None) -> Suite:
    """Read a suite YAML: a file path (relative to ``base_dir``) or the name of a suite
    shipped in ``configs/benchmark/`` (``default``, ``full``, ``quick``)."""
    path = find_file(path, CONFIGS_PACKAGE, "benchmark", base_dir)
    data = read_yaml(path, "benchmark suite")
    if not isinstance(data, dict) or not isinstance(data.get("groups"), list) or not data["groups"]:
        raise UserInputError(f"benchmark suite {str(path)!r} needs a non-empty list 'groups'")
    groups = [_parse_group(g, path) for g in data["groups"]]
    top = {
        k: data[k]
        for k in ("range_fraction", "settle_band", "steady_window", "phase_change_tol", "seed_base")
        if k in data
    }
    return Suite(str(data.get("name", path.stem)), groups, **top, source=_source(path))


def _source(path: Path) -> str:
    """The suite's ``source`` in the results: :data:`PACKAGED_SUITE_SOURCE` for a
    packaged suite (the same on every machine), else the path as given."""
    folder = packaged_file(CONFIGS_PACKAGE, "benchmark")
    if path.parent.resolve() == folder.resolve():
        return PACKAGED_SUITE_SOURCE.format(path.name)
    return str(path)


_GROUP_KEYS = {
    "name",
    "kind",
    "n_episodes",
    "steps",
    "seed_offset",
    "n_changes",
    "reversal_probability",
    "fixed",
    "env",
    "env_config",
    "description",
}


def _parse_group(g: Any, path: Path) -> Group:
    """One entry of a suite file's ``groups``."""
    if not isinstance(g, dict) or "name" not in g:
        raise UserInputError(f"benchmark suite {str(path)!r}: every group needs a name, got {g!r}")
    unknown = set(g) - _GROUP_KEYS
    if unknown:
        raise UserInputError(
            f"benchmark suite {str(path)!r}, group {g['name']!r}: unknown "
            f"key(s) {sorted(unknown)}; known: {sorted(_GROUP_KEYS)}"
        )
    env: dict[str, Any] = {}
    if g.get("env_config"):
        env = load_overrides(g["env_config"], path.parent)
    if g.get("env"):
        env = deep_merge(env, g["env"])
    kw = {k: v for k, v in g.items() if k not in ("env", "env_config")}
    try:
        group = Group(**kw, env_overrides=env)
        group.config  # noqa: B018 - validate the env overrides now
    except (TypeError, ValueError) as err:
        raise UserInputError(f"benchmark suite {str(path)!r}, group {g['name']!r}: {err}") from None
    return group
