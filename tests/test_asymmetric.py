"""Issue 22, learners (a) and (b): asymmetric PPO (agents/rl/asymmetric.py; the actor reads the
deployable observation, the critic also the privileged part) and the privileged PPO teacher
(MultiInputPolicy on both keys), each from its packaged hyperparameter file.

References: the networks' own dependence (perturb one key, look at the other outputs), SB3's
torch forward pass for the exported float64 actor, SB3's save/load for the round trip and the
env's own Dict observation for what the benchmark's rows hold.
"""

from __future__ import annotations

import functools
import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch as th
import yaml
from conftest import ROOT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3 import PPO
from stable_baselines3.common.policies import MultiInputActorCriticPolicy

from agents.evaluation.rollout import Episode, rollout, with_policy_overrides
from agents.rl.asymmetric import AsymmetricActorCriticPolicy, ObservationKeyExtractor
from agents.rl.exported_actor import ACTOR_MEMBER, ExportedActor
from agents.rl.hyperparams import load_hyperparams, policy_argument
from agents.rl.model_files import read_metadata
from agents.rl.policy import SB3Policy
from vibrobot_env.config import make_config
from vibrobot_env.envs.data_contract import N_PRIVILEGED, OBS_KEY, PRIVILEGED_KEY, observation_space
from vibrobot_env.envs.engine import VibroBotEngine
from vibrobot_env.errors import UserInputError

ENV_ID = "vibrobot_env/VibroBot-v1"
PPO_CONFIGS = ROOT / "configs" / "ppo"
LEARNERS = ("asymmetric", "privileged")


def packaged_entry(learner: str) -> dict:
    return yaml.safe_load((PPO_CONFIGS / f"vibrobot_{learner}.yaml").read_text())[ENV_ID]


@functools.cache
def space():
    return observation_space(make_config(packaged_entry("asymmetric")["env_kwargs"]["config"]))


@functools.cache
def policy_of(cls, seed: int = 0):
    """A fresh 16-16 policy of ``cls`` on the privileged Dict space (cached: never trained)."""
    th.manual_seed(seed)
    return cls(space(), _action_space(), lambda _: 3e-4, net_arch=dict(pi=[16, 16], vf=[16, 16]))


def _action_space():
    from gymnasium import spaces

    return spaces.Box(-1.0, 1.0, (2,), np.float32)


def batch(rng: np.random.Generator, n: int = 5) -> dict[str, np.ndarray]:
    sp = space()
    return {
        OBS_KEY: rng.normal(size=(n, sp[OBS_KEY].shape[0])).astype(np.float32),
        PRIVILEGED_KEY: rng.normal(size=(n, N_PRIVILEGED)).astype(np.float32),
    }


def actions_and_values(policy, obs):
    with th.no_grad():
        t = {k: th.as_tensor(v) for k, v in obs.items()}
        mean = policy.get_distribution(t).distribution.mean.numpy()
        values = policy.predict_values(t).numpy()
    return mean, values


# ------------------------------------------------------------------------- the networks
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(1e-3, 10.0))
def test_asymmetric_actor_ignores_the_privileged_part_and_the_critic_reads_it(seed, scale):
    rng = np.random.default_rng(seed)
    asym, teacher = policy_of(AsymmetricActorCriticPolicy), policy_of(MultiInputActorCriticPolicy)
    obs = batch(rng)
    moved = {OBS_KEY: obs[OBS_KEY], PRIVILEGED_KEY: obs[PRIVILEGED_KEY] + np.float32(scale)}
    a0, v0 = actions_and_values(asym, obs)
    a1, v1 = actions_and_values(asym, moved)
    assert np.array_equal(a0, a1)  # bit for bit: the actor never reads it
    assert not np.allclose(v0, v1, rtol=0, atol=1e-9)  # the critic does
    t0, _ = actions_and_values(teacher, obs)
    t1, _ = actions_and_values(teacher, moved)
    assert not np.allclose(t0, t1, rtol=0, atol=1e-9)  # the teacher's actor does too
    # and the asymmetric actor does read the deployable part
    shifted = {OBS_KEY: obs[OBS_KEY] + np.float32(scale), PRIVILEGED_KEY: obs[PRIVILEGED_KEY]}
    assert not np.allclose(actions_and_values(asym, shifted)[0], a0, rtol=0, atol=1e-9)


