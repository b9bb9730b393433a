"""Batched engine behind :class:`VibroBotEnv`, :class:`VibroBotVectorEnv` and the SB3 adapter.

It owns N copies of the plant: states, per-episode parameters, target schedules, random
generators and step counters, all laid out as :mod:`vibrobot_env.envs.data_contract` names them.
All three front ends call it, so a given seed and action sequence produce the same
trajectory in each of them, and :meth:`VibroBotEngine.episode_end` decides for all of them
when an episode ends.  Copy ``i`` of a vector env seeded with ``seed`` uses ``seed + i``,
like gymnasium's ``SyncVectorEnv``.
"""

from __future__ import annotations

import itertools
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from vibrobot_env.config import error_integral_option, is_real_number, make_config, plant_params
from vibrobot_env.dynamics import (
    STATUS_DEGENERATE,
    STATUS_TOO_MANY_SWITCHES,
    X1,
    X2,
    SwitchAccumulationError,
    check_state,
)
from vibrobot_env.dynamics import make_state as make_plant_state
from vibrobot_env.envs import data_contract, kernel
from vibrobot_env.envs import options as env_option_layouts
from vibrobot_env.envs.data_contract import (
    M_STEPS,
    M_TIME,
    NOISE_AMPLITUDE,
    NOISE_VELOCITY,
    O_REWARD,
    O_STATUS,
    O_TERMINAL_EVENT,
    P_ALPHA,
    P_BETA,
    P_DELTA,
    P_EPS,
    step_result,
)
from vibrobot_env.envs.kernel import step_copy
from vibrobot_env.envs.options import NO_INVERSE, env_options, inverse_table
from vibrobot_env.envs.targets import TargetStream, sample_schedule, schedule_from_option
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.params import VibroParams

RESET_OPTION_KEYS = ("state", "target_schedule", "params")
#: Targets an open-horizon episode draws at a time (at reset, and when its next step needs
#: more): an episode that ends early does not pay for targets it never reached.
TARGET_CHUNK = 64
#: Action dtypes the single env's step passes to the compiled step as they are.
FAST_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))
#: What a failed step's status means (dynamics.STATUS_*).
FAILURES = {
    STATUS_TOO_MANY_SWITCHES: "stick/slip switches accumulated beyond the step's budget (Zeno-like)",
    STATUS_DEGENERATE: "degenerate contact (the event search did not converge in a segment)",
}
#: Steps of fewer excitation periods than this (copies x periods per step) run on one thread:
#: below it, handing the work to a second thread costs more than it saves.
THREADED_MIN_PERIODS = 256


