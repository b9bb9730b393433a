"""Recurrent PPO (sb3-contrib's RecurrentPPO, the zoo's ``ppo_lstm``; issue 22, item 2):
the algorithm table and the packaged file, training, checkpoint and resume, the exported LSTM
actor against torch's LSTM, the state carried per episode by SB3Policy and the benchmark's
rollout, and the sweep's ``algo: ppo_lstm``."""

from __future__ import annotations

import copy
import csv
import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("sb3_contrib")

import vibrobot_env  # noqa: F401  (registers the env)
from agents.evaluation.metrics import tracking_metrics
from agents.evaluation.rollout import Episode, rollout
from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.algorithms import algorithm, algorithm_class
from agents.rl.exported_actor import RECURRENT_ACTOR_FORMAT, ExportedActor
from agents.rl.hyperparams import algorithm_of_file, load_hyperparams, parse_hyperparams
from agents.rl.model_files import read_metadata
from agents.rl.policy import SB3Policy
from agents.rl.training import train
from tests.tiny_training import tiny_ppo
from vibrobot_env.config import make_config
from vibrobot_env.files import deep_merge

ENV_ID = "vibrobot_env/VibroBot-v1"
WIDE = {"envelope": {"rest_length": 1e6, "max_stretch": 1e6}}  # no episode ends at it
#: tiny recurrent settings: the tiny PPO ones with an 8-unit LSTM
TINY_LSTM = "dict(lstm_hidden_size=8, net_arch=dict(pi=[16], vf=[16]), activation_fn=nn.Tanh)"


def tiny_lstm() -> dict:
    entry = tiny_ppo(policy="MlpLstmPolicy", policy_kwargs=TINY_LSTM)
    entry["env_kwargs"]["config"].update(copy.deepcopy(WIDE))
    return entry


