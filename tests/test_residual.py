"""Residual RL on the feedback controller (agents/rl/residual.py): the combination rule, the
training wrapper and the loaded policy act alike, and a zero residual is the feedback
controller exactly."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import vibrobot_env  # noqa: F401  (registers the env)

pytest.importorskip("stable_baselines3")

from agents.controllers import FeedbackController
from agents.controllers.base import OBS_SIZES
from agents.rl.residual import ResidualPolicy, ResidualVecEnv, combine_actions
from agents.rl.sb3_vec_env import make_sb3_vec_env
from vibrobot_env.envs import VibroBotEngine

ENV_ID = "vibrobot_env/VibroBot-v1"
#: short episodes with step changes, so that resets and brakes happen within a test
CONFIG = {
    "domain_randomization": {
        "eps": [0.042, 0.063],
        "alpha": [0.38, 0.45],
        "beta": [3.5, 5.3],
        "delta": [0.8, 1.2],
    },
    "observation_noise": {"velocity": 0.01, "amplitude": 0.01},
    "max_episode_steps": 12,
    "target": {"min_hold": 3, "max_hold": 5},
}


class ConstantResidual:
    """A stand-in agent: the same residual for every observation (the predict interface)."""

    name = "stub"
    obs_sizes = OBS_SIZES
    env_overrides: dict = {}

    def __init__(self, value):
        self.value = np.asarray(value, dtype=np.float32)
        self.calls = 0

    def restart(self):
        pass

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        obs = np.asarray(obs)
        if obs.ndim == 1:
            return self.value.copy(), None
        return np.tile(self.value, (obs.shape[0], 1)), None


def test_combine_actions_by_hand():
    base = np.array([[0.2, -1.0], [0.9, 1.0], [-0.8, 1.0]])
    residual = np.array([[0.5, 0.9], [1.0, -1.0], [-3.0, 5.0]])
    got = combine_actions(base, residual, 0.5)
    # phase: 0.2 + 0.25; 0.9 + 0.5 saturates at 1; the residual -3 counts as -1: -0.8 - 0.5 -> -1
    # direction: always the base's, whatever the residual says
    np.testing.assert_allclose(got, [[0.45, -1.0], [1.0, 1.0], [-1.0, 1.0]], atol=1e-7)
    assert got.dtype == np.float32
    with pytest.raises(ValueError, match="finite"):
        combine_actions(base, np.full((3, 2), np.nan), 0.5)
    with pytest.raises(ValueError, match=r"scale.*got 0"):
        ResidualPolicy(ConstantResidual([0, 0]), FeedbackController(), 0)


def run_single(policy, seed, steps, max_episode_steps=12):
    """Actions and observations of ``policy`` on ``gym.make`` (resets after each episode)."""
    env = gym.make(
        ENV_ID,
        config={k: v for k, v in CONFIG.items() if k != "max_episode_steps"},
        max_episode_steps=max_episode_steps,
    )
    obs, _ = env.reset(seed=seed)
    state, start = None, True
    actions, observations = [], [obs]
    for _ in range(steps):
        a, state = policy.predict(obs, state, episode_start=start)
        obs, _, term, trunc, _ = env.step(a)
        start = term or trunc
        if start:
            obs, _ = env.reset()
        actions.append(a)
        observations.append(obs)
    env.close()
    return np.array(actions), np.array(observations)


def test_zero_residual_is_the_feedback_controller():
    core = VibroBotEngine(1, CONFIG)
    feedback = FeedbackController.from_env(core)
    residual = ResidualPolicy(ConstantResidual([0.0, 1.0]), FeedbackController.from_env(core), 0.5)
    a_fb, o_fb = run_single(feedback, 7, 30)
    a_res, o_res = run_single(residual, 7, 30)
    np.testing.assert_array_equal(a_res, a_fb)
    np.testing.assert_array_equal(o_res, o_fb)
    assert residual.name == "stub_residual" and residual.state_size == feedback.state_size


def test_residual_policy_adds_to_the_feedback_phase_command():
    """Along the residual policy's own trajectory, every action is the feedback controller's
    (run beside it on the same observations) with 0.5 * 0.4 added to the phase command."""
    core = VibroBotEngine(1, CONFIG)
    residual = ResidualPolicy(ConstantResidual([0.4, -1.0]), FeedbackController.from_env(core), 0.5)
    actions, observations = run_single(residual, 3, 30)
    feedback = FeedbackController.from_env(core)
    state, expected = None, []
    starts = [True] + [False] * 29
    for k in range(1, 30):
        if k % 12 == 0:
            starts[k] = True  # the episode ended after 12 steps: both restart
    for obs, start in zip(observations[:-1], starts, strict=True):
        a, state = feedback.predict(obs, state, episode_start=start)
        expected.append([min(max(a[0] + 0.2, -1.0), 1.0), a[1]])
    np.testing.assert_allclose(actions, expected, atol=1e-6)
    # the phase command actually moved (not every step saturated), and the sign stayed the base's
    assert np.ptp(actions[:, 0]) > 0.1


def test_training_wrapper_applies_what_the_policy_applies():
    """ResidualVecEnv on the SB3 adapter (copy i seeded s + i, autoreset) and ResidualPolicy
    on gym.make with seed s + i give the same observations, resets included."""
    venv = ResidualVecEnv(make_sb3_vec_env(2, CONFIG, seed=11), scale=0.5)
    stub = ConstantResidual([-0.3, 0.7])
    obs = venv.reset()
    seen = [obs]
    for _ in range(30):
        obs, _, _, infos = venv.step(np.tile(stub.value, (2, 1)))
        seen.append(obs)
    venv.close()
    seen = np.array(seen)
    for i in range(2):
        core = VibroBotEngine(1, CONFIG)
        pol = ResidualPolicy(ConstantResidual([-0.3, 0.7]), FeedbackController.from_env(core), 0.5)
        _, single = run_single(pol, 11 + i, 30)
        np.testing.assert_allclose(seen[:, i], single, atol=1e-6)
    assert venv.spec()["scale"] == 0.5 and venv.spec()["base"] == "feedback"


def test_feedback_gains_survive_a_json_round_trip():
    import json

    from agents.controllers.feedback import TUNED_GAINS, FeedbackGains
    from vibrobot_env.files import json_safe

    text = json.dumps(json_safe(TUNED_GAINS.to_dict()))
    assert FeedbackGains.from_dict(json.loads(text)) == TUNED_GAINS
    assert FeedbackGains.from_dict({"ki": 0.3}) == FeedbackGains(ki=0.3)
    with pytest.raises(ValueError, match="unknown feedback gain"):
        FeedbackGains.from_dict({"kii": 0.3})
    with pytest.raises(ValueError, match="ki must be a number"):
        FeedbackGains.from_dict({"ki": "fast"})


def test_vec_env_wrapper_entries_are_checked():
    from agents.rl.hyperparams import parse_hyperparams
    from tests.tiny_training import tiny_ppo

    for value, message in (
        ("numpy.ndarray", "not an SB3 VecEnvWrapper"),
        ("agents.rl.residual.Nowhere", "cannot be imported"),
        ([{"agents.rl.residual.ResidualVecEnv": [0.5]}], "expected 'module.Class'"),
        ("ResidualVecEnv", "expected 'module.Class'"),
    ):
        with pytest.raises(ValueError, match=message):
            parse_hyperparams(tiny_ppo(vec_env_wrapper=value))
    hp = parse_hyperparams(tiny_ppo(vec_env_wrapper=[{"agents.rl.residual.ResidualVecEnv": {"scale": 0.25}}]))
    assert hp.vec_env_wrappers == [(ResidualVecEnv, {"scale": 0.25})]
    assert parse_hyperparams(tiny_ppo()).vec_env_wrappers == []


def test_trained_residual_model_reloads_as_the_policy_the_validation_measured(tmp_path):
    """Tiny residual training: the best model loads as a ResidualPolicy (base gains and scale
    from its metadata), and its benchmark rollout on the validation episodes reproduces the
    error the training's evaluation logged for it, through the wrapper."""
    import csv

    from agents.controllers.feedback import TUNED_GAINS
    from agents.evaluation.metrics import tracking_metrics
    from agents.evaluation.rollout import Episode, rollout
    from agents.evaluation.scenarios import EVAL_SEED
    from agents.rl.hyperparams import parse_hyperparams
    from agents.rl.model_files import read_metadata
    from agents.rl.policy import SB3Policy
    from agents.rl.training import train
    from tests.tiny_training import tiny_ppo

    entry = tiny_ppo(vec_env_wrapper=[{"agents.rl.residual.ResidualVecEnv": {"scale": 0.75}}])
    entry["env_kwargs"]["config"]["observation"] = {"error_integral": {"enabled": True}}
    kw = {"progress_bar": False, "tensorboard": False, "references": False, "checkpoint_freq": 0}
    train(parse_hyperparams(entry), tmp_path, seed=2, eval_freq=64, n_eval_episodes=3, **kw)
    meta = read_metadata(tmp_path / "best_model.zip")
    assert meta["residual"]["scale"] == 0.75 and meta["residual"]["gains"]["ki"] == TUNED_GAINS.ki
    policy = SB3Policy.load(tmp_path / "best_model.zip", v_top=meta["v_top"])
    assert isinstance(policy, ResidualPolicy) and policy.scale == 0.75
    # what the sweep's trial and the study read of a loaded model
    assert policy.meta["num_timesteps"] == meta["num_timesteps"] and policy.path.endswith("best_model.zip")
    assert policy.base.gains == TUNED_GAINS and policy.name == "ppo_residual"
    assert policy.obs_sizes == (9,) and policy.env_overrides["observation"]["error_integral"]["enabled"]
    rows = list(csv.DictReader(open(tmp_path / "eval_log.csv")))
    logged = min(float(r["mean_abs_error"]) for r in rows)
    eval_config = {
        **meta["env_config"],
        "reward": {**meta["env_config"]["reward"], "control_change_weight": 0.0},
    }
    episodes = [Episode(None, EVAL_SEED + i) for i in range(3)]
    measured = float(tracking_metrics(rollout(policy, episodes, eval_config))["mean_abs_error"].mean())
    assert measured == pytest.approx(logged, rel=1e-4, abs=1e-6)
