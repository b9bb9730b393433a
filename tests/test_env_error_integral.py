"""The error-integral observation (config ``observation.error_integral``, layout version 2).

The integral is recomputed here in plain numpy from the observed ``tracking_error`` sequence
and compared bit for bit with what the single env, ``gym.make_vec`` and the SB3 adapter show;
the option must change nothing else (components 0-7, rewards, info, the benchmark).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.controllers import BasePolicy, FeedbackController
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from agents.rl.sb3_vec_env import VibroBotSB3VecEnv
from vibrobot_env.config import ERROR_INTEGRAL_DEFAULTS, error_integral_option, make_config
from vibrobot_env.envs import VibroBotEngine, data_contract
from vibrobot_env.envs.data_contract import (
    ERROR_INTEGRAL_LAYOUT_VERSION,
    OBS_ERROR_INTEGRAL,
    OBS_LAYOUT,
    OBS_LAYOUT_VERSION,
    OBS_TRACKING_ERROR,
    observation_layout,
)

ID = "vibrobot_env/VibroBot-v1"
STEPS = 30
#: Short holds (the target changes every few steps), observation noise, 2 periods per step.
BASE = {
    "periods_per_step": 2,
    "target": {"min_hold": 2, "max_hold": 5},
    "observation_noise": {"velocity": 0.05, "amplitude": 0.02},
}
#: A tight clip with a large gain, so that the anti-windup is reached within the episode.
TIGHT = {"enabled": True, "gain": 0.7, "limit": 0.25}


def _config(option=None):
    cfg = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    if option is not None:
        cfg["observation"] = {"error_integral": option}
    return cfg


def _actions(seed: int = 7, n: int = STEPS) -> np.ndarray:
    """Random phase commands; the direction flips rarely (no resonant sign toggling)."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    a[:, 1] = np.where((np.arange(n) // 10) % 2 == 0, 1.0, -1.0)
    return a


def recompute(errors: np.ndarray, gain: float, limit: float) -> np.ndarray:
    """``I_k = clip(I_{k-1} + gain e_k, -limit, limit)``, ``I_0 = 0``, in float64, shown as
    float32 -- from the observed errors of steps 1..T."""
    integral = 0.0
    out = []
    for e in np.asarray(errors, dtype=np.float32):
        integral = min(max(integral + gain * float(e), -limit), limit)
        out.append(integral)
    return np.array(out, dtype=np.float32)


def _run_single(config, seed=3, actions=None):
    env = gym.make(ID, config=config)
    obs0, _ = env.reset(seed=seed)
    obs, rewards, infos = [obs0], [], []
    for a in _actions() if actions is None else actions:
        o, r, terminated, truncated, info = env.step(a)
        assert not (terminated or truncated)
        obs.append(o)
        rewards.append(r)
        infos.append(info)
    env.close()
    return np.array(obs), np.array(rewards), infos


@pytest.mark.parametrize("option", [{"enabled": True}, TIGHT], ids=["defaults", "tight"])
def test_single_env_integral_is_the_clipped_sum_of_observed_errors(option):
    obs, _, _ = _run_single(_config(option))
    full = {**ERROR_INTEGRAL_DEFAULTS, **option}
    assert obs.shape == (STEPS + 1, 9)
    assert obs[0, OBS_ERROR_INTEGRAL] == 0.0  # reset: I = 0 (the reset error is not integrated)
    expected = recompute(obs[1:, OBS_TRACKING_ERROR], full["gain"], full["limit"])
    np.testing.assert_array_equal(obs[1:, OBS_ERROR_INTEGRAL], expected)
    # the episode is non-trivial: the target changed and the integral moved
    assert len(np.unique(obs[:, data_contract.OBS_TARGET_VELOCITY])) >= 4
    assert np.abs(np.diff(obs[:, OBS_ERROR_INTEGRAL])).max() > 1e-3
    if option is TIGHT:  # the anti-windup clip was reached, and holds
        assert np.isclose(np.abs(obs[:, OBS_ERROR_INTEGRAL]).max(), np.float32(TIGHT["limit"]))
        unclipped = np.cumsum(TIGHT["gain"] * obs[1:, OBS_TRACKING_ERROR].astype(np.float64))
        assert np.abs(unclipped).max() > TIGHT["limit"] + 0.1


