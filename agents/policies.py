"""Policies for VibroBot-v0 with Stable-Baselines3's ``predict`` interface.

Every policy here (and :class:`agents.ppo.PPOPolicy`) implements::

    action, state = policy.predict(observation, state=None, episode_start=None,
                                   deterministic=True)

* ``observation``: one observation of shape (8,) or a batch of shape (N, 8), laid out as in
  :class:`vibrobot_env.envs.vibrobot.VibroBotEnv` (:data:`OBS_LAYOUT`).
* ``action``: float32, shape (2,) for a single observation, (N, 2) for a batch, in the env's
  action convention (``phi0 = (a0 + 1) pi / 2``, ``a1 >= 0`` -> detuning sign +1).
* ``state``: ``None`` for stateless policies.  A stateful policy (:class:`FeedbackController`)
  returns its internal state, an array of shape (N, S) for a batch or (S,) for a single
  observation, and expects it back on the next call, SB3 recurrent-policy style.  Rows where
  ``episode_start`` is True (a bool or an array of N bools) are re-initialised, and so is
  everything when ``state`` is None.
* ``deterministic``: only :class:`RandomPolicy` (ignores it: it is always random) and PPO look
  at it.

The model-based controllers read the target from the observation, ``v_target = obs[1] *
v_top``, so they need the env's velocity normaliser ``v_top`` (``env.engine.scales.velocity``;
note that it belongs to the env's *nominal* parameters even when the plant is
domain-randomized).  Pass it as ``v_top=`` or build the controller with ``from_env(env)``; by
default it is computed from the exact steady-state map of ``params`` the way the env does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vibrobot_env.averaged import controls_for_velocity
from vibrobot_env.envs.vibrobot import controls_to_action
from vibrobot_env.params import VibroParams

__all__ = [
    "OBS_LAYOUT",
    "OBS_LAYOUT_VERSION",
    "AveragedModelController",
    "BasePolicy",
    "ConstantPolicy",
    "ExactMapController",
    "FeedbackController",
    "FeedbackGains",
    "RandomPolicy",
    "env_core",
]

#: Names of the observation components the policies rely on (see the env docstring).
OBS_LAYOUT = ("v_last/v_top", "target/v_top", "error/v_top", "amplitude/a_scale",
              "2*phi0/pi-1", "detuning_sign", "v_prev/v_top", "stuck_fraction")
#: Bumped whenever the meaning, order or normalisation of :data:`OBS_LAYOUT` changes; stored with
#: trained models so that a model trained on another layout is refused when loaded.
OBS_LAYOUT_VERSION = 1
OBS_SIZE = len(OBS_LAYOUT)

OBS_V, OBS_TARGET, OBS_ERROR, OBS_AMP, OBS_PHASE, OBS_SIGN, OBS_V_PREV, OBS_STUCK = range(OBS_SIZE)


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
    from vibrobot_env.envs import plant_scales

    return float(plant_scales(params).velocity)


def _as_batch(observation: ArrayLike) -> tuple[NDArray[np.float64], bool]:
    obs = np.asarray(observation, dtype=np.float64)
    single = obs.ndim == 1
    if single:
        obs = obs[None, :]
    if obs.ndim != 2 or obs.shape[1] != OBS_SIZE:
        raise ValueError(f"observation must have shape ({OBS_SIZE},) or (N, {OBS_SIZE}), got "
                         f"{np.shape(observation)}")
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

    Subclasses implement :meth:`_act` on a batch (N, 8) of float64 observations and return
    actions (N, 2); stateful ones set :attr:`state_size` > 0 and implement
    :meth:`initial_state` too.
    """

    #: Short name used in benchmark tables.
    name = "policy"
    #: Number of state variables per env copy (0: stateless, ``state`` is always None).
    state_size = 0

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict; see the module docstring."""
        obs, single = _as_batch(observation)
        n = obs.shape[0]
        if self.state_size == 0:
            actions = self._act(obs, None, deterministic)[0]
            new_state = None
        else:
            starts = _episode_starts(episode_start, n)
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

    def initial_state(self, n: int) -> NDArray[np.float64]:
        """State of ``n`` fresh episodes, shape (n, state_size)."""
        return np.zeros((n, self.state_size))

    def _act(self, obs: NDArray[np.float64], state: NDArray[np.float64] | None,
             deterministic: bool) -> tuple[np.ndarray, Any]:
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


# ============================================================================ baselines
class RandomPolicy(BasePolicy):
    """Uniformly random actions in [-1, 1]^2, from its own seeded generator (reproducible)."""

    name = "random"

    def __init__(self, seed: int | None = 0):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def _act(self, obs, state, deterministic):
        return self.rng.uniform(-1.0, 1.0, (obs.shape[0], 2)), None

    def __repr__(self) -> str:
        return f"RandomPolicy(seed={self.seed!r})"


class ConstantPolicy(BasePolicy):
    """Always the same action; by default full speed forwards (phi0 = pi, detuning +1).

    Give either ``action`` (the env's 2-vector) or ``phi0`` [rad] and ``detuning_sign``.
    """

    name = "constant"

    def __init__(self, action: ArrayLike | None = None, *, phi0: float | None = None,
                 detuning_sign: int = 1):
        if action is not None and phi0 is not None:
            raise ValueError("give either action or phi0/detuning_sign, not both")
        if action is None:
            action = controls_to_action(math.pi if phi0 is None else phi0, detuning_sign)
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (2,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 2 finite numbers, got {action!r}")
        self.action = a

    def _act(self, obs, state, deterministic):
        return np.tile(self.action, (obs.shape[0], 1)), None

    def __repr__(self) -> str:
        return f"ConstantPolicy(action={self.action.tolist()!r})"


# ============================================================================ model based
class _InverseModelPolicy(BasePolicy):
    """Shared set-up of the open-loop controllers: parameters, v_top and an inverse model."""

    def __init__(self, params: VibroParams | None = None, v_top: float | None = None):
        self.params = VibroParams.prototype() if params is None else params
        self.v_top = default_v_top(self.params) if v_top is None else float(v_top)
        if not (math.isfinite(self.v_top) and self.v_top > 0.0):
            raise ValueError(f"v_top must be finite and > 0, got {v_top!r}")

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any):
        """Build for ``env``: its nominal parameters and its velocity normaliser."""
        core = env_core(env)
        return cls(core.params, v_top=core.scales.velocity, **kwargs)

    def targets(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """Target velocities of a batch of observations, ``obs[:, 1] * v_top``."""
        return obs[:, OBS_TARGET] * self.v_top

    def inverse(self, v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """(phi0, detuning_sign) whose model steady velocity is ``v``."""
        raise NotImplementedError

    def _act(self, obs, state, deterministic):
        phi0, sign = self.inverse(self.targets(obs))
        return controls_to_action(phi0, sign), None

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, v_top={self.v_top:.6g})"


class AveragedModelController(_InverseModelPolicy):
    """Open-loop reference: the averaged theory's inverse, :func:`controls_for_velocity`.

    For every observation the target ``obs[1] * v_top`` is mapped to the (phi0, detuning sign)
    whose steady velocity the averaged model (eqs. 28-29) predicts to be the target.  It has no
    feedback, so it keeps the averaged model's error (up to ~25 % of the speed at the
    prototype, where the exact motion is faster forwards and slower backwards than predicted).
    """

    name = "averaged"

    def inverse(self, v):
        c = controls_for_velocity(self.params, v)
        return np.asarray(c.phi0, dtype=np.float64), np.asarray(c.detuning_sign)


class ExactMapController(_InverseModelPolicy):
    """Open loop with the exact steady-state map, :meth:`VelocityMap.controls_for`.

    Its steady velocity on the nominal plant is the target (up to the map's interpolation
    error) wherever the target is reachable; it does nothing about transients or about a
    plant whose parameters differ from ``params``.  ``velocity_map`` defaults to
    :func:`vibrobot_env.exact_map.exact_velocity_map` of ``params``.
    """

    name = "exact_map"

    def __init__(self, params: VibroParams | None = None, v_top: float | None = None,
                 velocity_map: Any = None):
        super().__init__(params, v_top)
        if velocity_map is None:
            from vibrobot_env.exact_map import exact_velocity_map

            velocity_map = exact_velocity_map(self.params)
        self.velocity_map = velocity_map

    def inverse(self, v):
        c = self.velocity_map.controls_for(v)
        return np.asarray(c.phi0, dtype=np.float64), np.asarray(c.detuning_sign)


# ============================================================================ feedback
class TabulatedInverse:
    """Fast vectorized inverse of a steady-state model: ``controls(v)`` tabulated once on
    ``n`` velocities in ``[v_lo, v_hi]`` and interpolated linearly within a table cell unless
    the cell straddles a change of detuning sign or a jump of phi0 (a change of branch), where
    the nearer node is taken.  Targets outside the table are clamped to its ends.

    With the default 8193 nodes the phase error is < 1e-4 rad, far below what matters for
    the plant; a feedback controller evaluates its inverse every step on every env copy, and
    the exact inverse (bisection on the PCHIP map) would dominate its cost.
    """

    def __init__(self, controls: Any, v_lo: float, v_hi: float, n: int = 8193,
                 jump: float = 0.05):
        self.v = np.linspace(float(v_lo), float(v_hi), int(n))
        c = controls(self.v)
        self.phi = np.asarray(c.phi0, dtype=np.float64)
        self.sign = np.asarray(c.detuning_sign, dtype=np.int64)
        self.smooth = (np.abs(np.diff(self.phi)) <= jump) & (np.diff(self.sign) == 0)

    def __call__(self, v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        q = np.clip(np.asarray(v, dtype=np.float64), self.v[0], self.v[-1])
        j = np.clip(np.searchsorted(self.v, q, side="right") - 1, 0, self.v.size - 2)
        w = (q - self.v[j]) / (self.v[j + 1] - self.v[j])
        near = np.where(w < 0.5, j, j + 1)
        lin = self.phi[j] + w * (self.phi[j + 1] - self.phi[j])
        ok = self.smooth[j]
        phi = np.where(ok, lin, self.phi[near])
        sign = np.where(ok, self.sign[j], self.sign[near])
        return phi, sign


@dataclass(frozen=True)
class FeedbackGains:
    """Tuning of :class:`FeedbackController`.  Velocities are in units of ``v_top``.

    Each field may also be an array of N values (one per env copy of a batch); that is how
    :mod:`agents.tuning` evaluates a whole grid of gains in one batched simulation.

    Attributes
    ----------
    ki: integral gain: the correction grows by ``ki * error`` per settled control step.
    kp: proportional gain on the velocity error (added to the commanded velocity).
    kd: damping gain on the measured acceleration ``v - v_prev`` (subtracted).
    settle_band: the integrator only runs when ``|v - v_prev| <= settle_band`` (the velocity
        has settled, so the error is a steady-state error and not a transient).
    int_band: ... and when ``|error| <= int_band`` (conditional integration).
    i_max: the integral correction is clipped to ``[-i_max, i_max]``.
    keep: fraction of the integral correction kept when the target changes (it is rescaled by
        ``target_new / target_old`` when the direction is kept, and dropped on a reversal).
    brake_on: start braking when the robot is faster than the target in its direction of
        motion by more than ``brake_on`` (``inf``: never brake).
    brake_off: stop braking when the predicted velocity ``v + lead (v - v_prev)`` is within
        ``brake_off`` of the target.
    lead: prediction horizon of the brake release, in control steps.
    brake_phase: phase shift [rad] applied while braking when the target lies in the
        direction of motion (a deceleration) ...
    brake_sign: ... with the detuning sign ``brake_sign * direction of motion`` (-1: against
        the motion, +1: along it).
    rev_phase, rev_sign: the same for a reversal (target against the direction of motion).
    boost_on: accelerate with ``boost_phase`` (and the target's detuning sign) while the
        robot is slower than the target in the target's direction by more than ``boost_on``
        (``inf``: never) ...
    boost_off: ... until the predicted velocity ``v + lead (v - v_prev)`` is within
        ``boost_off`` of the target.
    boost_phase: phase shift [rad] while boosting.
    """

    ki: Any = 0.5
    kp: Any = 0.0
    kd: Any = 0.0
    settle_band: Any = 0.02
    int_band: Any = 0.3
    i_max: Any = 0.4
    keep: Any = 1.0
    brake_on: Any = 0.3
    brake_off: Any = 0.1
    lead: Any = 1.0
    brake_phase: Any = math.pi
    brake_sign: Any = -1.0
    rev_phase: Any = math.pi
    rev_sign: Any = -1.0
    boost_on: Any = math.inf
    boost_off: Any = 0.1
    boost_phase: Any = math.pi

    def as_arrays(self, n: int) -> dict[str, NDArray[np.float64]]:
        """Every gain broadcast to shape (n,)."""
        out = {}
        for f in fields(self):
            arr = np.asarray(getattr(self, f.name), dtype=np.float64)
            if arr.ndim > 1 or (arr.ndim == 1 and arr.size not in (1, n)):
                raise ValueError(f"gain {f.name} must be a scalar or have {n} entries, "
                                 f"got shape {arr.shape}")
            out[f.name] = np.broadcast_to(arr.reshape(-1) if arr.ndim else arr, (n,))
        return out

    def to_dict(self) -> dict[str, Any]:
        def plain(x: Any) -> Any:
            arr = np.asarray(x, dtype=np.float64)
            return float(arr) if arr.ndim == 0 else arr.tolist()

        return {f.name: plain(getattr(self, f.name)) for f in fields(self)}


_INVERSES: dict[tuple[Any, ...], TabulatedInverse] = {}


def _cached_inverse(controls: Any, key: tuple[Any, ...], lo: float, hi: float) -> TabulatedInverse:
    if key not in _INVERSES:
        _INVERSES[key] = TabulatedInverse(controls, lo, hi)
    return _INVERSES[key]


#: Largest factor by which the integral correction is rescaled on a target change.
MAX_RESCALE = 2.0

#: Columns of the :class:`FeedbackController` state.
FB_INTEGRAL, FB_LAST_TARGET, FB_BRAKING, FB_STARTED, FB_BOOST = range(5)


class FeedbackController(_InverseModelPolicy):
    """Feedforward through an inverse steady-state model plus feedback on the measured velocity.

    Per control step, with ``r`` the coming target, ``v`` the measured mean velocity of the
    last interval and ``v_prev`` the one before (all from the observation)::

        e     = r - v
        I    += ki e        only if |v - v_prev| <= settle_band and |e| <= int_band and the
                            command is not saturated in the direction of e (anti-windup),
                            I clipped to +-i_max
        v_cmd = r + I + kp e - kd (v - v_prev)
        (phi0, sign) = inverse_model(v_cmd)

    * The integrator removes the steady-state error of the feedforward model (the averaged
      theory's ~10-25 %, or the exact map's error on a plant whose eps, alpha, beta, delta are
      off-nominal).  Because it integrates only once the velocity has settled, it never winds
      up during the slow transients (~300 time units from rest = ~14 steps); with the tuned
      ``ki = 0.2`` each settled step removes a fifth of the remaining steady error.
    * When the target changes, ``I`` is rescaled by ``r_new / r_old`` (at most
      :data:`MAX_RESCALE`; the model error of an off-nominal plant is roughly proportional to
      the speed) and multiplied by ``keep``; it is dropped on a reversal.
    * **Active brake.**  If the robot moves faster than the target in its direction of
      motion by more than ``brake_on`` (a large deceleration, or a reversal), the detuning sign
      is set against the motion (``brake_sign`` / ``rev_sign`` = -1) with phase
      ``brake_phase`` (deceleration) or ``rev_phase`` (reversal).  Braking ends when the
      velocity predicted ``lead`` steps ahead is within ``brake_off`` of the target, and the
      feedforward takes over.
    * **Boost** (optional, ``boost_on``): symmetrically, full forcing (``boost_phase``) while
      the robot lags far behind a target in the target's direction.

    Gains: :class:`FeedbackGains` (defaults: the result of :mod:`agents.tuning`, see
    ``agents/README.md``).  ``feedforward`` is ``"exact"`` (the exact map, default) or
    ``"averaged"`` (the averaged theory).  State per env copy (:attr:`state_size` = 5):
    ``[I, last target, brake direction (0: not braking), started flag, boosting flag]``.
    """

    name = "feedback"
    state_size = 5

    def __init__(self, params: VibroParams | None = None, v_top: float | None = None,
                 gains: FeedbackGains | None = None, feedforward: str = "exact",
                 velocity_map: Any = None):
        super().__init__(params, v_top)
        self.gains = TUNED_GAINS if gains is None else gains
        if feedforward not in ("exact", "averaged"):
            raise ValueError(f"feedforward must be 'exact' or 'averaged', got {feedforward!r}")
        self.feedforward = feedforward
        if feedforward == "exact":
            if velocity_map is None:
                from vibrobot_env.exact_map import exact_velocity_map

                velocity_map = exact_velocity_map(self.params)
            self.velocity_map = velocity_map
            self.v_lo, self.v_hi = float(velocity_map.v_min), float(velocity_map.v_max)
            controls = velocity_map.controls_for
        else:
            from vibrobot_env.averaged import max_velocity

            self.velocity_map = None
            vmax = float(max_velocity(self.params))
            self.v_lo, self.v_hi = -vmax, vmax

            def controls(v):
                return controls_for_velocity(self.params, v)
        token = (feedforward, id(self.velocity_map), self.params, self.v_lo, self.v_hi)
        self._inverse = _cached_inverse(controls, token, self.v_lo, self.v_hi)

    def inverse(self, v):
        return self._inverse(v)

    def _act(self, obs, state, deterministic):
        n = obs.shape[0]
        g = self.gains.as_arrays(n)
        vt = self.v_top
        r = obs[:, OBS_TARGET]                       # all in units of v_top
        v = obs[:, OBS_V]
        dv = v - obs[:, OBS_V_PREV]
        st = state.copy()
        fresh = st[:, FB_STARTED] == 0.0
        integral = st[:, FB_INTEGRAL]
        last = np.where(fresh, r, st[:, FB_LAST_TARGET])
        brake_dir = st[:, FB_BRAKING]

        # target change: rescale / drop the integral correction
        changed = ~fresh & (np.abs(r - last) > 1e-9)
        same_dir = (r * last) > 0.0
        ratio = np.where(same_dir, r / np.where(last == 0.0, 1.0, last), 0.0)
        ratio = np.clip(ratio, 0.0, MAX_RESCALE)
        integral = np.where(changed, integral * ratio * g["keep"], integral)

        e = r - v
        # the first step of an episode has no measurement yet (obs[0] = 0 at rest)
        measured = ~fresh
        settled = measured & (np.abs(dv) <= g["settle_band"]) & ~changed
        v_ff = r + integral
        lo, hi = self.v_lo / vt, self.v_hi / vt
        push_up = (v_ff >= hi) & (e > 0.0)
        push_down = (v_ff <= lo) & (e < 0.0)
        integrate = (settled & (np.abs(e) <= g["int_band"]) & ~push_up & ~push_down
                     & (brake_dir == 0.0))
        integral = np.where(integrate, integral + g["ki"] * e, integral)
        integral = np.clip(integral, -g["i_max"], g["i_max"])
        v_cmd = r + integral + np.where(measured, g["kp"] * e - g["kd"] * dv, 0.0)

        phi0, sign = self.inverse(v_cmd * vt)
        phi0 = np.asarray(phi0, dtype=np.float64).copy()
        sign = np.asarray(sign, dtype=np.float64).copy()

        # active brake against the direction of motion (remembered while it lasts)
        direction = np.sign(v)
        over = direction * (v - r)                # > 0: faster than wanted along the motion
        start = measured & (brake_dir == 0.0) & (direction != 0.0) & (over > g["brake_on"])
        brake_dir = np.where(start, direction, brake_dir)
        predicted = v + g["lead"] * dv
        release = brake_dir * (predicted - r) < g["brake_off"]
        brake_dir = np.where(release | ~measured, 0.0, brake_dir)
        braking = brake_dir != 0.0
        reversal = brake_dir * r < 0.0
        phi0 = np.where(braking, np.where(reversal, g["rev_phase"], g["brake_phase"]), phi0)
        sign = np.where(braking, np.where(reversal, g["rev_sign"], g["brake_sign"]) * brake_dir,
                        sign)

        # boost: full forcing towards a target far ahead in its own direction
        r_dir = np.sign(r)
        behind = r_dir * (r - v)
        boost = st[:, FB_BOOST] != 0.0
        boost = measured & ~braking & (r_dir != 0.0) & (boost | (behind > g["boost_on"]))
        boost &= r_dir * (r - predicted) > g["boost_off"]
        _, boost_sign = self.inverse(np.where(r_dir > 0, self.v_hi, self.v_lo))
        phi0 = np.where(boost, np.maximum(g["boost_phase"], 0.0), phi0)
        sign = np.where(boost, boost_sign, sign)

        st[:, FB_INTEGRAL] = integral
        st[:, FB_BOOST] = boost.astype(np.float64)
        st[:, FB_LAST_TARGET] = r
        st[:, FB_BRAKING] = brake_dir
        st[:, FB_STARTED] = 1.0
        return controls_to_action(np.clip(phi0, 0.0, math.pi), sign), st

    def __repr__(self) -> str:
        return (f"FeedbackController({self.params!r}, v_top={self.v_top:.6g}, "
                f"feedforward={self.feedforward!r}, gains={self.gains.to_dict()!r})")


#: Default gains of :class:`FeedbackController`: the result of ``python -m agents.tuning``
#: (coordinate search on the training scenarios, see agents/README.md, "Tuning"; the search
#: log is agents/feedback_tuning.json).  The boost did not help and is off.
TUNED_GAINS = FeedbackGains(ki=0.2, kp=0.25, kd=0.0, settle_band=0.02, int_band=0.3, i_max=0.4,
                            keep=1.0, brake_on=0.5, brake_off=0.1, lead=1.0, brake_phase=0.0,
                            brake_sign=-1.0, rev_phase=math.pi, rev_sign=-1.0,
                            boost_on=math.inf, boost_off=0.1, boost_phase=math.pi)
