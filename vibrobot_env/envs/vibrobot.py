"""The VibroBot Gymnasium environment, single copy: ``VibroBot-v1`` (and the first build's v0)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from vibrobot_env.envs import data_contract
from vibrobot_env.envs.data_contract import action_to_controls, controls_to_action
from vibrobot_env.envs.engine import EngineObservation, VibroBotEngine
from vibrobot_env.envs.refused_calls import restore_callers
from vibrobot_env.envs.render import HumanWindow, Renderer

__all__ = ["VibroBotEnv", "action_to_controls", "controls_to_action"]


class VibroBotEnv(EngineObservation, gym.Env):
    r"""Track a target average velocity with the two-body vibration-driven robot.

    ## Description

    Two equal bodies joined by a linear spring slide on a rough plane with Coulomb friction.
    Each carries an unbalance rotor; the rotors turn at ``nu = sqrt(2) + s eps Delta``, close
    to the spring's natural frequency sqrt(2) (eq. 11 of the paper).  The average velocity of
    the robot's centre ``X = (x1 + x2)/2`` is set by the phase shift ``phi0`` between the
    rotors (speed) and the sign ``s`` of the detuning (direction).  The plant is the *exact*
    nonsmooth ODE (6)-(8) with stick phases, integrated by :mod:`vibrobot_env.dynamics`.

    The plant has a physical envelope (v1, ``config["envelope"]``, docs/physical_envelope.md):
    the model has no contact between the bodies, so they collide when the spring deflection
    ``x2 - x1`` reaches ``-rest_length`` (default 25 l = 0.75 m, the spring's rest length), and
    the spring leaves its linear range when it reaches ``+max_stretch`` (default 25 l).  The
    crossing is an event of the exact core, located like a stick/slip switch.

    A step is one control interval of ``periods_per_step`` whole excitation periods
    ``2 pi / nu`` (default 5, i.e. ``T ~ 21.4`` time units).  From rest the robot needs about 300
    time units (~70 periods) to come within 2 % of its steady speed, and the averaged model's
    slow variables evolve on the time scale ``1/eps ~ 20``; an interval of ~21 time units is
    short enough to act about fifteen times per settling time and long enough that the
    interval's mean velocity is a clean, ripple-free measurement (the per-period mean
    velocity ripples by < 1e-3 of its value in steady motion).

    A change of phase shift is carried out by rotor 2 running faster or slower than rotor 1
    by at most ``phase_slew`` (default 0.1, i.e. 7 % of the rotor speed; 2.5 rad/s at the
    prototype's time scale of 25 1/s, so a change of pi takes ~31 time units = 1.3 s).  Speeding
    up is also limited to 98 % of the headroom left by the no-lift-off condition (9); the
    faster of the four routes (up or down, to ``phi0`` or to the equivalent ``2 pi - phi0``) is
    taken.  A change of the detuning sign changes both rotor speeds at the interval boundary.
    Rotor angles are continuous across steps.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``

    | Num | Action         | Meaning                                                      |
    |-----|----------------|--------------------------------------------------------------|
    | 0   | phase command  | ``phi0 = (a0 + 1) pi / 2`` in [0, pi]; clipped to [-1, 1]     |
    | 1   | direction      | ``a1 >= 0``: detuning ``+Delta``; ``a1 < 0``: ``-Delta``         |

    NaN or inf, complex values or text raise ``ValueError``; so does a wrong shape.  Helpers:
    :func:`action_to_controls` and :func:`controls_to_action`.

    ## Observation Space

    ``Box(low, high, (8,), float32)`` (``(9,)`` with the error integral, below); ``v_top`` is
    the plant's top steady speed (from the exact steady-state map), ``a_scale = beta /
    (sqrt(2) Delta)``.  Everything is measurable on the robot (odometry, a spring-deflection
    sensor, the rotor encoders).

    | Num | Name                     | Meaning                                  | Scale      | Bounds    |
    |-----|--------------------------|------------------------------------------|------------|-----------|
    | 0   | `mean_velocity`          | mean velocity of X over the last interval | / v_top    | [-10, 10] |
    | 1   | `target_velocity`        | target for the coming interval           | / v_top    | [-10, 10] |
    | 2   | `tracking_error`         | `target_velocity - mean_velocity`        | / v_top    | [-20, 20] |
    | 3   | `spring_amplitude`       | spring-deflection amplitude at the end   | / a_scale  | [0, 10]   |
    | 4   | `phase_shift`            | current phi0, folded to [0, pi]          | 2phi0/pi-1 | [-1, 1]   |
    | 5   | `detuning_sign`          | current detuning sign                    | +-1        | [-1, 1]   |
    | 6   | `previous_mean_velocity` | mean velocity of the interval before     | / v_top    | [-10, 10] |
    | 7   | `stuck_fraction`         | fraction of the last interval stuck      | both bodies | [0, 1]   |

    The names, bounds and the layout version (:data:`~vibrobot_env.envs.data_contract.OBS_LAYOUT`,
    ``OBS_LAYOUT_VERSION``; index constants ``OBS_MEAN_VELOCITY`` ...) are in
    :mod:`vibrobot_env.envs.data_contract`.

    ``previous_mean_velocity`` gives a memoryless policy the velocity trend (the plant's slow
    dynamics in ``(V, a)`` are second order); ``stuck_fraction`` flags stick-dominated motion.
    Optional Gaussian noise (``observation_noise``) is added to the measured ``mean_velocity``
    (and so to ``tracking_error``) and ``spring_amplitude``.

    **Error integral** (config ``observation: {error_integral: {enabled: true, gain: 0.1,
    limit: 1.0}}``; off by default): the observation gets a 9th component, so that a policy
    can act like an integrating controller and remove steady-state error:

    | Num | Name             | Meaning                                               | Bounds           |
    |-----|------------------|-------------------------------------------------------|------------------|
    | 8   | `error_integral` | ``I_k = clip(I_{k-1} + gain e_k, -limit, limit)``      | [-limit, limit]  |

    ``e_k`` is component 2, ``tracking_error``, of the same observation (as observed: noisy,
    normalised, float32), and ``I = 0`` at reset (the reset observation's error is not
    integrated), so it is a function of the observation history a robot can compute.  The
    clip is the anti-windup: the component stays in ``[-limit, limit]``, its space bounds.
    The defaults make it O(0.1 - 1): a steady error of 0.03 v_top adds 0.3 in 100 steps, and
    under the feedback controller the plain sum of ``e_k`` over a 200-step episode of the
    default targets (reversals included) stays below 10 (median of its running value 2), so
    ``gain = 0.1`` rarely reaches ``limit = 1``.  The option changes nothing else: components
    0-7, rewards, ``info`` and the plant are those of the same seed without it.  The layout
    is version 2 (version 1: the 8 components above); ``env.unwrapped.obs_components`` and
    ``obs_layout_version`` say which an env uses, and
    :func:`~vibrobot_env.envs.data_contract.observation_layout` which a config gives.

    ## Rewards

    v1: ``r = (|v_target| - |v - v_target|) / v_top - w (|dphi0| / pi + |ds| / 2)``, the
    improvement over standing still (which would score ``-|v_target| / v_top``), with ``v``
    the interval's mean velocity, ``v_target`` the target of that same interval (the
    ``target_velocity`` the previous observation showed) and ``w =
    reward.control_change_weight`` (default 0); ``dphi0`` and ``ds`` are the changes of the
    commanded phase shift and detuning sign.  Standing still for the rest of an episode
    returns 0.  On a step that ends at the envelope the improvement is forfeited and
    ``reward.terminal_penalty`` (default 1) is lost: ``r = -|v - v_target| / v_top - penalty -
    w (...)``, so ending the episode always returns less than standing still would, whatever
    the horizon.  v0: ``r = -|v - v_target| / v_top - w (...)``.  The reward is a Python
    ``float``.

    ## Starting State

    Rest at the origin (``x1 = x2 = v1 = v2 = 0``), ``phi1 = phi2 = 0`` (phase shift 0),
    detuning sign +1; contact modes by the Coulomb law.  ``reset(options={"state": ...})``
    accepts 6 values ``(x1, x2, v1, v2, phi1, phi2)`` or a full 8-value state.

    A refused ``reset`` or ``step`` (``ValueError``) leaves the running episode exactly as it
    was, random generators included; through ``gym.make`` also Gymnasium's wrappers that passed the
    call down (:mod:`~vibrobot_env.envs.refused_calls`: ``TimeLimit``'s step count, so the
    episode still ends at its ``max_episode_steps``, ``OrderEnforcing`` and the checker).  A
    ``step`` after a refused *first* reset raises Gymnasium's ``ResetNeeded``: the env was
    never reset.  Copies of the env (``pickle.loads(pickle.dumps(env))``,
    ``copy.deepcopy(env)``, also through ``gym.make``'s wrappers) are exact: a copy continues
    the episode bit for bit, independently of the original.

    ## Episode End

    Termination (v1): the step at which the bodies collide or the spring leaves its linear
    range ends at the contact instant (the interval's measurements cover the time up to it;
    ``info["termination"]`` is ``"collision"`` or ``"over_stretch"``, ``info["time"]`` the
    contact time, ``info["deflection"]`` the deflection there).  A step after the end without
    ``reset`` warns once; after a termination it returns the last observation with reward 0
    and does not integrate the plant past the contact.

    Truncation: VibroBot-v1's episode length is the registered ``spec.max_episode_steps`` =
    200 intervals (about 4300 time units), applied by ``gym.make``'s ``TimeLimit``;
    ``gym.make(ID, max_episode_steps=N)`` gives N-step episodes (random targets are drawn hold
    by hold for as long as the episode lasts) and time-aware wrappers see N.  The single env
    has no horizon of its own and refuses a config ``max_episode_steps`` that would disagree.
    The vector env and the SB3 adapter truncate after their ``max_episode_steps``.  v0
    truncates itself after config ``max_episode_steps``.  All front ends decide the episode end
    by ``VibroBotEngine.episode_end``.

    ## Options for learners

    Off by default (the observation, action and every trajectory are then as above); each is
    computed in the compiled step and bit-identical on all three front ends.  The full
    specification is :mod:`vibrobot_env.envs.options`; the names are in
    :mod:`~vibrobot_env.envs.data_contract`.

    * ``observation.history: {enabled: true, length: k}`` (k in [1, 64], default 4): the
      observation is the current one followed by ``k`` groups, newest first, each an earlier
      observation and the action taken after it (``<component>_lag<j>``); before the first
      step the reset observation and the reset command.  Layout version 3.
    * ``observation.target_age: {enabled: true, limit: L}`` (L in [1, 10000], default 32): one
      more component, ``target_age``, after the history: the intervals the shown target has
      stayed the same (0 at reset and at every change of the target), capped at ``L``.
      Deployable.  Layout version 3.
    * ``observation.privileged: {enabled: true}``: the observation is
      ``Dict({"observation": Box, "privileged": Box((14,))})``; ``privileged``
      (:data:`~vibrobot_env.envs.data_contract.PRIVILEGED_COMPONENTS`) is **not deployable**:
      the episode's true ``eps, alpha, beta, delta``, the full mechanical state (deflection
      ``x2 - x1`` and its rate, both body velocities, rotor 1's angle mod 2 pi, the phase
      difference ``phi2 - phi1`` mod 2 pi, both contact modes) and the nominal exact map's
      feedforward ``(2 phi0 / pi - 1, sign)`` for the coming target, in paper units.  It is for
      asymmetric critics, privileged teachers and labels, never for a policy to deploy.
    * ``action.mode: velocity`` (default ``controls``): the action is ``Box(-1, 1, (1,),
      float32)``, a velocity command ``c``; the env asks the nominal plant's exact steady-state
      map for the controls whose steady velocity is ``clip(c, -1, 1) v_top`` (saturating at
      ``v_min`` and ``v_max`` of the map) and applies them as if they had been commanded.
      NaN, inf, complex values, text or a shape other than ``(1,)`` raise ``ValueError``.

    ## Arguments

    ``gym.make("vibrobot_env/VibroBot-v1", config=..., render_mode=None)``; ``config`` is a
    mapping of overrides of :func:`vibrobot_env.config.default_config`, a YAML path or a
    packaged config name (validated; unknown keys raise).  ``reset(seed=..., options={"state":
    ..., "target_schedule": ..., "params": ...})``: ``target_schedule`` is a number, per-step
    targets, or ``[(start_step, value), ...]`` (targets beyond what ``target_velocity`` can show
    are refused); ``params`` a :class:`~vibrobot_env.VibroParams` or a dict of its fields for
    this episode (refused, like at construction, if a rotor speed would break eq. (9) or
    resonate).

    ``info`` holds ``time, X, mean_velocity, target, phase_shift, detuning_sign,
    stuck_fraction, amplitude, n_switches, deflection, terminal_event`` in the paper's
    dimensionless units (:data:`~vibrobot_env.envs.data_contract.INFO_FIELDS`); ``target`` is the
    target the last interval was scored against.

    ## Vectorized environment

    ``gym.make_vec("vibrobot_env/VibroBot-v1", num_envs=N, vectorization_mode="vector_entry_point")``
    returns :class:`~vibrobot_env.envs.vector.VibroBotVectorEnv`, which steps all copies in
    one compiled call (on the engine's own threads for large batches; NEXT_STEP autoreset).
    Copy ``i`` seeded with ``seed`` uses ``seed + i`` and reproduces the single env with that
    seed exactly.

    ## Version History

    * (no new version) issue 22's options, off by default: observation history, privileged
      information, velocity action; the default env is unchanged bit for bit.

    * v1: the physical envelope: collisions and over-stretch end the episode, with a terminal
      penalty; the reward is the improvement over standing still; the episode length is the
      spec's (``gym.make(..., max_episode_steps=N)``), with target holds of ``min_hold`` to
      ``max_hold`` steps drawn for as long as the episode lasts; ``reset`` validates plants and
      targets.  In v0 a policy could flip the detuning sign every step, drive the spring at
      resonance and reach 21.6 v_top with a 7.7 m deflection: the model was no longer the robot.
    * v0: initial version (kept; it reproduces the first build's trajectories bit for bit).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 10}

    def __init__(
        self, config: dict[str, Any] | str | None = None, render_mode: str | None = None, version: int = 1
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        if render_mode == "human":
            HumanWindow.require()  # refused at make time, not at reset, if pygame is missing
        if version >= 1:
            _refuse_own_horizon(config, version)
        # v1: the episode length is gym.make's TimeLimit (spec.max_episode_steps), so the env
        # itself never truncates; v0 truncates after config max_episode_steps
        self.engine = VibroBotEngine(1, config, version=version, open_horizon=version >= 1)
        self.version = self.engine.version
        self._warned_after_end = False
        self._episode_over = False
        # what gym.make's wrappers counted: steps since the last reset (None: never reset)
        self._steps_since_reset: int | None = None
        self._stepped = False
        self.config = self.engine.config
        self.params = self.engine.params
        self.render_mode = render_mode
        self.action_space = self.engine.options.action_space()
        self.observation_space = self.engine.observation_space()
        # the privileged option's Dict observation (vibrobot_env.envs.options), else the row
        self._present = self.engine.present if self.engine.options.privileged else None
        self._renderer: Renderer | None = None
        self._window: HumanWindow | None = None
        if render_mode is not None:
            self._renderer = Renderer(
                self.config["render"],
                self.engine.scales.velocity,
                self.config.get("envelope", {}).get("rest_length"),
            )
        if render_mode == "human":
            self._window = HumanWindow(
                self.config["render"]["width"], self.config["render"]["height"], self.metadata["render_fps"]
            )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        # a refused reset leaves everything as it was, gymnasium's np_random included
        np_random, np_random_seed = self._np_random, self._np_random_seed
        try:
            super().reset(seed=seed)
            obs, info = self.engine.reset_one(0, seed=seed, options=options)
        except BaseException:
            self._np_random, self._np_random_seed = np_random, np_random_seed
            self._restore_callers(reset=True)
            raise
        self._steps_since_reset = 0
        self._episode_over = False
        self._warned_after_end = False
        if self._renderer is not None:
            self._renderer.clear()
            if self._window is not None:
                self.render()
        return (obs if self._present is None else self._present(obs)), info

    def _restore_callers(self, reset: bool) -> None:
        """A refused call: put back what gym.make's wrappers changed (refused_calls)."""
        restore_callers(
            self,
            steps=self._steps_since_reset,
            was_reset=self._steps_since_reset is not None,
            was_stepped=self._stepped,
            reset=reset,
        )

    def step(self, action: Any):
        try:
            result = self._step(action)
        except BaseException:
            self._restore_callers(reset=False)
            raise
        if self._steps_since_reset is not None:
            self._steps_since_reset += 1
        self._stepped = True
        return result

    def _step(self, action: Any):
        if self._episode_over:
            return self._step_after_end(action)
        obs, reward, terminated, truncated, info = self.engine.step_one(0, action)
        if terminated or truncated:
            self._episode_over = True
            if terminated:
                info["termination"] = data_contract.TERMINAL_EVENTS[info["terminal_event"]]
        if self._renderer is not None:
            self._renderer.record(info)
            if self._window is not None:
                self.render()
        if self._present is not None:
            obs = self._present(obs)
        return obs, reward, terminated, truncated, info

    def _step_after_end(self, action: Any):
        """A step after the episode ended, without reset: warned once (as Gymnasium's classic
        control envs do).  v1 after termination: the plant is not integrated past the envelope
        (the model is not the robot there); the last observation comes back, reward 0.  v0
        after its own truncation: the plant goes on as before."""
        # a refused action changes nothing, not even the warning
        action = data_contract.check_action(action, size=self.engine.action_size)
        if not self._warned_after_end:
            gym.logger.warn(
                "You are calling 'step()' even though this environment has already returned "
                "terminated = True or truncated = True. You should always call 'reset()' once "
                "you receive 'terminated = True' or 'truncated = True' -- any further steps are "
                "undefined behavior."
            )
            self._warned_after_end = True
        terminated, _ = self.engine.episode_end(0)
        if terminated:
            info = self.engine.info(0)
            info["termination"] = data_contract.TERMINAL_EVENTS[info["terminal_event"]]
            return self.engine.present(self.engine.obs[0]), 0.0, True, False, info
        obs, reward, terminated, truncated, info = self.engine.step_one(0, action)
        return (obs if self._present is None else self._present(obs)), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        assert self._renderer is not None
        frame = self._renderer.draw(
            self.engine.states[0], self.engine.info(0) if self.engine.steps[0] else None
        )
        if self._window is not None:
            self._window.show(frame)
            return None
        return frame

    def close(self):
        if self._window is not None:
            self._window.close()
        self._renderer = None
        self.engine.close()


def _refuse_own_horizon(config: Any, version: int) -> None:
    """VibroBot-v1's single env has no horizon of its own: refuse a config
    ``max_episode_steps`` that would disagree with gym.make's TimeLimit."""
    from vibrobot_env.config import as_overrides
    from vibrobot_env.registration import MAX_EPISODE_STEPS

    asked = as_overrides(config, version).get("max_episode_steps", MAX_EPISODE_STEPS)
    if asked != MAX_EPISODE_STEPS:
        raise ValueError(
            f"config key 'max_episode_steps' = {asked!r}: the episode length of "
            f"VibroBot-v{version}'s single env is the TimeLimit of gym.make (registered "
            f"{MAX_EPISODE_STEPS}); pass gym.make(..., max_episode_steps={asked!r}) instead "
            "(the config key sets the horizon of the vector env, the SB3 adapter and the engine)"
        )