def run(hp, out, **kw):
    kw = {
        "seed": 1,
        "n_timesteps": 128,
        "eval_freq": 128,
        "n_eval_episodes": 4,
        "checkpoint_freq": 128,
        "progress_bar": False,
        "tensorboard": False,
        "references": False,
        **kw,
    }
    return train(hp, out, **kw)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny ppo_lstm run: (hyperparameters, run folder)."""
    hp = parse_hyperparams(tiny_lstm(), algo="ppo_lstm")
    out = tmp_path_factory.mktemp("lstm") / "run"
    res = run(hp, out)
    assert res.num_timesteps == 128 and not res.interrupted
    return hp, out


# ------------------------------------------------------------------ the algorithm and its file
def test_ppo_lstm_is_the_zoo_name_of_recurrent_ppo():
    from sb3_contrib import RecurrentPPO

    spec = algorithm("ppo_lstm")
    assert algorithm_class("ppo_lstm") is RecurrentPPO
    assert algorithm("RecurrentPPO") is spec  # the class name a model's metadata records
    assert not spec.off_policy and spec.recurrent and not algorithm("ppo").recurrent
    rl_zoo3_utils = pytest.importorskip("rl_zoo3.utils")
    assert rl_zoo3_utils.ALGOS["ppo_lstm"] is RecurrentPPO  # the zoo's own table


def test_packaged_file_is_ppo_with_memory_plus_an_lstm():
    hp = load_hyperparams("vibrobot", algo="ppo_lstm")
    memory = load_hyperparams("vibrobot_memory")
    assert hp.algo == "ppo_lstm" and hp.policy == "MlpLstmPolicy"
    assert hp.source.replace("\\", "/").endswith("configs/ppo_lstm/vibrobot.yaml")
    assert algorithm_of_file(hp.source) == "ppo_lstm"
    assert hp.env_config == memory.env_config
    assert hp.normalize == memory.normalize and hp.n_envs == memory.n_envs
    same = {k: v for k, v in memory.raw.items() if k not in ("policy", "policy_kwargs", "env_kwargs")}
    assert {k: hp.raw[k] for k in same} == same
    assert hp.algo_kwargs["policy_kwargs"]["lstm_hidden_size"] == 64
    assert hp.algo_kwargs["policy_kwargs"]["n_lstm_layers"] == 1


# ------------------------------------------------------------------ training, reload, resume
def test_training_saves_a_recurrent_model_with_its_exported_lstm(trained):
    _, out = trained
    for name in ("best_model.zip", "final_model.zip", "checkpoints/ckpt_128_steps.zip"):
        assert (out / name).is_file(), name
    meta = read_metadata(out / "final_model.zip")
    assert meta["algorithm"] == "RecurrentPPO"
    actor = ExportedActor.from_model_zip(out / "final_model.zip")
    assert actor is not None and actor.recurrent and actor.state_size == 16
    policy = SB3Policy.load(out / "final_model.zip")
    assert policy.name == "ppo_lstm" and policy.state_size == 16


def test_reloaded_model_reproduces_the_logged_validation_error(trained):
    """The evaluation at step 128 re-measured with the benchmark's rollout on the same
    held-out episodes, for the checkpoint written in the same call: equal only if the
    callback and the rollout both carry the LSTM state through the episode."""
    hp, out = trained
    rows = list(csv.DictReader(open(out / "eval_log.csv")))
    assert int(rows[-1]["timesteps"]) == 128
    policy = SB3Policy.load(out / "checkpoints" / "ckpt_128_steps.zip")
    config = make_config(deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}}))
    ro = rollout(policy, [Episode(None, EVAL_SEED + i) for i in range(4)], config)
    metrics = tracking_metrics(ro)
    assert metrics["collisions"].sum() == 0
    logged = float(rows[-1]["mean_abs_error"])
    assert logged == pytest.approx(float(metrics["mean_abs_error"].mean()), rel=1e-5, abs=1e-6)
    # and a policy that forgets its state every step measures something else
    forgetful = SB3Policy.load(out / "checkpoints" / "ckpt_128_steps.zip")
    forgetful.predict = lambda obs, state=None, episode_start=None, deterministic=True: SB3Policy.predict(
        forgetful, obs, None, None, deterministic
    )
    other = tracking_metrics(rollout(forgetful, [Episode(None, EVAL_SEED + i) for i in range(4)], config))
    assert float(other["mean_abs_error"].mean()) != pytest.approx(logged, rel=1e-5, abs=1e-6)


def test_a_recurrent_residual_reloads_as_the_policy_the_validation_measured(tmp_path):
    """A tiny ppo_lstm residual on the feedback controller: the reloaded ResidualPolicy
    carries the feedback controller's state and the LSTM's, and its rollout reproduces the
    logged validation error."""
    from agents.rl.residual import ResidualPolicy

    entry = tiny_lstm()
    entry["vec_env_wrapper"] = [{"agents.rl.residual.ResidualVecEnv": {"scale": 0.75}}]
    hp = parse_hyperparams(entry, algo="ppo_lstm")
    run(hp, tmp_path / "run", eval_freq=64, n_eval_episodes=3, checkpoint_freq=0)
    policy = SB3Policy.load(tmp_path / "run" / "best_model.zip")
    assert isinstance(policy, ResidualPolicy) and policy.name == "ppo_lstm_residual"
    assert policy.state_size == policy.base.state_size + 16
    rows = list(csv.DictReader(open(tmp_path / "run" / "eval_log.csv")))
    logged = min(float(r["mean_abs_error"]) for r in rows)
    config = make_config(deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}}))
    ro = rollout(policy, [Episode(None, EVAL_SEED + i) for i in range(3)], config)
    assert float(tracking_metrics(ro)["mean_abs_error"].mean()) == pytest.approx(logged, rel=1e-5, abs=1e-6)


def test_resume_continues_the_recurrent_run(trained, tmp_path):
    hp, out = trained
    res = run(hp, tmp_path / "resumed", n_timesteps=256, resume=out / "checkpoints" / "ckpt_128_steps.zip")
    assert res.num_timesteps == 256
    rows = list(csv.DictReader(open(tmp_path / "resumed" / "eval_log.csv")))
    assert [int(r["timesteps"]) for r in rows][-1] == 256
    assert read_metadata(res.model_path)["algorithm"] == "RecurrentPPO"


def test_vibrobot_train_cli_trains_ppo_lstm(tmp_path):
    import yaml

    from vibrobot_cli.main import main

    folder = tmp_path / "ppo_lstm"  # the algorithm from the file's folder, as rl-zoo's layout
    folder.mkdir()
    (folder / "tiny.yaml").write_text(yaml.safe_dump({ENV_ID: {**tiny_lstm(), "n_timesteps": 64}}))
    argv = ["train", "-c", str(folder / "tiny.yaml"), "--out", str(tmp_path / "run"), "--eval-freq", "0"]
    assert main([*argv, "--checkpoint-freq", "0", "--no-progress", "--no-tensorboard"]) == 0
    assert read_metadata(tmp_path / "run" / "final_model.zip")["algorithm"] == "RecurrentPPO"


def test_unknown_algorithm_is_a_clear_error(tmp_path, capsys):
    from vibrobot_cli.main import main

    with pytest.raises(ValueError, match=r"unknown algorithm 'ppo_lstmm'.*'ppo_lstm'"):
        algorithm("ppo_lstmm")
    rc = main(["train", "--algo", "ppo_lstmm", "--out", str(tmp_path / "run"), "--no-progress"])
    assert rc != 0
    assert "ppo_lstmm" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------ the exported LSTM actor
def random_recurrent_model(seed: int = 0):
    """A RecurrentPPO on the tiny env with every parameter redrawn (std 0.5), so that the
    gates are far from their initial values and the state matters."""
    import torch
    from sb3_contrib import RecurrentPPO

    from agents.rl.sb3_vec_env import make_sb3_vec_env

    env = make_sb3_vec_env(2, {"max_episode_steps": 16}, seed=0)
    model = RecurrentPPO("MlpLstmPolicy", env, seed=seed, n_steps=16, batch_size=16, policy_kwargs={
        "lstm_hidden_size": 8, "net_arch": {"pi": [16], "vf": [16]}, "activation_fn": torch.nn.Tanh,
    })  # fmt: skip
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(0.5 * torch.randn(p.shape, generator=gen))
    env.close()
    return model


def torch_reference(model, obs, starts):
    """torch's deterministic actions in float64 on the sequence ``obs`` (T, N, d): the
    policy's own LSTM sequence code (sb3-contrib's ``_process_sequence``, which zeroes the
    state where ``starts`` is True), MLP and action net, the Gaussian mean clipped to [-1, 1]."""
    import torch

    policy = copy.deepcopy(model.policy).double()
    n, hidden = obs.shape[1], policy.lstm_actor.hidden_size
    state = (torch.zeros(1, n, hidden, dtype=torch.float64), torch.zeros(1, n, hidden, dtype=torch.float64))
    out = []
    with torch.no_grad():
        for k in range(obs.shape[0]):
            x = torch.as_tensor(obs[k], dtype=torch.float64)
            latent, state = policy._process_sequence(
                x, state, torch.as_tensor(starts[k], dtype=torch.float64), policy.lstm_actor
            )
            mean = policy.action_net(policy.mlp_extractor.forward_actor(latent))
            out.append(mean.clamp(-1.0, 1.0).numpy())
    return np.array(out)


def sequence(t_steps=40, n=3, d=8, seed=0):
    """Observations (T, N, d) and episode starts (T, N): all at step 0, copy 1 again at
    step 17 and the last copy at step 29 (resets in the middle of the sequence)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(0.0, 1.5, size=(t_steps, n, d)).astype(np.float32)
    starts = np.zeros((t_steps, n), dtype=bool)
    starts[0] = True
    starts[17, 1] = True
    starts[29, n - 1] = True
    return obs, starts