def test_the_integral_uses_the_noisy_observed_error():
    """Observation noise enters the integral (the error the policy sees, not the true one)."""
    noisy, _, infos = _run_single(_config(TIGHT))
    v_top = VibroBotEngine(1, _config()).scales.velocity
    true_err = (
        noisy[1:, data_contract.OBS_TARGET_VELOCITY] - np.array([i["mean_velocity"] for i in infos]) / v_top
    )
    assert np.abs(noisy[1:, OBS_TRACKING_ERROR] - true_err).max() > 1e-3
    np.testing.assert_array_equal(
        noisy[1:, OBS_ERROR_INTEGRAL], recompute(noisy[1:, OBS_TRACKING_ERROR], 0.7, 0.25)
    )


def test_front_ends_give_the_same_integral():
    """gym.make, gym.make_vec and the SB3 adapter: copy i seeded s + i is the single env seeded
    s + i, error integral included."""
    cfg = _config(TIGHT)
    acts = _actions()
    singles = [_run_single(cfg, seed=10 + i, actions=acts)[0] for i in range(2)]

    venv = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", config=cfg)
    assert venv.single_observation_space.shape == (9,)
    assert venv.observation_space.shape == (2, 9)
    o, _ = venv.reset(seed=10)
    vec = [o]
    for a in acts:
        o, _, term, trunc, _ = venv.step(np.stack([a, a]))
        assert not (term.any() or trunc.any())
        vec.append(o)
    venv.close()
    vec = np.array(vec)

    sb3 = VibroBotSB3VecEnv(2, cfg)
    assert sb3.observation_space.shape == (9,)
    sb3.seed(10)
    o = sb3.reset()
    adapter = [o]
    for a in acts:
        sb3.step_async(np.stack([a, a]))
        o, _, dones, _ = sb3.step_wait()
        assert not dones.any()
        adapter.append(o)
    sb3.close()
    adapter = np.array(adapter)

    for i in range(2):
        np.testing.assert_array_equal(vec[:, i], singles[i])
        np.testing.assert_array_equal(adapter[:, i], singles[i])
        np.testing.assert_array_equal(
            singles[i][1:, OBS_ERROR_INTEGRAL], recompute(singles[i][1:, OBS_TRACKING_ERROR], 0.7, 0.25)
        )
    assert not np.array_equal(singles[0], singles[1])


def test_reset_zeroes_the_integral():
    env = gym.make(ID, config=_config(TIGHT))
    env.reset(seed=1)
    for a in _actions(n=10):
        obs, *_ = env.step(a)
    assert obs[OBS_ERROR_INTEGRAL] != 0.0
    obs, _ = env.reset()  # no seed: a new episode all the same
    assert obs[OBS_ERROR_INTEGRAL] == 0.0
    assert env.unwrapped.engine.memory[0, data_contract.M_ERROR_INTEGRAL] == 0.0
    obs, *_ = env.step(_actions(n=1)[0])
    assert obs[OBS_ERROR_INTEGRAL] == recompute([obs[OBS_TRACKING_ERROR]], 0.7, 0.25)[0]


def test_vector_autoreset_starts_the_integral_from_zero():
    cfg = _config(TIGHT)
    venv = gym.make_vec(
        ID, num_envs=2, vectorization_mode="vector_entry_point", config=cfg, max_episode_steps=6
    )
    venv.reset(seed=4)
    acts = _actions(n=7)
    for a in acts[:6]:
        obs, _, _, trunc, _ = venv.step(np.stack([a, a]))
    assert trunc.all() and (obs[:, OBS_ERROR_INTEGRAL] != 0.0).all()
    obs, *_ = venv.step(np.stack([acts[6], acts[6]]))  # NEXT_STEP autoreset
    np.testing.assert_array_equal(obs[:, OBS_ERROR_INTEGRAL], 0.0)
    venv.close()