def test_asymmetric_policy_structure_and_errors():
    asym = policy_of(AsymmetricActorCriticPolicy)
    assert isinstance(asym.pi_features_extractor, ObservationKeyExtractor)
    assert asym.pi_features_extractor.features_dim == space()[OBS_KEY].shape[0]
    assert asym.vf_features_extractor.features_dim == space()[OBS_KEY].shape[0] + N_PRIVILEGED
    assert asym.mlp_extractor.policy_net[0].in_features == space()[OBS_KEY].shape[0]
    assert asym.mlp_extractor.value_net[0].in_features == space()[OBS_KEY].shape[0] + N_PRIVILEGED
    with pytest.raises(ValueError, match="share_features_extractor"):
        AsymmetricActorCriticPolicy(space(), _action_space(), lambda _: 3e-4, share_features_extractor=True)
    with pytest.raises(ValueError, match="Dict observation"):
        AsymmetricActorCriticPolicy(space()[OBS_KEY], _action_space(), lambda _: 3e-4)
    with pytest.raises(ValueError, match="'nope'"):
        AsymmetricActorCriticPolicy(space(), _action_space(), lambda _: 3e-4, actor_key="nope")


@pytest.mark.parametrize("cls", [AsymmetricActorCriticPolicy, MultiInputActorCriticPolicy])
def test_exported_actor_equals_the_torch_actor(cls):
    policy = policy_of(cls, seed=4)

    class Holder:  # ExportedActor.from_sb3 reads model.policy
        pass

    holder = Holder()
    holder.policy = policy
    actor = ExportedActor.from_sb3(holder)
    keys = (OBS_KEY,) if cls is AsymmetricActorCriticPolicy else (OBS_KEY, PRIVILEGED_KEY)
    assert actor.input_keys == keys
    obs = batch(np.random.default_rng(7), n=200)
    torch_actions = np.clip(actions_and_values(policy, obs)[0], -1.0, 1.0)
    exported = actor.act(actor.actor_input(obs))
    assert np.abs(exported - torch_actions).max() < 1e-5  # torch runs float32
    again = ExportedActor.from_bytes(actor.to_bytes())
    assert again.input_keys == keys and np.array_equal(again.act(again.actor_input(obs)), exported)
    with pytest.raises(ValueError, match="no key"):
        actor.actor_input({PRIVILEGED_KEY: obs[PRIVILEGED_KEY]})


def test_policy_argument():
    assert policy_argument("MlpPolicy") == "MlpPolicy"
    assert policy_argument("agents.rl.asymmetric.AsymmetricActorCriticPolicy") is AsymmetricActorCriticPolicy
    with pytest.raises(UserInputError, match="cannot be imported"):
        policy_argument("agents.rl.asymmetric.NoSuchPolicy")
    with pytest.raises(UserInputError, match="not an SB3 policy class"):
        policy_argument("agents.rl.asymmetric.ObservationKeyExtractor")