def run_exported(actor, obs, starts):
    state, out = None, []
    for k in range(obs.shape[0]):
        if state is not None:
            state[starts[k]] = 0.0
        actions, state = actor.step(obs[k], state)
        out.append(actions)
    return np.array(out)


def test_exported_lstm_actor_equals_torch_over_a_sequence_with_a_reset():
    model = random_recurrent_model()
    actor = ExportedActor.from_sb3(model)
    assert actor.recurrent and actor.input_size == 8 and actor.state_size == 16
    obs, starts = sequence()
    ours = run_exported(actor, obs, starts)
    reference = torch_reference(model, obs, starts)
    assert np.mean(np.abs(reference) < 1.0) > 0.5  # most actions not clipped: the comparison bites
    assert np.max(np.abs(ours - reference)) < 1e-6
    # torch's float32 predict (SB3's API, its own state handling) agrees to float32 precision
    state, predicted = None, []
    for k in range(obs.shape[0]):
        actions, state = model.predict(obs[k], state=state, episode_start=starts[k], deterministic=True)
        predicted.append(actions)
    assert np.max(np.abs(np.array(predicted) - ours)) < 1e-4
    # the reset matters: without it copy 1's actions after step 17 differ
    no_reset = starts.copy()
    no_reset[17, 1] = False
    assert np.max(np.abs(run_exported(actor, obs, no_reset)[17:, 1] - ours[17:, 1])) > 1e-3


