"""Batched closed-loop evaluation of a policy on the exact plant: :func:`rollout`.

Design notes and rationale: docs/agents_design.md, section ``agents/evaluation/rollout.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vibrobot_env.dynamics import V1, V2
from vibrobot_env.envs import VibroBotEngine, check_action
from vibrobot_env.envs.data_contract import O_PHASE_COMMAND, O_TERMINAL_EVENT, TERMINAL_NONE
from vibrobot_env.files import deep_merge
from vibrobot_env.params import VibroParams

__all__ = ["POLICY_ENV_KEYS", "EngineBound", "Episode", "Rollout", "rollout", "with_policy_overrides"]


class EngineBound:
    """A policy made for the engine of the rollout that runs it: ``rollout`` calls
    ``for_engine(engine)`` once the episodes are reset (the MPC oracle reads the true state
    and parameters of that engine's copies)."""

    def __init__(self, make: Callable[[Any], Any], description: str):
        self.make = make
        self.description = description

    def for_engine(self, engine: Any) -> Any:
        return self.make(engine)

    def __repr__(self) -> str:
        return self.description


#: Top-level env config keys a policy's ``env_overrides`` may set: what it observes and how it
#: commands (``action.mode``: velocity commands turned into controls by the nominal map, a
#: part of the controller, not of the plant).
POLICY_ENV_KEYS = ("observation", "action")


def with_policy_overrides(config: dict[str, Any], policy: Any) -> dict[str, Any]:
    """``config`` deep-merged with ``policy.env_overrides`` (none if it has no such attribute);
    ``ValueError`` if the policy asks for a key outside :data:`POLICY_ENV_KEYS` (that would
    change the plant or the reward, and so the benchmark)."""
    overrides = getattr(policy, "env_overrides", None) or {}
    if not isinstance(overrides, dict):
        raise ValueError(f"{policy!r}: env_overrides must be a mapping, got {overrides!r}")
    foreign = sorted(set(overrides) - set(POLICY_ENV_KEYS))
    if foreign:
        raise ValueError(
            f"{policy!r}: env_overrides may only set {list(POLICY_ENV_KEYS)} (what the policy "
            f"observes and how it commands), not {foreign}: the plant, targets and reward are the suite's"
        )
    return deep_merge(config, overrides) if overrides else config


@dataclass(frozen=True)
class Episode:
    """One evaluation episode.

    Attributes
    ----------
    schedule: target schedule in the env's ``target_schedule`` format (a number, per-step
        targets or ``[(start_step, value), ...]``), velocities in dimensionless units.
    seed: reset seed (draws the plant parameters when the env config randomizes them, and the
        observation noise).
    params: plant parameters for this episode (overrides the randomization), or None.
    label: free text, e.g. ``"constant +1.50"``.
    state: the initial state ``(x1, x2, v1, v2, phi1, phi2)`` (the env's ``state`` reset
        option), or None for rest at the origin.
    """

    schedule: Any
    seed: int
    params: VibroParams | dict[str, float] | None = None
    label: str = ""
    state: tuple[float, ...] | None = None

    def options(self) -> dict[str, Any]:
        opts: dict[str, Any] = {"target_schedule": self.schedule}
        if self.params is not None:
            opts["params"] = self.params
        if self.state is not None:
            opts["state"] = self.state
        return opts


@dataclass
class Rollout:
    """Recorded trajectories of N episodes of T control steps (all arrays (N, T) unless noted).

    ``velocity`` is the mean velocity of X over each interval, ``target`` the interval's
    target, ``phase_command`` the commanded phase shift [rad] in [0, pi], ``phase`` the actual
    (folded) phase shift at the interval's end, ``sign`` the detuning sign, ``time`` the time at
    the interval's end, ``amplitude`` the spring amplitude, ``stuck`` the stuck fraction,
    ``reward`` the env's reward, ``deflection`` the spring deflection ``x2 - x1`` at the
    interval's end and ``deflection_rate`` its time derivative ``v2 - v1`` there.  ``params``
    lists each episode's plant; ``v_top`` is the env's velocity normaliser.

    An episode that ended at the envelope (v1) has ``terminal_event[i]`` (the layout's
    TERMINAL_* code, 0 for none) and ``terminal_step[i]`` (the step it ended on, -1 for none);
    after that step it is not integrated further (the model is not the robot there) and is
    recorded as standing still: velocity 0 against the schedule's targets, so that the steps
    it lost score exactly as standing still would (:mod:`agents.benchmarking.benchmark`).
    """

    velocity: NDArray[np.float64]
    target: NDArray[np.float64]
    phase_command: NDArray[np.float64]
    phase: NDArray[np.float64]
    sign: NDArray[np.int64]
    time: NDArray[np.float64]
    amplitude: NDArray[np.float64]
    stuck: NDArray[np.float64]
    reward: NDArray[np.float64]
    params: list[VibroParams]
    v_top: float
    wall_time: float = 0.0
    episodes: list[Episode] = field(default_factory=list)
    deflection: NDArray[np.float64] | None = None
    deflection_rate: NDArray[np.float64] | None = None
    terminal_event: NDArray[np.int64] | None = None
    terminal_step: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        n = self.velocity.shape[0]
        if self.deflection is None:
            self.deflection = np.zeros_like(self.velocity)
        if self.deflection_rate is None:
            self.deflection_rate = np.zeros_like(self.velocity)
        if self.terminal_event is None:
            self.terminal_event = np.zeros(n, dtype=np.int64)
        if self.terminal_step is None:
            self.terminal_step = np.full(n, -1, dtype=np.int64)

    @property
    def n_episodes(self) -> int:
        return self.velocity.shape[0]


#: The per-step arrays of a :class:`Rollout`, recorded by :func:`rollout`.
RECORDED = (
    "velocity",
    "target",
    "phase_command",
    "phase",
    "sign",
    "time",
    "amplitude",
    "stuck",
    "reward",
    "deflection",
    "deflection_rate",
)


def _record(
    rec: dict[str, np.ndarray], k: int, core: Any, info: dict[str, Any], ended: np.ndarray, rewards: Any
) -> None:
    """Step ``k``'s values into ``rec`` (an ended copy: velocity 0, its scheduled target)."""
    rec["velocity"][:, k] = np.where(ended, 0.0, info["mean_velocity"])
    rec["target"][:, k] = np.where(ended, core.targets[:, min(k, core.targets.shape[1] - 1)], info["target"])
    rec["deflection"][:, k] = info["deflection"]
    rec["deflection_rate"][:, k] = core.states[:, V2] - core.states[:, V1]
    rec["phase_command"][:, k] = core.outputs[:, O_PHASE_COMMAND]
    rec["phase"][:, k] = info["phase_shift"]
    rec["sign"][:, k] = info["detuning_sign"]
    rec["time"][:, k] = info["time"]
    rec["amplitude"][:, k] = info["amplitude"]
    rec["stuck"][:, k] = info["stuck_fraction"]
    rec["reward"][:, k] = rewards


def rollout(
    policy: Any,
    episodes: list[Episode],
    config: dict[str, Any] | None = None,
    steps: int | None = None,
    deterministic: bool = True,
) -> Rollout:
    """Run ``policy`` on ``episodes`` of the env ``config`` (its ``max_episode_steps`` unless
    ``steps`` is given), all at once.  ``policy`` has the SB3 ``predict`` interface; its state is
    threaded through and reset at the start (``episode_start`` True on the first step only).
    A policy with ``for_engine(engine)`` (:class:`EngineBound`) is
    built for the rollout's engine first.  The engine's config is ``config`` deep-merged with
    the policy's ``env_overrides`` (:attr:`agents.controllers.base.BasePolicy.env_overrides`,
    e.g. the error-integral observation a policy was trained on); they may only set keys of
    :data:`POLICY_ENV_KEYS`, which change what the policy observes but neither the plant nor
    the reward, so the scenarios and the scoring stay the same for every policy.
    """
    if not episodes:
        raise ValueError("rollout needs at least one episode")
    cfg = dict(config or {})
    if steps is not None:
        cfg["max_episode_steps"] = int(steps)
    cfg = with_policy_overrides(cfg, policy)
    core = VibroBotEngine(len(episodes), cfg)
    n, t_steps = core.n, core.max_steps
    t0 = time.perf_counter()
    for i, ep in enumerate(episodes):
        core.reset_one(i, seed=ep.seed, options=ep.options())
    if hasattr(policy, "for_engine"):  # e.g. the MPC oracle, which reads this engine's copies
        policy = policy.for_engine(core)
    obs = core.obs.copy()
    rec = {k: np.zeros((n, t_steps)) for k in RECORDED}
    terminal_event = np.zeros(n, dtype=np.int64)
    terminal_step = np.full(n, -1, dtype=np.int64)
    state = None
    starts = np.ones(n, dtype=np.bool_)
    for k in range(t_steps):
        actions, state = policy.predict(obs, state=state, episode_start=starts, deterministic=deterministic)
        starts = np.zeros(n, dtype=np.bool_)
        acts = check_action(np.asarray(actions, dtype=np.float64).reshape(n, -1), n, core.action_size)
        ended = terminal_step >= 0
        obs, rewards, _, _ = core.step_all(acts, active=~ended if ended.any() else None)
        info = core.infos()
        hit = ~ended & (core.outputs[:, O_TERMINAL_EVENT] != TERMINAL_NONE)
        terminal_event[hit] = core.outputs[hit, O_TERMINAL_EVENT].astype(np.int64)
        terminal_step[hit] = k
        _record(rec, k, core, info, ended, rewards)
    wall = time.perf_counter() - t0
    rec["sign"] = rec["sign"].astype(np.int64)
    return Rollout(
        **rec,
        terminal_event=terminal_event,
        terminal_step=terminal_step,
        params=list(core.episode_params),
        v_top=float(core.scales.velocity),
        wall_time=wall,
        episodes=list(episodes),
    )
