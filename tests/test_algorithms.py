"""Training other SB3 algorithms than PPO (agents.rl.algorithms): SAC end to end, the model's
algorithm in its metadata, the replay buffer across a resume, and the evaluation log's
tracking error measured against an independent rollout of the same model."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import vibrobot_env  # noqa: F401  (registers the env)
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.algorithms import ALGORITHMS, algorithm, algorithm_class
from agents.rl.hyperparams import algorithm_of_file, load_hyperparams, parse_hyperparams
from agents.rl.model_files import read_metadata, replay_buffer_path
from agents.rl.policy import SB3Policy
from agents.rl.training import train
from tests.tiny_training import tiny_ppo, tiny_sac
from vibrobot_env.config import make_config
from vibrobot_env.files import deep_merge

ENV_ID = "vibrobot_env/VibroBot-v1"


def run(hp, out, **kw):
    kw = {
        "seed": 1,
        "eval_freq": 64,
        "n_eval_episodes": 3,
        "checkpoint_freq": 64,
        "progress_bar": False,
        "tensorboard": False,
        "references": False,
        **kw,
    }
    return train(hp, out, **kw)


def test_algorithm_table_names_real_classes():
    for name, spec in ALGORITHMS.items():
        cls = algorithm_class(name)
        assert cls.__name__ == spec.class_name
        assert algorithm(name.upper()) is spec
    with pytest.raises(ValueError, match="'dqn'"):
        algorithm("dqn")


def test_algorithm_of_file_and_packaged_files():
    assert algorithm_of_file("configs/sac/vibrobot.yaml") == "sac"
    assert algorithm_of_file("my/hyperparams.yaml") == "ppo"
    hp = load_hyperparams("vibrobot", algo="sac")
    assert hp.algo == "sac" and hp.algo_kwargs["gradient_steps"] == 2
    assert isinstance(hp.algo_kwargs["buffer_size"], int)
    assert load_hyperparams("vibrobot").algo == "ppo"


def test_keys_are_checked_against_the_algorithm():
    with pytest.raises(ValueError, match="n_epochs"):
        parse_hyperparams(tiny_sac(n_epochs=3), algo="sac")  # a PPO key given to SAC
    with pytest.raises(ValueError, match="gradient_steps"):
        parse_hyperparams(tiny_ppo(gradient_steps=3), algo="ppo")  # a SAC key given to PPO


def test_sac_trains_saves_loads_and_acts_through_gym_make(tmp_path):
    res = run(parse_hyperparams(tiny_sac(), algo="sac"), tmp_path / "sac")
    meta = read_metadata(res.model_path)
    assert meta["algorithm"] == "SAC" and meta["num_timesteps"] == 192
    policy = SB3Policy.load(res.model_path)
    assert policy.name == "sac"
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=5)
    for _ in range(3):
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action.astype(np.float32))
        obs, *_ = env.step(action)
    # the checkpoints carry the replay buffer
    ckpts = sorted((tmp_path / "sac" / "checkpoints").glob("ckpt_*_steps.zip"))
    assert ckpts and all(replay_buffer_path(c).exists() for c in ckpts)


def test_sac_resume_continues_with_the_checkpoint_replay_buffer(tmp_path):
    hp = parse_hyperparams(tiny_sac(), algo="sac")
    first = run(hp, tmp_path / "run", n_timesteps=128)
    ckpt = tmp_path / "run" / "checkpoints" / "ckpt_128_steps.zip"
    from stable_baselines3 import SAC

    from agents.rl.model_files import load_replay_buffer

    saved = SAC.load(ckpt)
    load_replay_buffer(saved, replay_buffer_path(ckpt))
    assert saved.replay_buffer.size() > 0
    resumed = run(hp, tmp_path / "run", resume=ckpt)
    assert first.num_timesteps == 128 and resumed.num_timesteps == 192
    # a PPO file cannot resume a SAC checkpoint
    with pytest.raises(ValueError, match="algorithm"):
        run(parse_hyperparams(tiny_ppo()), tmp_path / "run", resume=ckpt)
    # without the buffer file the resume says so
    replay_buffer_path(ckpt).unlink()
    with pytest.warns(UserWarning, match="replay buffer"):
        run(hp, tmp_path / "run2", resume=ckpt)


WIDE = {"envelope": {"rest_length": 1e6, "max_stretch": 1e6}}  # no episode reaches it


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("envelope", ["default", "wide"])
def test_eval_log_matches_an_independent_rollout(tmp_path, algo, envelope):
    """The evaluation at step 128, re-measured with the benchmark's rollout on the same
    held-out episodes for the checkpoint written in the same call (the final model has had
    one more update).  With an envelope no episode reaches, the logged error is the
    benchmark metric (v1's reward is not -|v - r|: the first build logged -reward / length);
    with the default one the logged number of terminated episodes is the rollout's number of
    collisions (the tiny policy pumps the spring: some episodes end at the envelope)."""
    entry = tiny_ppo() if algo == "ppo" else tiny_sac()
    if envelope == "wide":
        entry["env_kwargs"]["config"].update(WIDE)
    hp = parse_hyperparams(entry, algo=algo)
    res = run(hp, tmp_path / "m", n_timesteps=128, eval_freq=128, checkpoint_freq=128, n_eval_episodes=4)
    assert res.num_timesteps == 128
    rows = list(csv.DictReader(open(tmp_path / "m" / "eval_log.csv")))
    assert int(rows[-1]["timesteps"]) == 128
    policy = SB3Policy.load(tmp_path / "m" / "checkpoints" / "ckpt_128_steps.zip")
    config = make_config(deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}}))
    ro = rollout(policy, [Episode(None, EVAL_SEED + i) for i in range(4)], config)
    metrics = tracking_metrics(ro)
    assert int(rows[-1]["terminated"]) == int(metrics["collisions"].sum())
    if envelope == "wide":
        assert metrics["collisions"].sum() == 0
        logged = float(rows[-1]["mean_abs_error"])
        assert logged > 0.0
        assert logged == pytest.approx(float(metrics["mean_abs_error"].mean()), rel=1e-4, abs=1e-6)


MEMORY = {"observation": {"error_integral": {"enabled": True, "gain": 0.1, "limit": 1.0}}}


def test_a_model_trained_with_the_error_integral_records_and_requests_it(tmp_path):
    entry = tiny_ppo()
    entry["env_kwargs"]["config"].update(MEMORY)
    res = run(parse_hyperparams(entry), tmp_path / "mem", n_timesteps=64, eval_freq=0, checkpoint_freq=0)
    meta = read_metadata(res.model_path)
    assert meta["obs_layout_version"] == 2 and meta["obs_shape"] == [9]
    assert meta["obs_layout"][-1] == "error_integral"
    policy = SB3Policy.load(res.model_path)
    assert policy.obs_sizes == (9,)
    assert policy.env_overrides == MEMORY
    env = gym.make(ENV_ID, config=MEMORY)
    obs, _ = env.reset(seed=2)
    action, _ = policy.predict(obs)
    assert action.shape == (2,)
    plain, _ = gym.make(ENV_ID).reset(seed=2)
    with pytest.raises(ValueError, match="9"):
        policy.predict(plain)  # an 8-component observation for a 9-input model
    # the benchmark rollout builds the option into the suite's env for this policy
    ro = rollout(policy, [Episode(0.5, 11)], make_config({}), steps=5)
    assert ro.velocity.shape == (1, 5)
    # a plain model keeps layout 1 and asks for nothing
    plain_res = run(
        parse_hyperparams(tiny_ppo()), tmp_path / "plain", n_timesteps=64, eval_freq=0, checkpoint_freq=0
    )
    plain_policy = SB3Policy.load(plain_res.model_path)
    assert plain_policy.obs_sizes == (8,) and plain_policy.env_overrides == {}
    # metadata whose layout disagrees with its own env config is refused
    from agents.rl.model_files import check_compatible

    bad = dict(meta, obs_shape=[8])
    with pytest.raises(ValueError, match="observation shape"):
        check_compatible(bad)