def test_evaluation_callback_predictor_resets_the_state_where_an_episode_starts():
    """The callback's predictor (what ``eval_log.csv`` measures) on a sequence with resets,
    against torch: an env copy of SB3's ``evaluate_policy`` can start a second episode."""
    from agents.rl.callbacks import ExportedPredictor

    model = random_recurrent_model(seed=1)
    predictor = ExportedPredictor(model)
    obs, starts = sequence(seed=1)
    state, ours = None, []
    for k in range(obs.shape[0]):
        actions, state = predictor.predict(obs[k], state=state, episode_start=starts[k], deterministic=True)
        ours.append(actions)
    assert np.max(np.abs(np.array(ours) - torch_reference(model, obs, starts))) < 1e-6


def test_exported_lstm_actor_file_round_trip():
    model = random_recurrent_model(seed=3)
    actor = ExportedActor.from_sb3(model)
    data = actor.to_bytes()
    back = ExportedActor.from_bytes(data)
    obs, starts = sequence(seed=3)
    assert np.array_equal(run_exported(back, obs, starts), run_exported(actor, obs, starts))
    with np.load(io.BytesIO(data)) as z:
        assert str(z["format"]) == RECURRENT_ACTOR_FORMAT


def test_exported_lstm_actor_refuses_bad_input():
    actor = ExportedActor.from_sb3(random_recurrent_model())
    with pytest.raises(ValueError, match="needs its state"):
        actor.act(np.zeros((1, 8)))
    with pytest.raises(ValueError, match=r"state must have shape \(2, 16\), got \(2, 8\)"):
        actor.step(np.zeros((2, 8)), np.zeros((2, 8)))
    w_ih, w_hh, b_ih, b_hh = actor.lstm
    with pytest.raises(ValueError, match="inconsistent shapes"):
        ExportedActor(actor.weights, actor.biases, "tanh", "clip", (), (w_ih, w_hh, b_ih[:-1], b_hh))
    with pytest.raises(ValueError, match="does not feed the first layer"):
        ExportedActor(
            actor.weights, actor.biases, "tanh", "clip", (), (w_ih[:16], w_hh[:16, :4], b_ih[:16], b_hh[:16])
        )
    bad = w_hh.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        ExportedActor(actor.weights, actor.biases, "tanh", "clip", (), (w_ih, bad, b_ih, b_hh))


def test_a_multi_layer_lstm_is_not_exported():
    import torch
    from sb3_contrib import RecurrentPPO

    from agents.rl.sb3_vec_env import make_sb3_vec_env

    env = make_sb3_vec_env(2, {"max_episode_steps": 16}, seed=0)
    model = RecurrentPPO("MlpLstmPolicy", env, n_steps=16, batch_size=16, policy_kwargs={
        "lstm_hidden_size": 4, "n_lstm_layers": 2, "activation_fn": torch.nn.Tanh,
    })  # fmt: skip
    env.close()
    with pytest.raises(ValueError, match="num_layers=2"):
        ExportedActor.from_sb3(model)


# ------------------------------------------------------------------ the state is per episode
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), reset_at=st.integers(1, 11))
def test_a_reset_starts_the_episode_afresh(seed, reset_at):
    """Invariant: after an episode start, the actions are those of a fresh run on the same
    observations, whatever came before; each row is its own episode."""
    rng = np.random.default_rng(seed)
    hidden, d = 4, 3
    lstm = (
        rng.normal(size=(4 * hidden, d)),
        rng.normal(size=(4 * hidden, hidden)),
        rng.normal(size=4 * hidden),
        rng.normal(size=4 * hidden),
    )
    actor = ExportedActor((rng.normal(size=(2, hidden)),), (rng.normal(size=2),), "tanh", "clip", (), lstm)
    obs = rng.normal(size=(12, 2, d))
    starts = np.zeros((12, 2), dtype=bool)
    starts[0] = True
    starts[reset_at, 0] = True
    both = run_exported(actor, obs, starts)
    fresh_starts = np.zeros((12 - reset_at, 1), dtype=bool)
    fresh_starts[0] = True
    fresh = run_exported(actor, obs[reset_at:, :1], fresh_starts)
    assert np.array_equal(both[reset_at:, 0], fresh[:, 0])
    alone = run_exported(actor, obs[:, 1:], starts[:, 1:])
    assert np.array_equal(both[:, 1], alone[:, 0])


