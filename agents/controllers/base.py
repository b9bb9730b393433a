"""The ``predict`` plumbing of every VibroBot-v1 policy (Stable-Baselines3's interface).

Design notes and rationale: docs/agents_design.md, section ``agents/controllers/base.py``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.envs import plant_scales
from vibrobot_env.envs.data_contract import OBS_LAYOUT, OBS_LAYOUT_VERSION, OBS_LAYOUTS, OBS_SIZE
from vibrobot_env.params import VibroParams

#: Observation widths of the env's layouts (8: version 1; 9: with ``error_integral``).
OBS_SIZES = tuple(sorted({len(names) for names in OBS_LAYOUTS.values()}))

# The observation layout is the env's (vibrobot_env.envs.data_contract); re-exported for policies.
__all__ = [
    "OBS_LAYOUT",
    "OBS_LAYOUT_VERSION",
    "OBS_SIZE",
    "OBS_SIZES",
    "BasePolicy",
    "default_v_top",
    "env_core",
]


def env_core(env: Any):
    """The :class:`~vibrobot_env.envs.VibroBotEngine` behind a single env (also wrapped by
    ``gym.make``), the native vector env, the SB3 adapter (also under ``VecMonitor`` /
    ``VecNormalize``) or a core itself."""
    seen = 0
    while seen < 20:
        seen += 1
        if hasattr(env, "scales") and hasattr(env, "step_all"):
            return env
        if hasattr(env, "engine"):
            return env.engine
        if hasattr(env, "venv"):
            env = env.venv
        elif hasattr(env, "unwrapped") and env.unwrapped is not env:
            env = env.unwrapped
        else:
            break
    raise ValueError(f"cannot find a VibroBot core in {env!r}")


def default_v_top(params: VibroParams) -> float:
    """The env's velocity normaliser for a plant with nominal parameters ``params``."""

    return float(plant_scales(params).velocity)


def _as_batch(
    observation: ArrayLike, sizes: tuple[int, ...] = (OBS_SIZE,)
) -> tuple[NDArray[np.float64], bool]:
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    if single:
        obs = obs[None, :]
    if obs.ndim != 2 or obs.shape[1] not in sizes:
        shapes = " or ".join(f"({s},) or (N, {s})" for s in sizes)
        raise ValueError(f"observation must have shape {shapes}, got {np.shape(observation)}")
    if not np.isfinite(obs).all():
        raise ValueError("observation must be finite")
    return obs, single


def _episode_starts(episode_start: Any, n: int) -> NDArray[np.bool_]:
    if episode_start is None:
        return np.zeros(n, dtype=np.bool_)
    starts = np.asarray(episode_start, dtype=np.bool_).reshape(-1)
    if starts.size == 1:
        return np.full(n, bool(starts[0]))
    if starts.size != n:
        raise ValueError(f"episode_start must have {n} entries, got {starts.size}")
    return starts


class BasePolicy:
    """Common ``predict`` plumbing: single/batched observations and recurrent-style state.

    Subclasses implement :meth:`_act` on a batch (N, 8) (or (N, 9), see :attr:`obs_sizes`)
    of float64 observations and return actions (N, 2); stateful ones set :attr:`state_size`
    > 0 and implement :meth:`initial_state` too.
    """

    #: Short name used in benchmark tables.
    name = "policy"
    #: Number of state variables per env copy (0: stateless, ``state`` is always None).
    state_size = 0
    #: Observation widths this policy accepts (default: every layout of the env; the
    #: hand-written controllers read the first 8 components only).
    obs_sizes: tuple[int, ...] = OBS_SIZES

    @property
    def env_overrides(self) -> dict[str, Any]:
        """Env config overrides this policy needs from the env it acts in (default none),
        e.g. ``{"observation": {"error_integral": {"enabled": True, "gain": 0.1, "limit": 1.0}}}``
        for a policy trained on the error-integral observation.  The benchmark rollout
        (:func:`agents.evaluation.rollout.rollout`) deep-merges them into the suite's config;
        they may only touch the observation's layout (key ``observation``), never the plant or
        the reward."""
        return {}

    def predict(
        self, observation: ArrayLike, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        """SB3-style predict; docs/agents_design.md, section ``agents/controllers/base.py``."""
        obs, single = _as_batch(observation, self.obs_sizes)
        n = obs.shape[0]
        if self.state_size == 0:
            actions = self._act(obs, None, deterministic)[0]
            new_state = None
        else:
            starts = _episode_starts(episode_start, n)
            if state is None or starts.all():
                self.restart()
            if state is None:
                st = self.initial_state(n)
            else:
                st = np.array(state, dtype=np.float64).reshape(n, self.state_size)
                if starts.any():
                    st[starts] = self.initial_state(int(starts.sum()))
            actions, new_state = self._act(obs, st, deterministic)
            if single:
                new_state = new_state[0]
        actions = np.asarray(actions, dtype=np.float32)
        return (actions[0] if single else actions), new_state

    def restart(self) -> None:
        """Called when every episode of the batch starts afresh (a new rollout): a policy with
        a random generator re-seeds it here, so that an episode's result does not depend on
        what ran before it."""

    def initial_state(self, n: int) -> NDArray[np.float64]:
        """State of ``n`` fresh episodes, shape (n, state_size)."""
        return np.zeros((n, self.state_size))

    def _act(
        self, obs: NDArray[np.float64], state: NDArray[np.float64] | None, deterministic: bool
    ) -> tuple[np.ndarray, Any]:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
