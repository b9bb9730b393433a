"""Training never loses a user's work, and loading a model reads no pickle (issue 13, items
5-7 and 15)."""

from __future__ import annotations

import csv
import json
import os
import pickle
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from conftest import ROOT

from agents.rl.hyperparams import parse_hyperparams
from agents.rl.model_files import META_NAME, read_metadata, vecnormalize_path
from agents.rl.policy import SB3Policy
from agents.rl.training import train
from tests.tiny_training import Trap, tiny_ppo

ENV_ID = "vibrobot_env/VibroBot-v1"
TINY = tiny_ppo()
QUIET = {"progress_bar": False, "tensorboard": False, "references": False, "n_eval_episodes": 2}


def tiny(**changes):
    return parse_hyperparams({**TINY, **changes})


def run(out, hp=None, **kw):
    kw = {"seed": 3, "eval_freq": 0, "checkpoint_freq": 0, **QUIET, **kw}
    return train(hp or tiny(), out, **kw)


def rewrite_meta(path: Path, **changes) -> None:
    """Change entries of a saved model's vibrobot metadata in place."""
    tmp = path.with_name(path.name + ".rewrite")
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(tmp, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == META_NAME:
                data = json.dumps({**json.loads(data), **changes}).encode()
            dst.writestr(item, data)
    tmp.replace(path)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished tiny run with VecNormalize (128 timesteps, no evaluation)."""
    return run(tmp_path_factory.mktemp("run"))


# --------------------------------------------------------------------- item 15: no pickles
def test_loading_or_resuming_a_model_never_unpickles_the_file_beside_it(finished, tmp_path):
    marker = tmp_path / "pwned"
    trap = pickle.dumps(Trap(marker))
    pickle.loads(trap).close()  # the trap works: unpickling runs code
    assert marker.exists()
    marker.unlink()
    model = tmp_path / "model.zip"
    model.write_bytes(finished.model_path.read_bytes())
    vecnormalize_path(model).write_bytes(trap)
    pol = SB3Policy.load(model)
    assert not marker.exists()
    ref = SB3Policy.load(finished.model_path)
    np.testing.assert_array_equal(pol.obs_mean, ref.obs_mean)
    obs = np.full((3, 8), 0.3, dtype=np.float32)
    np.testing.assert_array_equal(pol.predict(obs)[0], ref.predict(obs)[0])
    # resuming training from it reads the statistics from the metadata too
    res = run(tmp_path / "resumed", resume=model, n_timesteps=192)
    assert not marker.exists() and res.num_timesteps == 192


# --------------------------------------------------------------------- item 5: --out
def test_nonempty_out_is_refused_unless_resume_or_overwrite(tmp_path):
    from vibrobot_cli.main import main

    out = tmp_path / "run"
    first = run(out, eval_freq=64)
    first.info["eval_timesteps"] = [int(r["timesteps"]) for r in csv.DictReader(open(out / "eval_log.csv"))]
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(ValueError, match="not empty.*--overwrite"):
        run(out, eval_freq=64, seed=4)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    hp = tmp_path / "hp.yaml"
    import yaml

    hp.write_text(yaml.safe_dump({ENV_ID: TINY}))
    args = [
        "train",
        "-c",
        str(hp),
        "--out",
        str(out),
        "--eval-freq",
        "0",
        "--checkpoint-freq",
        "0",
        "--no-progress",
        "--no-tensorboard",
    ]
    assert main(args) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    (out / "notes.txt").write_text("mine")
    res = run(out, eval_freq=64, seed=4, overwrite=True)
    rows = list(csv.DictReader(open(out / "eval_log.csv")))  # not appended to the old
    assert [int(r["timesteps"]) for r in rows] == first.info["eval_timesteps"]
    assert (out / "final_model.zip").read_bytes() != before["final_model.zip"]
    assert (out / "notes.txt").read_text() == "mine"  # only the run's files go
    assert res.num_timesteps == 128


# --------------------------------------------------------------------- item 6: --resume
def test_resume_keeps_best_model_evaluation_history_and_wall_time(tmp_path):
    out = tmp_path / "run"
    first = run(out, eval_freq=64)
    evals = np.load(out / "eval" / "evaluations.npz")["timesteps"].tolist()
    assert evals and (out / "best_model.zip").exists()
    # make the recorded best unbeatable (v1 rewards are at most |target| / v_top per step, far
    # below 1e9 per episode): no later evaluation may replace it
    rewrite_meta(out / "best_model.zip", best_mean_reward=1e9)
    best = (out / "best_model.zip").read_bytes()
    rows_before = list(csv.DictReader(open(out / "eval_log.csv")))
    res = run(out, eval_freq=64, resume=out / "final_model.zip", n_timesteps=256)
    assert res.num_timesteps == 256
    assert (out / "best_model.zip").read_bytes() == best
    after = np.load(out / "eval" / "evaluations.npz")
    assert after["timesteps"].tolist()[: len(evals)] == evals
    assert len(after["timesteps"]) > len(evals) and after["results"].shape[1] == 2
    rows = list(csv.DictReader(open(out / "eval_log.csv")))
    assert rows[: len(rows_before)] == rows_before and len(rows) > len(rows_before)
    walls = [float(r["wall_time_s"]) for r in rows]
    assert walls == sorted(walls)
    assert res.info["total_wall_time_s"] >= first.info["total_wall_time_s"]
    assert res.info["session_wall_time_s"] < res.info["total_wall_time_s"]
    assert read_metadata(res.model_path)["wall_time_s"] >= first.info["total_wall_time_s"]


# --------------------------------------------------------------------- item 7: refusals
def test_resume_refuses_settings_that_contradict_the_checkpoint(finished, tmp_path):
    ckpt = finished.model_path
    raw = {k: v for k, v in TINY.items() if k != "normalize"}
    with pytest.raises(ValueError, match="normalize: the checkpoint was trained with VecNormalize"):
        run(tmp_path / "a", hp=parse_hyperparams(raw), resume=ckpt, n_timesteps=256)
    other_env = {
        **TINY,
        "env_kwargs": {"config": {"max_episode_steps": 20, "target": {"min_hold": 4, "max_hold": 8}}},
    }
    with pytest.raises(ValueError, match="env_kwargs.config.max_episode_steps"):
        run(tmp_path / "b", hp=parse_hyperparams(other_env), resume=ckpt, n_timesteps=256)
    with pytest.raises(ValueError, match="learning_rate"):
        run(tmp_path / "c", hp=tiny(learning_rate="lin_1e-3"), resume=ckpt, n_timesteps=256)
    with pytest.raises(ValueError, match="already has 128 timesteps"):
        run(tmp_path / "d", resume=ckpt, n_timesteps=128)
    assert not any((tmp_path / x).exists() for x in "abcd")  # refused before writing


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"n_timesteps": 0}, "timesteps must be >= 1"),
        ({"n_timesteps": -64}, "timesteps must be >= 1"),
        ({"eval_freq": -1}, "eval_freq must be >= 0"),
        ({"checkpoint_freq": -10}, "checkpoint_freq must be >= 0"),
    ],
)
def test_bad_budget_or_frequency_is_refused(tmp_path, kw, match):
    with pytest.raises(ValueError, match=match):
        run(tmp_path / "run", **kw)
    assert not (tmp_path / "run").exists()


def test_cli_refuses_zero_timesteps_and_negative_frequencies(tmp_path):
    import yaml

    from vibrobot_cli.main import main

    hp = tmp_path / "hp.yaml"
    hp.write_text(yaml.safe_dump({ENV_ID: TINY}))
    base = ["train", "-c", str(hp), "--out", str(tmp_path / "run"), "--no-progress", "--no-tensorboard"]
    for extra in (
        ["--timesteps", "0"],
        ["--timesteps", "-5"],
        ["--eval-freq", "-1"],
        ["--checkpoint-freq", "-100"],
    ):
        with pytest.raises(SystemExit) as exit_:  # argparse's usage error
            main(base + extra)
        assert exit_.value.code == 2, extra
    assert not (tmp_path / "run").exists()


SIGTERM_SCRIPT = """
import os, signal, sys
from stable_baselines3.common.callbacks import BaseCallback
import agents.rl.training as training
from vibrobot_cli.main import main

class TermAfter(BaseCallback):
    def _on_step(self):
        if self.num_timesteps >= 40:
            os.kill(os.getpid(), signal.SIGTERM)
        return True

real = training.train
training.train = lambda *a, **kw: real(*a, **{**kw, "extra_callbacks": [TermAfter()]})
sys.exit(main(["train", "-c", "hp.yaml", "--out", "run", "--timesteps", "1e5",
               "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress",
               "--no-tensorboard"]))
"""


def test_sigterm_saves_like_ctrl_c(tmp_path):
    import yaml

    (tmp_path / "hp.yaml").write_text(yaml.safe_dump({ENV_ID: TINY}))
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
    }
    res = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(SIGTERM_SCRIPT)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert res.returncode == 130, res.stderr[-2000:]
    saved = tmp_path / "run" / "interrupted.zip"
    assert saved.exists() and read_metadata(saved)["num_timesteps"] < 1000
    assert json.loads((tmp_path / "run" / "train_info.json").read_text())["interrupted"]
