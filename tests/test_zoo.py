"""rl-baselines3-zoo interoperability: the committed zoo files train unchanged in rl-zoo3 and
``rl_zoo3.enjoy`` loads the result (issue 13, item 1); ``vibrobot train`` reads
``env_kwargs`` the way the zoo passes them to ``gym.make``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest
import yaml

import vibrobot_env  # noqa: F401  (registers the env)

pytest.importorskip("stable_baselines3")

from conftest import ROOT

from agents.rl.hyperparams import UNSUPPORTED_ZOO_KEYS, load_hyperparams, parse_hyperparams

ENV_ID = "vibrobot_env/VibroBot-v1"
#: (algorithm, file) of every committed zoo file: configs/<algo>/*.yaml
ZOO_FILES = [
    (algo, path)
    for algo in ("ppo", "ppo_lstm", "sac", "td3", "tqc")
    for path in sorted((ROOT / "configs" / algo).glob("*.yaml"))
]
#: the command-line budget shrink per algorithm (`-params`), as a user would write it
TINY_PARAMS = {
    "ppo": ["n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"],
    "ppo_lstm": ["n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1"],
    "sac": ["n_envs:2", "learning_starts:32", "batch_size:32", "buffer_size:1000"],
}
#: what rl-zoo3 (exp_manager._preprocess_hyperparams) takes out of an entry before the rest
#: goes to the PPO constructor
ZOO_READS = {
    "n_envs",
    "n_timesteps",
    "normalize",
    "policy_kwargs",
    "env_kwargs",
    "frame_stack",
    "env_wrapper",
    "vec_env_wrapper",
    "callback",
    "monitor_kwargs",
}


def zoo_entry(path: Path) -> dict:
    return yaml.safe_load(path.read_text())[ENV_ID]


@pytest.mark.parametrize("algo,path", ZOO_FILES, ids=[f"{a}-{p.stem}" for a, p in ZOO_FILES])
def test_zoo_file_env_kwargs_make_the_env_as_vibrobot_train_does(algo, path):
    """rl-zoo calls gym.make(ENV_ID, **env_kwargs): it must build the env config that
    vibrobot train trains on."""
    entry = zoo_entry(path)
    env = gym.make(ENV_ID, **(entry.get("env_kwargs") or {}))
    try:
        assert env.unwrapped.config == load_hyperparams(path).env_config
    finally:
        env.close()
    # only keys the zoo understands (the others would reach the algorithm's constructor)
    import inspect

    from agents.rl.algorithms import algorithm_class

    algo_args = set(inspect.signature(algorithm_class(algo).__init__).parameters)
    assert set(entry) <= ZOO_READS | algo_args | {"policy"}
    assert not set(entry) & set(UNSUPPORTED_ZOO_KEYS)


def test_env_kwargs_config_is_read_like_gym_make():
    tiny = {"n_envs": 1, "n_timesteps": 64, "policy": "MlpPolicy"}
    hp = parse_hyperparams({**tiny, "env_kwargs": {"config": "domain_randomized"}})
    assert hp.env_config == gym.make(ENV_ID, config="domain_randomized").unwrapped.config
    assert hp.env_config["domain_randomization"]["eps"] is not None
    with pytest.raises(ValueError, match=r"config_file is no longer read.*config: one_period"):
        parse_hyperparams({**tiny, "env_kwargs": {"config_file": "one_period"}})
    with pytest.raises(ValueError, match="may only hold 'config'"):
        parse_hyperparams({**tiny, "env_kwargs": {"colour": 1}})
    with pytest.raises(ValueError, match="normalize_kwargs"):
        parse_hyperparams({**tiny, "normalize": True, "normalize_kwargs": {"norm_reward": False}})


def run_zoo(module: str, args: list[str], cwd: Path, algo: str = "ppo") -> subprocess.CompletedProcess:
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
    }
    cmd = [
        sys.executable,
        "-m",
        module,
        "--algo",
        algo,
        "--env",
        ENV_ID,
        "--gym-packages",
        "vibrobot_env",
        *args,
    ]
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res


#: The files rl-zoo trains in the default run: the residual PPO file (it also exercises the
#: zoo's vec_env_wrapper and the error-integral observation) and SAC; the other PPO files
#: differ from it only in env_kwargs, which the test above checks for every file.  The
#: recurrent PPO file (the zoo's ppo_lstm) trains with ``-m slow`` (40-50 s of a worker, which
#: the default suite's 5-minute budget cannot take); its env_kwargs are checked above and its
#: policy end to end in tests/test_recurrent.py.
ZOO_DEFAULT_RUN = {("ppo", "vibrobot_residual"), ("sac", "vibrobot")}


@pytest.mark.parametrize(
    "algo,path",
    [
        pytest.param(a, p, marks=() if (a, p.stem) in ZOO_DEFAULT_RUN else pytest.mark.slow)
        for a, p in ZOO_FILES
    ],
    ids=[f"{a}-{p.stem}" for a, p in ZOO_FILES],
)
def test_zoo_trains_the_committed_file_and_enjoy_loads_it(algo, path, tmp_path):
    """`python -m rl_zoo3.train ... -conf <file>` with the file unchanged (only the budget
    shrunk on the command line, as a user would), then `python -m rl_zoo3.enjoy` (every file
    with ``-m slow``)."""
    pytest.importorskip("rl_zoo3")
    before = sorted(p.name for p in ROOT.iterdir())
    run_zoo(
        "rl_zoo3.train",
        [
            "-conf",
            str(path),
            "-f",
            "logs",
            "--seed",
            "0",
            "-n",
            "128",
            "--eval-freq",
            "-1",
            "--device",
            "cpu",
            "-params",
            *TINY_PARAMS[algo],
        ],
        tmp_path,
        algo,
    )
    run_dir = tmp_path / "logs" / algo / "vibrobot_env-VibroBot-v1_1"
    assert (run_dir / "vibrobot_env-VibroBot-v1.zip").is_file()
    saved = yaml.unsafe_load((run_dir / "vibrobot_env-VibroBot-v1" / "config.yml").read_text())
    assert dict(saved)["env_kwargs"] == zoo_entry(path)["env_kwargs"]
    res = run_zoo(
        "rl_zoo3.enjoy",
        ["-f", "logs", "--exp-id", "1", "-n", "40", "--no-render", "--deterministic", "--device", "cpu"],
        tmp_path,
        algo,
    )
    assert "Loading running average" in res.stdout  # its VecNormalize statistics
    assert sorted(p.name for p in ROOT.iterdir()) == before  # nothing written into the repo