def default_num_threads() -> int:
    """Threads a batched step may use: the CPUs this process may run on, at most 2."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    return max(1, min(2, cpus))


@dataclass(frozen=True)
class PlantScales:
    """Normalisation of the observation: reachable steady velocities and the amplitude scale."""

    v_min: float
    v_max: float
    amplitude: float

    @property
    def velocity(self) -> float:
        """Top speed ``max(|v_min|, |v_max|)``: the reward and velocity normaliser."""
        return max(abs(self.v_min), abs(self.v_max))


def plant_scales(params: VibroParams) -> PlantScales:
    """Reachable steady-velocity range from the exact steady-state map, and the amplitude scale
    ``beta / (sqrt(2) delta)`` (eq. 35 at delta -> 0: the steady amplitude at phi0 = pi)."""
    amp = params.beta / (math.sqrt(2.0) * params.delta)
    vmap = exact_velocity_map(params)
    return PlantScales(float(vmap.v_min), float(vmap.v_max), amp)


class EngineObservation:
    """The observation layout's names and version of a front end built on ``self.engine``
    (the single env, the vector env and the SB3 adapter read them from their engine)."""

    engine: VibroBotEngine

    @property
    def obs_components(self) -> tuple[str, ...]:
        """Names of the observation components, in order (the engine's layout)."""
        return self.engine.obs_components

    @property
    def obs_layout_version(self) -> int:
        """The observation layout version (1: 8 components; 2: plus ``error_integral``; 3:
        with the history or privileged option)."""
        return self.engine.obs_layout_version

    @property
    def privileged_components(self) -> tuple[str, ...]:
        """Names of the ``privileged`` key's components (empty: the option is off)."""
        return env_option_layouts.privileged_components(self.engine.options)


@dataclass
class EpisodeStart:
    """A validated reset of one copy, not applied yet (:meth:`VibroBotEngine.plan_reset`).

    ``rng`` is the copy's generator after the reset's draws; ``rng_state`` its state before
    them when it is the copy's running generator (None for a freshly seeded one), so that a
    reset refused later (another copy's, in a batch) can put the draws back."""

    rng: np.random.Generator
    rng_state: dict[str, Any] | None
    params: VibroParams
    targets: np.ndarray
    stream: TargetStream | None
    state: np.ndarray | None

    def undo_draws(self) -> None:
        """Put the running generator back where it was before this reset's draws."""
        if self.rng_state is not None:
            self.rng.bit_generator.state = self.rng_state


class VibroBotEngine:
    """N plants stepped by one compiled call; see :mod:`vibrobot_env.envs.vibrobot`.

    Per-copy arrays (rows are copies; columns are the slots of :mod:`~vibrobot_env.envs.data_contract`):
    ``records`` holds the float64 fields of each copy, viewed as ``states`` (plant states),
    ``copy_params``, ``memory``, ``noise`` (the measurement noise of the coming step) and
    ``outputs``; ``obs`` (float32) and ``targets`` (per-step schedules) are separate arrays.
    An open-horizon engine (the v1 single env) draws its random targets as each episode goes,
    :data:`TARGET_CHUNK` at a time: entries of ``targets`` not drawn yet are NaN, and a step
    draws what it needs before the compiled step reads it.

    ``obs`` is laid out as :attr:`obs_layout` says (``data_contract.observation_layout(config)``):
    :attr:`obs_components` (names) of layout version :attr:`obs_layout_version`; with the config
    option ``observation.error_integral`` (:attr:`error_integral`: its gain and limit, or None)
    a 9th component ``error_integral``, computed in the compiled step.

    A refused :meth:`reset_one`, :meth:`reset_many`, :meth:`step_one` or :meth:`step_all`
    changes nothing (random generators included).  Copies (``pickle``, ``copy.deepcopy``) are
    exact: the copy continues every episode bit for bit, independently of the original (the
    field views into ``records`` are rebuilt; worker threads are not copied).
    """

    params: VibroParams
    """The nominal plant (a copy's episode may differ: :attr:`episode_params`)."""

    def __init__(
        self,
        num_envs: int,
        config: dict[str, Any] | str | None = None,
        num_threads: int | None = None,
        version: int | None = None,
        open_horizon: bool = False,
    ):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        if num_threads is not None and (not isinstance(num_threads, int) or num_threads < 1):
            raise ValueError(f"num_threads must be a positive int or None, got {num_threads!r}")
        self.n = num_envs
        self.num_threads = default_num_threads() if num_threads is None else num_threads
        self._pool: ThreadPoolExecutor | None = None
        self.config = make_config(config, version)
        self.version = int(self.config["version"])
        self.params = plant_params(self.config)
        self.randomized = {k: v for k, v in self.config["domain_randomization"].items() if v is not None}
        self._check_speeds()  # before the exact map, which may take seconds to compute
        self.scales = plant_scales(self.params)
        cfg_t = self.config["target"]
        if cfg_t["range"] is not None:
            self.target_range = (float(cfg_t["range"][0]), float(cfg_t["range"][1]))
        else:
            m = cfg_t["range_margin"]
            self.target_range = (m * self.scales.v_min, m * self.scales.v_max)
        # an open horizon (the v1 single env under gym.make's TimeLimit) never truncates here
        # and draws targets for as long as the episode lasts
        self.max_steps: int | None = None if open_horizon else int(self.config["max_episode_steps"])
        self._horizon = math.inf if self.max_steps is None else self.max_steps
        if open_horizon and self.version < 1:
            raise ValueError("an open horizon needs env version >= 1 (v0 truncates itself)")
        envelope = self.config.get("envelope", {})
        self.deflection_limits = (
            -float(envelope["rest_length"]) if envelope.get("rest_length") is not None else -math.inf,
            float(envelope["max_stretch"]) if envelope.get("max_stretch") is not None else math.inf,
        )
        noise = self.config["observation_noise"]
        self.noise_std = (float(noise["velocity"]), float(noise["amplitude"]))
        self._noisy = self.noise_std != (0.0, 0.0)
        self.error_integral = error_integral_option(self.config)
        self.options = env_options(self.config)  # issue 22's (vibrobot_env.envs.options)
        self.action_size = len(self.options.action_components)
        self.inverse = inverse_table(self.params) if self.options.needs_inverse else NO_INVERSE
        self.obs_layout = data_contract.observation_layout(self.config)
        self.records = np.zeros((self.n, data_contract.RECORD_SIZE))
        self._make_views()
        self.episode_params: list[VibroParams] = [self.params] * self.n
        self.targets = np.zeros((self.n, int(self.config["max_episode_steps"])))
        self.streams: list[TargetStream | None] = [None] * self.n
        self.row_size = self.options.row_size(self.obs_layout)  # with the privileged part
        self.obs = np.zeros((self.n, self.row_size), dtype=np.float32)
        self.rngs = [np.random.default_rng() for _ in range(self.n)]
        self._all_active = np.ones(self.n, dtype=np.bool_)
        self._all_active.flags.writeable = False
        self._filled = [self.targets.shape[1]] * self.n  # valid entries of each targets row
        self._make_rows()
        self._nominal_param_row = self._param_row(self.params)
        for i in range(self.n):
            self._set_params(i, self.params)
        # the largest |target| the observation can show
        self._target_bound = (
            float(data_contract.OBS_HIGH[data_contract.OBS_TARGET_VELOCITY]) * self.scales.velocity
        )
        # v1 draws its random targets in target_range (checked at a reset that draws them)
        self._range_shown = max(abs(self.target_range[0]), abs(self.target_range[1])) <= self._target_bound

    # ------------------------------------------------------------------ set-up helpers
    #: Attributes that are views into ``records``/``targets``/``obs`` (rebuilt, not copied).
    _VIEWS = ("states", "copy_params", "memory", "noise", "outputs", "_rows")

    def _make_views(self) -> None:
        """The field views into ``records`` (:func:`data_contract.record_field`) and the row views."""
        self.states = data_contract.record_field(self.records, "state")
        self.copy_params = data_contract.record_field(self.records, "params")
        self.memory = data_contract.record_field(self.records, "memory")
        self.noise = data_contract.record_field(self.records, "noise")
        self.outputs = data_contract.record_field(self.records, "outputs")
        if hasattr(self, "targets"):
            self._make_rows()

    def __getstate__(self) -> dict[str, Any]:
        """The engine without its views (pickle and deepcopy would turn them into separate
        arrays, which the compiled step would not write) and without worker threads."""
        state = {k: v for k, v in self.__dict__.items() if k not in self._VIEWS}
        state["_pool"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._all_active = np.ones(self.n, dtype=np.bool_)
        self._all_active.flags.writeable = False
        self._make_views()

    def _make_rows(self) -> None:
        """Row views for the single-copy fast path (rebuilt when ``targets`` grows)."""
        self._rows = [
            (self.records[i], self.targets[i], self.obs[i], self.outputs[i], self.memory[i])
            for i in range(self.n)
        ]

    def _check_speeds(self) -> None:
        """Eq. (9) and non-resonance for every rotor speed the env can use (construction time)."""
        prm0 = self.params
        corners = [prm0]
        if self.randomized:
            lo = {k: v[0] for k, v in self.randomized.items()}
            hi = {k: v[1] for k, v in self.randomized.items()}
            try:
                corners = [
                    prm0.replace(**lo),
                    prm0.replace(**hi),
                    prm0.replace(**{**lo, "alpha": hi.get("alpha", prm0.alpha)}),
                ]
            except ValueError as err:
                raise ValueError(f"config key 'domain_randomization': {err}") from None
        for prm in corners:
            self.check_plant(prm, "config key 'phase_slew' = {slew}")

    def check_plant(self, prm: VibroParams, where: str) -> None:
        """Eq. (9) and non-resonance for every rotor speed the env would use on plant ``prm``:
        the nominal speeds of both detuning signs and the slewing speeds of rotor 2."""
        slew = float(self.config["phase_slew"])
        for sign in (1, -1):
            nu = prm.rotor_speed(sign)
            up, down = kernel.slew_rates(prm.alpha, nu, slew)
            for speed in (nu, nu + up, nu - down):
                try:
                    prm.check_rotor_speed(speed, f"rotor speed (sign {sign:+d}, slew)")
                except ValueError as err:
                    raise ValueError(f"{where.format(slew=slew)}: {err}") from None

    def _param_row(self, prm: VibroParams) -> np.ndarray:
        """The parameter field of a copy running plant ``prm`` (data_contract.PARAM_SLOTS)."""
        c = self.config
        values = {
            "eps": prm.eps,
            "alpha": prm.alpha,
            "beta": prm.beta,
            "delta": prm.delta,
            "periods_per_step": c["periods_per_step"],
            "phase_slew": c["phase_slew"],
            "velocity_scale": self.scales.velocity,
            "amplitude_scale": self.scales.amplitude,
            "control_change_weight": c["reward"]["control_change_weight"],
            "deflection_min": self.deflection_limits[0],
            "deflection_max": self.deflection_limits[1],
            "standing_still_baseline": 1.0 if self.version >= 1 else 0.0,
            "terminal_penalty": c["reward"].get("terminal_penalty", 0.0),
            # the kernel's error-integral update is off while the limit slot is 0
            "error_integral_gain": self.error_integral["gain"] if self.error_integral else 0.0,
            "error_integral_limit": self.error_integral["limit"] if self.error_integral else 0.0,
            "history_length": self.options.history_length,
            "privileged": 1.0 if self.options.privileged else 0.0,
            "velocity_actions": 1.0 if self.options.velocity_actions else 0.0,
            "target_age_limit": float(self.options.target_age_limit),
        }
        return np.array([values[name] for name in data_contract.PARAM_SLOTS], dtype=np.float64)

    def _set_params(self, i: int, prm: VibroParams) -> None:
        self.episode_params[i] = prm
        if prm is self.params:
            self.copy_params[i] = self._nominal_param_row
            return
        row = self.copy_params[i]
        row[:] = self._nominal_param_row
        row[P_EPS] = prm.eps
        row[P_ALPHA] = prm.alpha
        row[P_BETA] = prm.beta
        row[P_DELTA] = prm.delta

    def _sample_params(self, rng: np.random.Generator) -> VibroParams:
        if not self.randomized:
            return self.params
        draws = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in sorted(self.randomized.items())}
        return self.params.replace(**draws)

    def _params_from_option(self, prm: Any) -> VibroParams:
        if isinstance(prm, dict):
            for key, value in prm.items():
                if not is_real_number(value):  # as configs: no numeric strings, no bools
                    raise ValueError(f"reset option 'params': {key} must be a number, got {value!r}")
            try:
                prm = self.params.replace(**prm)
            except (TypeError, ValueError) as err:
                raise ValueError(f"reset option 'params': {err}") from None
        if not isinstance(prm, VibroParams):
            raise ValueError(f"reset option 'params' must be VibroParams or a dict, got {prm!r}")
        return prm

    def _state_from_option(self, state: Any, prm: VibroParams, nu: float) -> np.ndarray:
        try:
            st = np.asarray(state, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"reset option 'state' must be numeric, got {state!r}") from None
        if st.shape == (6,):
            if not np.isfinite(st).all():
                raise ValueError(f"reset option 'state' must be finite, got {st.tolist()}")
            st = make_plant_state(prm, *st, rotor_speeds=(nu, nu))
        else:
            try:
                st = check_state(st, "reset option 'state'")
            except ValueError as err:
                raise ValueError(f"{err} (or give 6 values x1, x2, v1, v2, phi1, phi2)") from None
        deflection = float(st[X2] - st[X1])
        lo, hi = self.deflection_limits
        if deflection <= lo:
            raise ValueError(
                f"reset option 'state': the deflection x2 - x1 = {deflection:g} is at or beyond the "
                f"collision bound -rest_length = {lo:g} of the envelope"
            )
        if deflection >= hi:
            raise ValueError(
                f"reset option 'state': the deflection x2 - x1 = {deflection:g} is at or beyond the "
                f"over-stretch bound max_stretch = {hi:g} of the envelope"
            )
        return st

    # ------------------------------------------------------------------ reset / step
    def reset_one(
        self, i: int, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in copy ``i``; returns its observation and info.  A refused
        reset (``ValueError``, ``TypeError``) leaves the copy's running episode as it was."""
        self.start_episode(i, self.plan_reset(i, seed, options))
        return self.obs[i].copy(), self.info(i)

    def reset_many(self, indices: Any, seeds: Any, options: dict[str, Any] | None = None) -> None:
        """Start new episodes in copies ``indices`` (seeds ``seeds``, one per index, None for
        none); all of them or, if one is refused, none of them."""
        starts: list[EpisodeStart] = []
        try:
            for i, seed in zip(indices, seeds, strict=True):
                starts.append(self.plan_reset(int(i), seed, options))
        except BaseException:
            for start in reversed(starts):
                start.undo_draws()
            raise
        for i, start in zip(indices, starts, strict=True):
            self.start_episode(int(i), start)

    def plan_reset(self, i: int, seed: Any = None, options: dict[str, Any] | None = None) -> EpisodeStart:
        """Validate a reset of copy ``i`` and make its draws; nothing of the copy changes but
        its running generator (when no ``seed`` is given), which a refusal puts back."""
        if options:
            options = dict(options)
            unknown = set(options) - set(RESET_OPTION_KEYS)
            if unknown:
                raise ValueError(
                    f"unknown reset option(s) {sorted(unknown)}; known: {list(RESET_OPTION_KEYS)}"
                )
        else:
            options = {}
        if seed is None:
            rng = self.rngs[i]
            rng_state = rng.bit_generator.state
        else:
            rng = np.random.default_rng(seed)
            rng_state = None
        try:
            return self._draw_episode(rng, rng_state, options)
        except BaseException:
            if rng_state is not None:
                rng.bit_generator.state = rng_state
            raise

    def _draw_episode(
        self, rng: np.random.Generator, rng_state: dict[str, Any] | None, options: dict[str, Any]
    ) -> EpisodeStart:
        prm = self._sample_params(rng)
        if options.get("params") is not None:
            prm = self._params_from_option(options["params"])
            self.check_plant(prm, "reset option 'params'")
        steps = self.targets.shape[1]
        stream = None
        if options.get("target_schedule") is not None:
            targets = schedule_from_option(options["target_schedule"], steps)
            self._check_targets(targets)
        elif self.version >= 1:
            if not self._range_shown:
                self._check_targets(np.array(self.target_range))  # raises: draws could not be shown
            stream = TargetStream(
                np.random.default_rng(rng.integers(2**63)), self.config["target"], self.target_range
            )
            # an open horizon draws its targets as the episode goes (the same values however
            # they are fetched: TargetStream); they lie in the target range checked above
            targets = stream.take(min(steps, TARGET_CHUNK) if self.max_steps is None else steps)
        else:
            targets = sample_schedule(rng, self.config["target"], self.target_range, steps)
            self._check_targets(targets)
        state = None
        if options.get("state") is not None:
            state = self._state_from_option(options["state"], prm, prm.rotor_speed(+1))
        return EpisodeStart(rng, rng_state, prm, targets, stream, state)

    def start_episode(self, i: int, start: EpisodeStart) -> None:
        """Apply a reset of copy ``i`` planned by :meth:`plan_reset` (nothing here can fail)."""
        self.rngs[i] = start.rng
        self.streams[i] = start.stream
        self._set_params(i, start.params)
        at_rest = start.state is None
        if not at_rest:
            self.states[i] = start.state
        targets = start.targets
        row = self.targets[i]
        row[: targets.shape[0]] = targets
        row[targets.shape[0] :] = np.nan  # not drawn yet: a step draws them before they are used
        self._filled[i] = targets.shape[0]
        kernel.reset_copy(self.records[i], self.obs[i], targets[0], at_rest, self.inverse)

    def _check_targets(self, targets: np.ndarray) -> None:
        """Refuse targets the observation cannot show (beyond its target_velocity bound)."""
        bound = self._target_bound
        worst = float(np.max(np.abs(targets)))
        if worst > bound:
            raise ValueError(
                f"target velocity {worst:g} is beyond what the observation can show: "
                f"|target| <= {bound:g} (= {data_contract.OBS_HIGH[data_contract.OBS_TARGET_VELOCITY]:g}"
                f" v_top, v_top = {self.scales.velocity:g})"
            )

    def _extend_targets(self, i: int) -> None:
        """Targets for copy ``i``'s next step in an open-horizon engine (entries up to the
        step's index + 1): its stream draws the next :data:`TARGET_CHUNK` after those it drew;
        a user schedule holds its last value.  When a row is full, all rows double."""
        capacity = self.targets.shape[1]
        if self._filled[i] >= capacity:
            more = np.repeat(self.targets[:, -1:], capacity, axis=1)
            self.targets = np.concatenate([self.targets, more], axis=1)
            self._make_rows()
            for j in range(self.n):
                if self.streams[j] is None:
                    self._filled[j] = 2 * capacity  # a held value is known for ever
            capacity *= 2
        stream = self.streams[i]
        if stream is not None:
            filled = self._filled[i]
            n = min(TARGET_CHUNK, capacity - filled)
            self.targets[i, filled : filled + n] = stream.take(n)
            self._filled[i] = filled + n

    @property
    def obs_components(self) -> tuple[str, ...]:
        """Names of the observation components, in order (:func:`data_contract.observation_layout`)."""
        return self.obs_layout.components

    @property
    def obs_layout_version(self) -> int:
        """The observation layout version (1: the 8 components; 2: plus ``error_integral``)."""
        return self.obs_layout.version

    def observation_space(self) -> Any:
        """A front end's observation space: the layout's Box, or a Dict with the privileged part."""
        return env_option_layouts.observation_space(self.obs_layout, self.options)

    def present(self, rows: np.ndarray) -> Any:
        """What a front end returns for observation rows: a copy, or the privileged Dict."""
        return env_option_layouts.present(self.obs_layout, self.options, rows)

    @property
    def steps(self) -> np.ndarray:
        """Steps since reset, per copy."""
        return self.memory[:, M_STEPS].astype(np.int64)

    def _draw_noise(self, i: int) -> None:
        """Measurement noise of copy ``i``'s coming step, from its generator."""
        std_v, std_a = self.noise_std
        rng = self.rngs[i]
        self.noise[i, NOISE_VELOCITY] = float(rng.normal(0.0, std_v)) if std_v > 0 else 0.0
        self.noise[i, NOISE_AMPLITUDE] = float(rng.normal(0.0, std_a)) if std_a > 0 else 0.0

    def episode_end(self, i: int | None = None) -> tuple[Any, Any]:
        """``(terminated, truncated)`` of copy ``i`` (bools) or of all copies (bool arrays),
        by :func:`data_contract.episode_end`."""
        if i is None:
            return data_contract.episode_end(
                self.outputs[:, O_TERMINAL_EVENT], self.memory[:, M_STEPS], self._horizon
            )
        terminated, truncated = data_contract.episode_end(
            self.outputs[i, O_TERMINAL_EVENT], self.memory[i, M_STEPS], self._horizon
        )
        return bool(terminated), bool(truncated)

    def step_one(self, i: int, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Step copy ``i`` (the single env's fast path); returns obs, reward, terminated,
        truncated and info.  ``action`` is validated as :func:`data_contract.check_action` says."""
        size = self.action_size
        if type(action) is not np.ndarray or action.shape != (size,) or action.dtype not in FAST_DTYPES:
            action = data_contract.check_action(action, size=size)
        record, targets, obs, outputs, memory = self._rows[i]
        # (a closed horizon holds its last target: v0 steps on after its truncation)
        extend = self.max_steps is None and memory[M_STEPS] + 2.0 > self._filled[i]
        if (self._noisy or extend) and not np.isfinite(action).all():
            # refused before the noise draw and the target draw (the compiled step refuses a
            # non-finite action too, but only after them)
            data_contract.check_action(action, size=size)
        if self._noisy:
            self._draw_noise(i)
        if extend:
            self._extend_targets(i)
            record, targets, obs, outputs, memory = self._rows[i]
        status = step_copy(record, action, targets, obs, self.inverse)
        if status != 0:
            raise self._failure(i, status, action)
        reward, terminated, truncated, info = step_result(outputs, self._horizon)
        return obs.copy(), reward, terminated, truncated, info

    def step_all(
        self, actions: np.ndarray, active: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Step all copies (or those with ``active[i]``) in one parallel compiled call.

        Returns obs, rewards, terminated, truncated; inactive copies keep their observation,
        reward 0 and are neither terminated nor truncated.
        """
        actions = data_contract.check_action(actions, self.n, self.action_size)
        if self.max_steps is None:
            for i in np.flatnonzero(self.memory[:, M_STEPS] + 2.0 > self._filled):
                if self.memory[i, M_STEPS] + 2.0 > self._filled[i]:  # (an earlier growth may cover it)
                    self._extend_targets(int(i))
        everyone = active is None
        if everyone:
            active = self._all_active
        if self._noisy:
            for i in np.flatnonzero(active):
                self._draw_noise(int(i))
        self._run_kernel(actions, active)
        status = self.outputs[:, O_STATUS]
        if status.any():
            i = int(np.flatnonzero(status)[0])
            raise self._failure(i, int(status[i]), actions[i])
        terminated, truncated = self.episode_end()
        if everyone:
            return self.obs.copy(), self.outputs[:, O_REWARD].copy(), terminated, truncated
        rewards = np.where(active, self.outputs[:, O_REWARD], 0.0)
        return self.obs.copy(), rewards, terminated & active, truncated & active

    def _run_kernel(self, actions: np.ndarray, active: np.ndarray) -> None:
        """One compiled step of this engine's own copies (see :meth:`step_records`)."""
        self.step_records(self.records, actions, self.targets, self.obs, active)

    def step_records(
        self,
        records: np.ndarray,
        actions: np.ndarray,
        targets: np.ndarray,
        obs: np.ndarray,
        active: np.ndarray,
    ) -> None:
        """Step any batch of copy records (this engine's, or clones of them, e.g. the
        candidate futures of a predictive controller) in one compiled call, split over this
        engine's own threads when the batch is large enough.  The kernel releases the GIL;
        nothing global is configured.  Arguments as :func:`kernel.step_copies`."""
        width = self.row_size
        if obs.ndim != 2 or obs.shape[1] != width:
            raise ValueError(f"obs must have shape (N, {width}) (the engine's rows), got {obs.shape}")
        if actions.ndim != 2 or actions.shape[1] != self.action_size:  # e.g. controls for velocity
            raise ValueError(f"actions must have shape (N, {self.action_size}), got {actions.shape}")
        n = records.shape[0]
        periods = n * int(self.config["periods_per_step"])
        threads = min(self.num_threads, n)
        if threads == 1 or periods < THREADED_MIN_PERIODS:
            kernel.step_copies(records, actions, targets, obs, active, 0, n, self.inverse)
            return
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.num_threads, thread_name_prefix="vibrobot-engine")
        bounds = np.linspace(0, n, threads + 1).astype(int)
        jobs = [
            self._pool.submit(kernel.step_copies, records, actions, targets, obs, active, a, b, self.inverse)
            for a, b in itertools.pairwise(bounds.tolist())
        ]
        for job in jobs:
            job.result()

    def close(self) -> None:
        """Stop this engine's worker threads (if any were started)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def _failure(self, i: int, status: int, action: np.ndarray) -> Exception:
        if status == kernel.STATUS_BAD_ACTION:
            return ValueError(f"action must be finite, got {np.asarray(action).tolist()}")
        return SwitchAccumulationError(
            f"plant integration failed in env copy {i} at t = {self.memory[i, M_TIME]:.6g}: "
            f"{FAILURES.get(status, f'unknown status {status}')}; params {self.episode_params[i]}"
        )

    def info(self, i: int) -> dict[str, Any]:
        """Physical quantities of copy ``i`` after its last step (dimensionless units)."""
        return data_contract.info_from_outputs(self.outputs[i])

    def infos(self) -> dict[str, np.ndarray]:
        """:meth:`info` of all copies as arrays."""
        return data_contract.infos_from_outputs(self.outputs)
