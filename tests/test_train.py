"""PPO training: zoo hyperparameters, smoke training, save/load, resume, Ctrl-C, bad files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conftest import ROOT
from stable_baselines3.common.callbacks import BaseCallback

from agents.rl.hyperparams import load_hyperparams, parse_hyperparams
from agents.rl.model_files import META_NAME, load_model, read_metadata, vecnormalize_path
from agents.rl.policy import SB3Policy
from agents.rl.training import train
from tests.tiny_training import tiny_ppo

ENV_ID = "vibrobot_env/VibroBot-v1"
TINY = tiny_ppo()


class RaiseAfter(BaseCallback):
    """Raise ``KeyboardInterrupt`` after ``n_steps`` timesteps (a simulated Ctrl-C)."""

    def __init__(self, n_steps: int):
        super().__init__()
        self.n_steps = n_steps

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.n_steps:
            raise KeyboardInterrupt(f"simulated Ctrl-C after {self.num_timesteps} steps")
        return True


def interrupt_after(n_steps: int) -> RaiseAfter:
    """A callback raising ``KeyboardInterrupt`` once ``n_steps`` timesteps are done."""
    return RaiseAfter(n_steps)


def tiny_hp(**changes):
    return parse_hyperparams({**TINY, **changes})


def run_tiny(out, **kw):
    kw = {
        "seed": 3,
        "eval_freq": 64,
        "n_eval_episodes": 2,
        "checkpoint_freq": 64,
        "progress_bar": False,
        "tensorboard": False,
        "references": False,
        **kw,
    }
    return train(tiny_hp(), out, **kw)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    return run_tiny(out, tensorboard=True)


# ------------------------------------------------------------------------- hyperparameters
def test_shipped_hyperparameter_files_parse():
    files = sorted((ROOT / "configs" / "ppo").glob("*.yaml"))
    assert files
    for f in files:
        hp = load_hyperparams(f)
        assert hp.n_envs >= 1 and hp.n_timesteps >= 1 and "policy_kwargs" in hp.algo_kwargs


def test_zoo_format_details():
    hp = tiny_hp()
    assert hp.normalize["norm_obs"] is True and hp.normalize["norm_reward"] is False
    assert callable(hp.algo_kwargs["learning_rate"])
    assert hp.algo_kwargs["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert hp.algo_kwargs["policy_kwargs"]["net_arch"] == [16, 16]
    assert hp.env_config["max_episode_steps"] == 16
    with pytest.raises(ValueError, match="colour"):
        parse_hyperparams({**TINY, "colour": 1})
    with pytest.raises(ValueError, match="frame_stack"):
        parse_hyperparams({**TINY, "frame_stack": 4})
    with pytest.raises(ValueError, match="policy_kwargs"):
        parse_hyperparams({**TINY, "policy_kwargs": "dict(net_arch=[16,"})
    with pytest.raises(ValueError, match="lin_"):
        parse_hyperparams({**TINY, "learning_rate": "lin_fast"})


def test_missing_env_entry(tmp_path):
    p = tmp_path / "hp.yaml"
    p.write_text("CartPole-v1: {n_envs: 1}\n")
    with pytest.raises(ValueError, match="no entry"):
        load_hyperparams(p)


# ------------------------------------------------------------------------- training
def test_smoke_training_saves_reloads_and_predicts_identically(trained):
    res = trained
    out = res.out_dir
    assert not res.interrupted and res.num_timesteps >= 128
    for name in (
        "final_model.zip",
        "final_model_vecnormalize.pkl",
        "best_model.zip",
        "best_model_vecnormalize.pkl",
        "eval_log.csv",
        "eval/evaluations.npz",
        "train_info.json",
        "learning_curve.png",
    ):
        assert (out / name).exists(), name
    assert list((out / "checkpoints").glob("ckpt_*_steps.zip"))
    assert list((out / "tb").iterdir())  # TensorBoard event files
    info = json.loads((out / "train_info.json").read_text())
    assert info["seed"] == 3 and info["num_timesteps"] == res.num_timesteps
    meta = read_metadata(out / "final_model.zip")
    assert meta["obs_layout_version"] == 1 and meta["normalize"]["norm_obs"] is True

    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, (6, 8)).astype(np.float32)
    obs[:, 3] = np.abs(obs[:, 3])
    p1 = SB3Policy.load(out / "final_model.zip")
    p2 = SB3Policy.load(out / "final_model.zip")
    a1, _ = p1.predict(obs)
    a2, _ = p2.predict(obs)
    np.testing.assert_array_equal(a1, a2)
    assert a1.shape == (6, 2) and p1.predict(obs[0])[0].shape == (2,)
    # identical to the SB3 model fed with VecNormalize-normalised observations
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.sb3_vec_env import VibroBotSB3VecEnv

    vn = VecNormalize.load(
        str(vecnormalize_path(out / "final_model.zip")), VibroBotSB3VecEnv(1, tiny_hp().env_config)
    )
    raw, _ = p1.model.predict(vn.normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(a1, np.clip(raw, -1, 1), atol=1e-6)
    # the metadata copy of the statistics gives the same actions without the .pkl
    vecnormalize_path(out / "best_model.zip").rename(out / "stats.bak")
    try:
        pb = SB3Policy.load(out / "best_model.zip")
        assert pb.obs_mean is not None
    finally:
        (out / "stats.bak").rename(vecnormalize_path(out / "best_model.zip"))


def test_training_is_deterministic(trained, tmp_path):
    res = run_tiny(tmp_path, eval_freq=0, checkpoint_freq=0)
    obs = np.zeros((3, 8), dtype=np.float32)
    obs[:, 1] = [-0.5, 0.2, 0.7]
    a = SB3Policy.load(res.model_path).predict(obs)[0]
    b = SB3Policy.load(trained.model_path).predict(obs)[0]
    np.testing.assert_array_equal(a, b)


def test_resume_from_checkpoint(trained, tmp_path):
    ckpts = sorted(
        (trained.out_dir / "checkpoints").glob("ckpt_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1])
    )
    first = ckpts[0]
    start = read_metadata(first)["num_timesteps"]
    assert vecnormalize_path(first).exists()
    res = run_tiny(tmp_path, resume=first, n_timesteps=start + 64, eval_freq=0)
    assert res.num_timesteps == start + 64 and not res.interrupted
    info = json.loads((tmp_path / "train_info.json").read_text())
    assert info["resumed_at"] == start


def test_keyboard_interrupt_saves_everything(tmp_path):
    res = run_tiny(tmp_path, n_timesteps=100_000, extra_callbacks=[interrupt_after(70)])
    assert res.interrupted and res.num_timesteps < 200
    assert res.model_path.name == "interrupted.zip"
    assert vecnormalize_path(res.model_path).exists()
    pol = SB3Policy.load(res.model_path)
    assert pol.meta["num_timesteps"] == res.num_timesteps
    assert pol.predict(np.zeros(8, dtype=np.float32))[0].shape == (2,)


def test_cli_train_and_interrupt(tmp_path, monkeypatch):
    import yaml

    from vibrobot_cli.main import main

    hp = tmp_path / "hp.yaml"
    hp.write_text(yaml.safe_dump({ENV_ID: {**TINY, "n_timesteps": 64}}))
    rc = main(
        [
            "train",
            "-c",
            str(hp),
            "--out",
            str(tmp_path / "run"),
            "--eval-freq",
            "0",
            "--checkpoint-freq",
            "0",
            "--no-progress",
            "--no-tensorboard",
        ]
    )
    assert rc == 0 and (tmp_path / "run" / "final_model.zip").exists()

    import agents.rl.training as training

    real = training.train

    def interrupted(*a, **kw):
        return real(*a, **{**kw, "extra_callbacks": [interrupt_after(40)]})

    monkeypatch.setattr(training, "train", interrupted)
    rc = main(
        [
            "train",
            "-c",
            str(hp),
            "--out",
            str(tmp_path / "run2"),
            "--timesteps",
            "1e5",
            "--eval-freq",
            "0",
            "--no-progress",
            "--no-tensorboard",
        ]
    )
    assert rc == 130 and (tmp_path / "run2" / "interrupted.zip").exists()


# ------------------------------------------------------------------------- bad model files
def test_corrupt_and_foreign_model_files(trained, tmp_path):
    good = trained.model_path
    garbage = tmp_path / "garbage.zip"
    garbage.write_bytes(b"this is not a zip file at all")
    with pytest.raises(ValueError, match="corrupt"):
        SB3Policy.load(garbage)
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="corrupt"):
        SB3Policy.load(truncated)
    with pytest.raises(ValueError, match="does not exist"):
        SB3Policy.load(tmp_path / "nothing.zip")

    def rewrite(path, meta_change=None, drop_meta=False):
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w") as dst:
            for item in src.infolist():
                data = src.read(item.filename)
                if item.filename == META_NAME:
                    if drop_meta:
                        continue
                    meta = json.loads(data)
                    meta.update(meta_change or {})
                    data = json.dumps(meta).encode()
                dst.writestr(item, data)

    plain = tmp_path / "plain.zip"
    rewrite(plain, drop_meta=True)
    with pytest.raises(ValueError, match="not saved by vibrobot"):
        SB3Policy.load(plain)
    other = tmp_path / "other_layout.zip"
    rewrite(other, {"obs_layout_version": 0, "obs_shape": [6]})
    with pytest.raises(ValueError, match="another observation layout"):
        SB3Policy.load(other)
    with pytest.raises(ValueError, match="another observation layout"):
        load_model(other)
    v_top = read_metadata(good)["v_top"]
    with pytest.raises(ValueError, match="v_top"):
        SB3Policy.load(good, v_top=1.1 * v_top)
    SB3Policy.load(good, v_top=v_top)
    # the statistics come from the metadata: a damaged *_vecnormalize.pkl beside the model is
    # not read (issue 13, item 15), damaged statistics in the metadata are refused
    beside = tmp_path / "stats.zip"
    beside.write_bytes(good.read_bytes())
    vecnormalize_path(beside).write_bytes(b"not a pickle")
    SB3Policy.load(beside)
    norm = read_metadata(good)["normalize"]
    bad_stats = tmp_path / "bad_stats.zip"
    rewrite(bad_stats, {"normalize": {**norm, "obs_var": [1.0, 2.0]}})
    with pytest.raises(ValueError, match="obs_var"):
        SB3Policy.load(bad_stats)


@pytest.mark.parametrize(
    "name", ["ppo", "ppo_memory", "sac", "ppo_residual", "ppo_large", "ppo_memory_large"]
)
def test_pretrained_models_match_this_env_and_their_provenance(name):
    """Each committed model is the RL study's selection: its provenance names the run, the
    zip is that run's model byte for byte, and it acts through gym.make in the observation
    layout it asks for."""
    import gymnasium as gym

    from agents.rl.policy import SB3Policy
    from vibrobot_env.envs import VibroBotEngine

    path = ROOT / "agents" / "pretrained" / f"{name}.zip"
    # small files: a 64-64 policy is ~0.2 MB; a 256-256 one with its Adam state ~1.7 MB
    assert path.stat().st_size < 2_000_000
    core = VibroBotEngine(1, None)
    pol = SB3Policy.load(path, v_top=core.scales.velocity)
    card = json.loads(path.with_suffix(".json").read_text())
    assert card["algorithm"] == name and "validation" in card["selected"]["rule"]
    run = ROOT / "docs" / "rl_study" / "runs" / card["selected"]["folder"]
    assert (run / "model.zip").read_bytes() == path.read_bytes()
    env = gym.make("vibrobot_env/VibroBot-v1", config=pol.env_overrides or None)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (9 if "memory" in name or "residual" in name else 8,)
    for _ in range(3):
        a, _ = pol.predict(obs)
        assert a.shape == (2,) and np.all(np.isfinite(a))
        obs, *_ = env.step(a)


def test_velocity_action_model_runs_in_the_benchmark_with_its_action_mode(tmp_path):
    """A model trained on velocity commands (``action: {mode: velocity}``) acts with one value,
    and the benchmark's rollout builds its env in that mode: its episodes are those of the
    same velocity commands stepped by hand on the velocity env."""
    import yaml

    from agents.evaluation.rollout import Episode, rollout
    from agents.rl.policy import SB3Policy
    from vibrobot_cli.main import main
    from vibrobot_env.envs import VibroBotEngine

    settings = tiny_ppo()
    settings["env_kwargs"]["config"]["action"] = {"mode": "velocity"}
    hp = tmp_path / "hp.yaml"
    hp.write_text(yaml.safe_dump({ENV_ID: {**settings, "n_timesteps": 64}}))
    argv = ["train", "-c", str(hp), "--out", str(tmp_path / "run"), "--eval-freq", "0"]
    assert main([*argv, "--checkpoint-freq", "0", "--no-progress", "--no-tensorboard"]) == 0
    policy = SB3Policy.load(tmp_path / "run" / "final_model.zip")
    assert policy.env_overrides == {"action": {"mode": "velocity"}}
    episodes = [Episode(0.4, seed=3), Episode(-0.3, seed=4)]
    ro = rollout(policy, episodes, {}, steps=6)
    engine = VibroBotEngine(2, {"action": {"mode": "velocity"}, "max_episode_steps": 6})
    for i, ep in enumerate(episodes):
        engine.reset_one(i, seed=ep.seed, options=ep.options())
    velocities = []
    for _ in range(6):
        actions, _ = policy.predict(engine.obs.copy(), deterministic=True)
        assert np.asarray(actions).shape == (2, 1)
        engine.step_all(np.asarray(actions, dtype=np.float64))
        velocities.append(engine.infos()["mean_velocity"])
    np.testing.assert_array_equal(ro.velocity, np.stack(velocities, axis=1))