def test_the_option_changes_nothing_else():
    """Components 0-7, rewards and info are those of the same seed without the option."""
    off_obs, off_rewards, off_infos = _run_single(_config())
    on_obs, on_rewards, on_infos = _run_single(_config(TIGHT))
    assert off_obs.shape[1] == 8
    np.testing.assert_array_equal(on_obs[:, :8], off_obs)
    np.testing.assert_array_equal(on_rewards, off_rewards)
    assert on_infos == off_infos


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    gain=st.floats(0.01, 5.0),
    limit=st.floats(0.01, 3.0),
    seed=st.integers(0, 10_000),
)
def test_the_clip_holds_and_the_space_contains_every_observation(gain, limit, seed):
    cfg = _config({"enabled": True, "gain": gain, "limit": limit})
    cfg["periods_per_step"] = 1
    engine = VibroBotEngine(3, cfg)
    space = engine.obs_layout.space()
    assert space.high[OBS_ERROR_INTEGRAL] == np.float32(limit)
    assert space.low[OBS_ERROR_INTEGRAL] == -np.float32(limit)
    for i in range(3):
        engine.reset_one(i, seed=seed + i)
    rng = np.random.default_rng(seed)
    sums = np.zeros(3)
    for _ in range(20):
        actions = np.column_stack([rng.uniform(-1, 1, 3), np.ones(3)])
        obs, *_ = engine.step_all(actions)
        for row in obs:
            assert space.contains(row), row
        assert (np.abs(obs[:, OBS_ERROR_INTEGRAL]) <= np.float32(limit)).all()
        sums = np.clip(sums + gain * obs[:, OBS_TRACKING_ERROR].astype(np.float64), -limit, limit)
        np.testing.assert_array_equal(obs[:, OBS_ERROR_INTEGRAL], sums.astype(np.float32))


@pytest.mark.parametrize(
    ("option", "words"),
    [
        ({"enabled": True, "gain": -0.5}, ["observation.error_integral.gain", "-0.5"]),
        ({"enabled": True, "gain": 0.0}, ["observation.error_integral.gain", "0.0"]),
        ({"enabled": True, "limit": 0}, ["observation.error_integral.limit", "0"]),
        ({"enabled": True, "limit": float("inf")}, ["observation.error_integral.limit", "inf"]),
        ({"enabled": True, "gain": "big"}, ["observation.error_integral.gain", "'big'"]),
        ({"enabled": "yes"}, ["observation.error_integral.enabled", "'yes'"]),
        ({"enabled": 1}, ["observation.error_integral.enabled", "1"]),
        ({"enabled": True, "leak": 0.1}, ["observation.error_integral.leak"]),
        (True, ["observation.error_integral", "True"]),
    ],
)
def test_a_bad_option_names_its_key_and_value(option, words):
    cfg = {"observation": {"error_integral": option}}
    for build in (
        lambda: make_config(cfg),
        lambda: gym.make(ID, config=cfg),
        lambda: error_integral_option(cfg),
        lambda: observation_layout(cfg),
    ):
        with pytest.raises(ValueError) as err:
            build()
        for word in words:
            assert word in str(err.value), (word, str(err.value))


def test_layout_version_and_components():
    off = observation_layout()
    assert (
        (off.components, off.version, off.size) == (OBS_LAYOUT, OBS_LAYOUT_VERSION, 8) == (OBS_LAYOUT, 1, 8)
    )
    np.testing.assert_array_equal(off.low, data_contract.OBS_LOW)
    np.testing.assert_array_equal(off.high, data_contract.OBS_HIGH)
    on = observation_layout(True)
    components, version, low, high = on
    assert version == ERROR_INTEGRAL_LAYOUT_VERSION == 2
    assert components == (*OBS_LAYOUT, "error_integral")
    assert components == data_contract.OBS_LAYOUTS[2]
    assert components[OBS_ERROR_INTEGRAL] == "error_integral"
    np.testing.assert_array_equal(low[:8], data_contract.OBS_LOW)
    np.testing.assert_array_equal(high[:8], data_contract.OBS_HIGH)
    assert (low[8], high[8]) == (-1.0, 1.0) and low.dtype == high.dtype == np.float32
    assert (
        observation_layout({"observation": {"error_integral": {"enabled": True, "limit": 0.5}}}).high[8]
        == 0.5
    )
    assert observation_layout(False).version == 1
    assert (
        observation_layout({"observation": {"error_integral": {"enabled": False, "limit": 0.5}}}).version == 1
    )
    assert observation_layout(make_config()).version == 1

    single = gym.make(ID, config=_config(TIGHT))
    vec = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", config=_config(TIGHT))
    engine = VibroBotEngine(2, _config(TIGHT))
    adapter = VibroBotSB3VecEnv(2, _config(TIGHT))
    for front in (single.unwrapped, vec, engine, adapter):
        assert front.obs_components == components
        assert front.obs_layout_version == 2
    assert adapter.get_attr("obs_layout_version") == [2, 2]
    assert single.observation_space == gym.spaces.Box(
        np.append(low[:8], np.float32(-0.25)), np.append(high[:8], np.float32(0.25)), dtype=np.float32
    )
    plain = gym.make(ID)
    assert plain.unwrapped.obs_components == OBS_LAYOUT and plain.unwrapped.obs_layout_version == 1
    assert plain.observation_space.shape == (8,)
    assert VibroBotSB3VecEnv(1).obs_layout_version == 1
    for env in (single, vec, adapter, plain):
        env.close()


