"""Batched engine behind :class:`VibroBotEnv`, :class:`VibroBotVectorEnv` and the SB3 adapter.

It owns N copies of the plant: states, per-episode parameters, target schedules, random
generators and step counters.  All three front ends call it, so a given seed and action
sequence produce the same trajectory in each of them.  Copy ``i`` of a vector env seeded
with ``seed`` uses ``seed + i``, like gymnasium's ``SyncVectorEnv``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from vibrobot_env.config import make_config, plant_params
from vibrobot_env.dynamics import PHI1, PHI2, STATE_SIZE, amplitude_of, check_state, make_state
from vibrobot_env.envs import kernel
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.params import VibroParams

RESET_OPTION_KEYS = ("state", "target_schedule", "params")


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


def check_action(action: Any, n: int | None = None) -> np.ndarray:
    """Validate an action (shape (2,) or (n, 2)); NaN or inf raises ``ValueError``.

    Out-of-range values are allowed and clipped by the kernel (component 0 to [-1, 1];
    component 1 only matters by its sign).
    """
    arr = np.asarray(action, dtype=np.float64)
    shape = (2,) if n is None else (n, 2)
    if arr.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"action must be finite, got {arr.tolist()}")
    return arr


class VibroBotCore:
    """N plants stepped by one compiled call; see :mod:`vibrobot_env.envs.vibrobot`."""

    def __init__(self, num_envs: int, config: dict[str, Any] | None = None):
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}")
        self.n = num_envs
        self.config = make_config(config)
        self.params = plant_params(self.config)
        self.scales = plant_scales(self.params)
        cfg_t = self.config["target"]
        if cfg_t["range"] is not None:
            self.target_range = (float(cfg_t["range"][0]), float(cfg_t["range"][1]))
        else:
            m = cfg_t["range_margin"]
            self.target_range = (m * self.scales.v_min, m * self.scales.v_max)
        self.max_steps = int(self.config["max_episode_steps"])
        self.randomized = {k: v for k, v in self.config["domain_randomization"].items()
                           if v is not None}
        self._check_speeds()
        self.states = np.zeros((self.n, STATE_SIZE))
        self.p = np.zeros((self.n, kernel.N_PARAM))
        self.episode_params: list[VibroParams] = [self.params] * self.n
        self.targets = np.zeros((self.n, self.max_steps))
        self.mem = np.zeros((self.n, kernel.N_MEM))  # see vibrobot_env.envs.kernel
        self.obs = np.zeros((self.n, kernel.OBS_SIZE), dtype=np.float32)
        self.aux = np.zeros((self.n, kernel.N_AUX))
        self.rngs = [np.random.default_rng() for _ in range(self.n)]
        for i in range(self.n):
            self._set_params(i, self.params)

    # ------------------------------------------------------------------ set-up helpers
    def _check_speeds(self) -> None:
        """Eq. (9) and non-resonance for every rotor speed the env can use (construction time)."""
        slew = float(self.config["phase_slew"])
        corners = [self.params]
        if self.randomized:
            lo = {k: v[0] for k, v in self.randomized.items()}
            hi = {k: v[1] for k, v in self.randomized.items()}
            try:
                corners = [self.params.replace(**lo), self.params.replace(**hi),
                           self.params.replace(**{**lo, "alpha": hi.get("alpha", self.params.alpha)})]
            except ValueError as err:
                raise ValueError(f"config key 'domain_randomization': {err}") from None
        for prm in corners:
            for sign in (1, -1):
                nu = prm.rotor_speed(sign)
                up, down = kernel.slew_rates(prm.alpha, nu, slew)
                for speed in (nu, nu + up, nu - down):
                    try:
                        prm.check_rotor_speed(speed, f"rotor speed (sign {sign:+d}, slew)")
                    except ValueError as err:
                        raise ValueError(f"config key 'phase_slew' = {slew}: {err}") from None

    def _set_params(self, i: int, prm: VibroParams) -> None:
        self.episode_params[i] = prm
        c = self.config
        self.p[i] = (prm.eps, prm.alpha, prm.beta, prm.delta, c["periods_per_step"],
                     c["phase_slew"], self.scales.velocity, self.scales.amplitude,
                     c["reward"]["control_change_weight"])

    def _sample_params(self, rng: np.random.Generator) -> VibroParams:
        if not self.randomized:
            return self.params
        draws = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in sorted(self.randomized.items())}
        return self.params.replace(**draws)

    def _sample_targets(self, rng: np.random.Generator) -> np.ndarray:
        cfg = self.config["target"]
        lo, hi = self.target_range
        steps = self.max_steps
        if cfg["kind"] == "constant":
            return np.full(steps, rng.uniform(lo, hi))
        if cfg["kind"] == "schedule":
            raise ValueError("config key 'target.kind' = 'schedule' needs "
                             "reset(options={'target_schedule': ...})")
        n_seg = max(1, min(cfg["n_changes"] + 1, steps // cfg["min_hold"]))
        spare = steps - n_seg * cfg["min_hold"]
        lengths = cfg["min_hold"] + rng.multinomial(max(spare, 0), np.full(n_seg, 1.0 / n_seg))
        values = []
        value = rng.uniform(lo, hi)
        for _ in range(n_seg):
            values.append(value)
            forward = value >= 0.0
            if rng.uniform() < cfg["reversal_probability"]:
                forward = not forward
            a, b = (max(lo, 0.0), hi) if forward else (lo, min(hi, 0.0))
            if b <= a:
                a, b = lo, hi
            value = rng.uniform(a, b)
        return np.repeat(values, lengths)[:steps]

    def _schedule_from_option(self, schedule: Any) -> np.ndarray:
        """A user schedule: a number, per-step values, or ``[(start_step, value), ...]``."""
        steps = self.max_steps
        try:
            arr = np.asarray(schedule, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"reset option 'target_schedule' must be numeric, got {schedule!r}"
                             ) from None
        if not np.isfinite(arr).all():
            raise ValueError(f"reset option 'target_schedule' must be finite, got {arr.tolist()}")
        if arr.ndim == 0:
            return np.full(steps, float(arr))
        if arr.ndim == 1 and arr.size >= 1:
            out = np.full(steps, arr[-1])
            out[: min(arr.size, steps)] = arr[:steps]
            return out
        if arr.ndim == 2 and arr.shape[1] == 2 and arr.shape[0] >= 1:
            starts = arr[:, 0]
            if starts[0] != 0 or np.any(np.diff(starts) <= 0) or np.any(starts != np.round(starts)):
                raise ValueError("reset option 'target_schedule' pairs (start_step, value) need "
                                 f"integer, increasing start steps from 0; got {starts.tolist()}")
            idx = np.searchsorted(starts, np.arange(steps), side="right") - 1
            return arr[idx, 1]
        raise ValueError("reset option 'target_schedule' must be a number, a 1-d sequence of "
                         f"per-step targets or (start_step, value) pairs; got shape {arr.shape}")

    # ------------------------------------------------------------------ reset / step
    def reset_one(self, i: int, seed: int | None = None,
                  options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode in copy ``i``; returns its observation and info."""
        if seed is not None:
            self.rngs[i] = np.random.default_rng(seed)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTION_KEYS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: "
                             f"{list(RESET_OPTION_KEYS)}")
        rng = self.rngs[i]
        prm = self._sample_params(rng)
        if options.get("params") is not None:
            prm = options["params"]
            if isinstance(prm, dict):
                try:
                    prm = self.params.replace(**prm)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"reset option 'params': {err}") from None
            if not isinstance(prm, VibroParams):
                raise ValueError(f"reset option 'params' must be VibroParams or a dict, got {prm!r}")
        targets = self._sample_targets(rng) if options.get("target_schedule") is None else \
            self._schedule_from_option(options["target_schedule"])
        self._set_params(i, prm)
        nu = prm.rotor_speed(+1)
        if options.get("state") is not None:
            st = np.asarray(options["state"], dtype=np.float64)
            if st.shape == (6,):
                if not np.isfinite(st).all():
                    raise ValueError(f"reset option 'state' must be finite, got {st.tolist()}")
                st = make_state(prm, *st, rotor_speeds=(nu, nu))
            else:
                try:
                    st = check_state(st, "reset option 'state'")
                except ValueError as err:
                    raise ValueError(f"{err} (or give 6 values x1, x2, v1, v2, phi1, phi2)"
                                     ) from None
        else:
            st = make_state(prm, rotor_speeds=(nu, nu))
        self.states[i] = st
        self.targets[i] = targets
        phase = float(kernel.phase_shift_of(st))
        self.mem[i] = (phase, 1.0, 0.0, 0.0, 0.0)
        amp = amplitude_of(st, nu)
        kernel.write_obs(self.obs[i], 0.0, targets[0] / self.scales.velocity,
                         amp / self.scales.amplitude, phase, 1.0, 0.0, 0.0)
        self.aux[i] = 0.0
        self.aux[i, 2] = amp
        self.aux[i, 6] = phase
        self.aux[i, 7] = 1.0
        self.aux[i, 8] = 0.5 * (st[0] + st[1])
        self.aux[i, 10] = phase
        return self.obs[i].copy(), self.info(i)

    @property
    def steps(self) -> np.ndarray:
        """Steps since reset, per copy."""
        return self.mem[:, kernel.MEM_STEPS].astype(np.int64)

    def _noise(self, i: int) -> tuple[float, float]:
        nz = self.config["observation_noise"]
        if nz["velocity"] == 0.0 and nz["amplitude"] == 0.0:
            return 0.0, 0.0
        rng = self.rngs[i]
        nv = float(rng.normal(0.0, nz["velocity"])) if nz["velocity"] > 0 else 0.0
        na = float(rng.normal(0.0, nz["amplitude"])) if nz["amplitude"] > 0 else 0.0
        return nv, na

    def step_one(self, i: int, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Step copy ``i`` (fast path for the single env); returns obs, reward, truncated."""
        k = int(self.mem[i, kernel.MEM_STEPS])
        last = self.max_steps - 1
        k = min(k, last)
        nv, na = self._noise(i)
        obs = np.empty(kernel.OBS_SIZE, dtype=np.float32)
        aux = self.aux[i]
        if not kernel.env_step(self.states[i], action[0], action[1], self.p[i],
                               self.targets[i, k], self.targets[i, min(k + 1, last)],
                               self.mem[i], nv, na, obs, aux):
            raise self._failure(i)
        self.obs[i] = obs
        return obs, float(aux[9]), bool(k + 1 >= self.max_steps)

    def step_all(self, actions: np.ndarray, active: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step all copies (or those with ``active[i]``) in one parallel compiled call.

        Returns obs, rewards, truncated; inactive copies keep their observation, reward 0.
        """
        active = np.ones(self.n, dtype=np.bool_) if active is None else active
        last = self.max_steps - 1
        k = np.minimum(self.mem[:, kernel.MEM_STEPS].astype(np.int64), last)
        rows = np.arange(self.n)
        nz = self.config["observation_noise"]
        if nz["velocity"] == 0.0 and nz["amplitude"] == 0.0:
            noise = np.zeros((self.n, 2))
        else:
            noise = np.array([self._noise(i) if active[i] else (0.0, 0.0) for i in range(self.n)])
        obs = self.obs.copy()
        ok = np.zeros(self.n, dtype=np.bool_)
        kernel.env_step_many(self.states, actions, self.p, self.targets[rows, k],
                             self.targets[rows, np.minimum(k + 1, last)], self.mem, noise, obs,
                             self.aux, ok, active)
        if not ok.all():
            raise self._failure(int(np.flatnonzero(~ok)[0]))
        self.obs[:] = obs
        rewards = np.where(active, self.aux[:, 9], 0.0)
        return obs, rewards, active & (k + 1 >= self.max_steps)

    def _failure(self, i: int) -> Exception:
        from vibrobot_env.dynamics import SwitchAccumulationError

        return SwitchAccumulationError(
            f"plant integration failed in env copy {i} (status {int(self.aux[i, 0])}) at "
            f"t = {self.mem[i, kernel.MEM_TIME]:.6g}: switches accumulated; params {self.episode_params[i]}"
        )

    def info(self, i: int) -> dict[str, Any]:
        """Physical quantities of copy ``i`` after its last step (dimensionless units)."""
        aux = self.aux[i]
        k = int(self.mem[i, kernel.MEM_STEPS])
        return {"time": float(self.mem[i, kernel.MEM_TIME]), "X": float(aux[8]),
                "mean_velocity": float(aux[1]),
                "target": float(self.targets[i, min(max(k - 1, 0), self.max_steps - 1)]),
                "phase_shift": float(aux[6]), "detuning_sign": int(aux[7]),
                "stuck_fraction": float(aux[3]), "amplitude": float(aux[2]),
                "n_switches": int(aux[4])}

    def infos(self) -> dict[str, np.ndarray]:
        """:meth:`info` of all copies as arrays."""
        aux = self.aux
        k = np.clip(self.mem[:, kernel.MEM_STEPS].astype(np.int64) - 1, 0, self.max_steps - 1)
        return {"time": self.mem[:, kernel.MEM_TIME].copy(), "X": aux[:, 8].copy(),
                "mean_velocity": aux[:, 1].copy(),
                "target": self.targets[np.arange(self.n), k],
                "phase_shift": aux[:, 6].copy(), "detuning_sign": aux[:, 7].astype(np.int64),
                "stuck_fraction": aux[:, 3].copy(), "amplitude": aux[:, 2].copy(),
                "n_switches": aux[:, 4].astype(np.int64)}

    def phase_shift(self, i: int) -> float:
        st = self.states[i]
        return float((st[PHI2] - st[PHI1]) % (2 * math.pi))