def test_two_episodes_in_a_batch_act_as_each_alone(trained):
    """SB3Policy through the benchmark's rollout: two episodes in one batch give the same
    commands, bit for bit, as each run alone (the state is per episode, zero at its start)."""
    hp, out = trained
    policy = SB3Policy.load(out / "final_model.zip")
    episodes = [Episode(0.6, seed=11), Episode([(0, -0.4), (6, 0.8)], seed=12)]
    config = make_config(hp.env_config)
    both = rollout(policy, episodes, config)
    for i, ep in enumerate(episodes):
        alone = rollout(policy, [ep], config)
        assert np.array_equal(both.phase_command[i], alone.phase_command[0])
        assert np.array_equal(both.sign[i], alone.sign[0])
        assert np.array_equal(both.velocity[i], alone.velocity[0])
    # and the two episodes' commands differ (the test would pass for a constant policy otherwise)
    assert not np.array_equal(both.phase_command[0], both.phase_command[1])


def test_policy_predict_threads_and_resets_the_state(trained):
    _, out = trained
    policy = SB3Policy.load(out / "final_model.zip")
    obs, starts = sequence(t_steps=40, n=2, d=8, seed=5)  # copy 1 starts again at step 17
    obs = np.abs(obs).astype(np.float64) * 0.3
    state, batched = None, []
    for k in range(obs.shape[0]):
        actions, state = policy.predict(obs[k], state=state, episode_start=starts[k])
        batched.append(actions)
        assert state.shape == (2, policy.state_size)
    for i in range(2):
        state, single = None, []
        for k in range(obs.shape[0]):
            actions, state = policy.predict(obs[k, i], state=state, episode_start=starts[k, i])
            single.append(actions)
        assert np.array_equal(np.array(single), np.array(batched)[:, i])
    # sampling runs through RecurrentPPO with the same state layout
    actions, state = policy.predict(obs[0], state=None, episode_start=starts[0], deterministic=False)
    assert actions.shape == (2, 2) and state.shape == (2, policy.state_size)
    assert np.all(np.abs(actions) <= 1.0)


# ------------------------------------------------------------------ the sweep
def test_sweep_takes_algo_ppo_lstm(tmp_path):
    from agents.distributed.sweep_spec import parse_sweep

    data = {
        "name": "lstm",
        "algorithms": {
            "lstm": {"algo": "ppo_lstm", "hyperparams": "vibrobot", "seeds": 2, "n_timesteps": 4096},
            "lstm_tiny": {"algo": "ppo_lstm", "hyperparams": {**tiny_lstm()}, "seeds": [3]},
            "memory": {"hyperparams": "vibrobot_memory", "seeds": 1},
        },
        "benchmark": {"suite": "quick"},
    }
    spec = parse_sweep(data, tmp_path, name="lstm")
    assert spec.algo_of("lstm") == "ppo_lstm" and spec.algo_of("memory") == "ppo"
    hp = spec.hyperparams_for({}, next(iter(spec.env_configs)), "lstm")
    assert hp.algo == "ppo_lstm" and hp.policy == "MlpLstmPolicy" and hp.n_timesteps == 4096
    assert hp.source.replace("\\", "/").endswith("configs/ppo_lstm/vibrobot.yaml")
    assert hp.env_config == load_hyperparams("vibrobot_memory").env_config
    tiny = spec.hyperparams_for({}, next(iter(spec.env_configs)), "lstm_tiny")
    assert tiny.algo == "ppo_lstm" and tiny.algo_kwargs["policy_kwargs"]["lstm_hidden_size"] == 8
    assert [r for r in spec.runs() if r["algorithm"] == "lstm"] == [
        {"algorithm": "lstm", "seed": 0},
        {"algorithm": "lstm", "seed": 1},
    ]
    bad = copy.deepcopy(data)
    bad["algorithms"]["lstm"]["algo"] = "lstm"
    with pytest.raises(ValueError, match=r"algorithms\.lstm.*unknown algorithm 'lstm'"):
        parse_sweep(bad, tmp_path, name="lstm")