# ------------------------------------------------------------------------- trained end to end
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Each packaged file, shrunk (2 envs, 64 steps, 16-16 nets, 16-step episodes), trained
    by ``vibrobot train`` with an evaluation at the end (so there is a best model)."""
    from vibrobot_cli.main import main

    runs = {}
    for learner in LEARNERS:
        entry = packaged_entry(learner)
        entry.update(n_envs=2, n_timesteps=64, n_steps=32, batch_size=32, n_epochs=1)
        entry["policy_kwargs"] = "dict(net_arch=dict(pi=[16, 16], vf=[16, 16]), activation_fn=nn.Tanh)"
        entry["env_kwargs"]["config"].update(max_episode_steps=16, target={"min_hold": 4, "max_hold": 8})
        folder = tmp_path_factory.mktemp(learner)
        hp = folder / "hp.yaml"
        hp.write_text(yaml.safe_dump({ENV_ID: entry}))
        out = folder / "run"
        rc = main(
            ["train", "--algo", "ppo", "-c", str(hp), "--seed", "1", "--out", str(out), "--eval-freq", "64",
             "--eval-episodes", "2", "--checkpoint-freq", "32", "--no-progress", "--no-tensorboard"]
        )  # fmt: skip
        assert rc == 0
        runs[learner] = out
    return runs


def test_packaged_files_parse():
    for learner in LEARNERS:
        hp = load_hyperparams(f"vibrobot_{learner}")
        assert hp.env_config["observation"]["privileged"]["enabled"] is True
        assert hp.env_config["observation"]["error_integral"]["enabled"] is True
    assert (
        load_hyperparams("vibrobot_asymmetric").policy == "agents.rl.asymmetric.AsymmetricActorCriticPolicy"
    )
    assert load_hyperparams("vibrobot_privileged").policy == "MultiInputPolicy"
    assert "NOT DEPLOYABLE" in (PPO_CONFIGS / "vibrobot_privileged.yaml").read_text()


@pytest.mark.parametrize("learner", LEARNERS)
def test_saved_model_round_trip_and_benchmark_rollout(trained, learner, tmp_path):
    out = trained[learner]
    info = json.loads((out / "train_info.json").read_text())
    assert info["interrupted"] is False
    zpath = out / "best_model.zip"
    model = PPO.load(zpath, device="cpu")  # the policy class by its path
    cls = AsymmetricActorCriticPolicy if learner == "asymmetric" else MultiInputActorCriticPolicy
    assert type(model.policy) is cls
    again = PPO.load(zpath, device="cpu")
    for (name, p), (_, q) in zip(
        model.policy.state_dict().items(), again.policy.state_dict().items(), strict=True
    ):
        assert np.array_equal(p.numpy(), q.numpy()), name  # bit for bit
    meta = read_metadata(zpath)
    norm = meta["normalize"]
    assert len(norm["obs_mean"]) == 9 and len(norm["privileged_mean"]) == N_PRIVILEGED
    policy = SB3Policy.load(zpath)
    exported = ExportedActor.from_sb3(model)  # from the reloaded torch model
    assert policy.actor.input_keys == exported.input_keys
    for w, v in zip(
        policy.actor.weights + policy.actor.biases, exported.weights + exported.biases, strict=True
    ):
        assert np.array_equal(w, v)
    observation = policy.env_overrides["observation"]
    assert observation["error_integral"]["enabled"] is True
    if learner == "asymmetric":  # deployable: the suite's env without the privileged option
        assert PRIVILEGED_KEY not in observation and policy.obs_sizes == (9,)
    else:  # the teacher: the option, and rows [observation, privileged]
        assert observation[PRIVILEGED_KEY] == {"enabled": True} and policy.obs_sizes == (9 + N_PRIVILEGED,)
    # the benchmark's path: rows of the suite env with the policy's overrides; the same
    # actions as SB3's own predict on the VecNormalize'd Dict of the same state
    config = with_policy_overrides({"max_episode_steps": 6}, policy)
    core = VibroBotEngine(3, config)
    for i in range(3):
        core.reset_one(i, seed=20 + i)
    rows = core.obs.copy()
    assert rows.shape == (3, policy.obs_sizes[0])
    mine, _ = policy.predict(rows, deterministic=True)
    size = 9
    dict_obs = {OBS_KEY: rows[:, :size]}
    if learner == "privileged":
        dict_obs[PRIVILEGED_KEY] = rows[:, size:]
    else:  # the asymmetric actor needs no privileged part; give SB3 noise there
        dict_obs[PRIVILEGED_KEY] = np.random.default_rng(0).normal(size=(3, N_PRIVILEGED))
    normed = {}
    for key, stats in ((OBS_KEY, "obs"), (PRIVILEGED_KEY, "privileged")):
        mean, var = np.array(norm[f"{stats}_mean"]), np.array(norm[f"{stats}_var"])
        normed[key] = np.clip(
            (dict_obs[key] - mean) / np.sqrt(var + norm["epsilon"]), -norm["clip_obs"], norm["clip_obs"]
        ).astype(np.float32)
    theirs, _ = model.predict(normed, deterministic=True)
    assert np.abs(mine - theirs).max() < 1e-5
    ro = rollout(policy, [Episode(1.0, 5), Episode(None, 6)], {"max_episode_steps": 6})
    assert np.isfinite(ro.velocity).all() and ro.velocity.shape == (2, 6)
    # a zip without the exported actor (as saved before it existed): exported at load time,
    # the same normalisation of each part, the same actions
    bare = tmp_path / "bare.zip"
    with zipfile.ZipFile(zpath) as src, zipfile.ZipFile(bare, "w") as dst:
        for item in src.infolist():
            if item.filename != ACTOR_MEMBER:
                dst.writestr(item, src.read(item.filename))
    old = SB3Policy.load(bare)
    assert old.model is not None and old.env_overrides == policy.env_overrides
    assert np.array_equal(old.predict(rows)[0], mine)


@pytest.mark.parametrize("learner", LEARNERS)
def test_resume_restores_both_keys_normalisation(trained, learner, tmp_path):
    from agents.rl.model_files import vecnormalize_from_metadata
    from agents.rl.sb3_vec_env import make_sb3_vec_env
    from agents.rl.training import train

    first = trained[learner] / "checkpoints" / "ckpt_32_steps.zip"
    meta = read_metadata(first)
    hp = load_hyperparams(trained[learner].parent / "hp.yaml")
    venv = make_sb3_vec_env(2, hp.env_config, seed=0)
    vn = vecnormalize_from_metadata(meta, venv)
    assert np.array_equal(vn.obs_rms[OBS_KEY].mean, meta["normalize"]["obs_mean"])
    assert np.array_equal(vn.obs_rms[PRIVILEGED_KEY].var, meta["normalize"]["privileged_var"])
    assert vn.obs_rms[PRIVILEGED_KEY].count == meta["normalize"]["privileged_count"]
    venv.close()
    res = train(
        hp, tmp_path, seed=1, n_timesteps=64, resume=first, eval_freq=0, checkpoint_freq=0,
        progress_bar=False, tensorboard=False, references=False,
    )  # fmt: skip
    assert res.num_timesteps >= 64 and not res.interrupted  # whole rollouts of 2 x 32 steps
    assert json.loads((tmp_path / "train_info.json").read_text())["resumed_at"] == 32