def test_step_records_refuses_an_observation_of_another_width():
    engine = VibroBotEngine(1, _config(TIGHT))
    engine.reset_one(0, seed=0)
    obs8 = np.zeros((1, 8), dtype=np.float32)
    with pytest.raises(ValueError, match=r"\(N, 9\)"):
        engine.step_records(engine.records.copy(), np.zeros((1, 2)), engine.targets, obs8, np.ones(1, bool))


def test_feedback_controller_runs_unchanged_on_the_9_dim_env():
    """The hand-written controllers read the first 8 components: the same actions come out."""
    runs = []
    for option in (None, TIGHT):
        env = gym.make(ID, config=_config(option))
        ctl = FeedbackController.from_env(env)
        obs, _ = env.reset(seed=5)
        state, start, actions = None, True, []
        for _ in range(STEPS):
            action, state = ctl.predict(obs, state=state, episode_start=start)
            start = False
            actions.append(action)
            obs, *_ = env.step(action)
        assert obs.shape == (8 if option is None else 9,)
        runs.append(np.array(actions))
        env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
    assert FeedbackController().env_overrides == {}


class _WithIntegral(BasePolicy):
    """Delegates to a controller, asks the env for the error integral, records what it saw."""

    name = "with_integral"

    def __init__(self, inner, overrides):
        self.inner = inner
        self._overrides = overrides
        self.seen: list[np.ndarray] = []
        self.state_size = inner.state_size

    @property
    def env_overrides(self):
        return self._overrides

    def initial_state(self, n):
        return self.inner.initial_state(n)

    def restart(self):
        self.inner.restart()

    def _act(self, obs, state, deterministic):
        self.seen.append(obs.copy())
        return self.inner._act(obs, state, deterministic)


def test_rollout_builds_the_engine_a_policy_asks_for_and_the_benchmark_stays():
    cfg = {"periods_per_step": 2, "observation_noise": {"velocity": 0.02, "amplitude": 0.0}}
    episodes = [
        Episode([(0, 0.5 * s), (8, -0.3 * s)], seed=100 + j, label=str(j)) for j, s in enumerate((1, -1, 2))
    ]
    v_top = VibroBotEngine(1, cfg).scales.velocity
    plain = rollout(FeedbackController(v_top=v_top), episodes, cfg, steps=16)
    option = {"observation": {"error_integral": TIGHT}}
    asking = _WithIntegral(FeedbackController(v_top=v_top), option)
    with_option = rollout(asking, episodes, cfg, steps=16)
    assert {o.shape for o in asking.seen} == {(3, 9)}
    seen = np.array(asking.seen)  # (steps, N, 9): the integral the policy saw is the clipped sum
    for i in range(3):
        np.testing.assert_array_equal(seen[1:, i, 8], recompute(seen[1:, i, OBS_TRACKING_ERROR], 0.7, 0.25))
    assert np.abs(seen[:, :, 8]).max() > 0
    for key in ("velocity", "target", "reward", "phase_command", "amplitude", "deflection"):
        np.testing.assert_array_equal(getattr(with_option, key), getattr(plain, key), err_msg=key)
    metrics_on, metrics_off = tracking_metrics(with_option), tracking_metrics(plain)
    assert metrics_on.keys() == metrics_off.keys()
    for key, value in metrics_off.items():
        np.testing.assert_array_equal(metrics_on[key], value, err_msg=key)
    assert "observation" not in cfg  # the suite's config is not modified


@pytest.mark.parametrize(
    "overrides",
    [
        {"plant": {"beta": 4.0}},
        {"reward": {"terminal_penalty": 2.0}},
        {"observation_noise": {"velocity": 0.1}},
    ],
)
def test_rollout_refuses_overrides_that_would_change_the_benchmark(overrides):
    policy = _WithIntegral(FeedbackController(), overrides)
    with pytest.raises(ValueError, match="env_overrides may only set"):
        rollout(policy, [Episode(0.5, seed=1)], {"periods_per_step": 1}, steps=2)
