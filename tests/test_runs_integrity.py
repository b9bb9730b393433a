"""A training run's files stay its own and whole (issue 20, items 6-11): model metadata is
validated, a run folder is locked, a resume never discards later work without --overwrite,
bad numbers are usage errors, the replay buffer is stored without pickle, and the command
prints what it does only once its arguments are accepted."""

from __future__ import annotations

import csv
import json
import pickle
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import filelock
import numpy as np
import pytest
import yaml

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.callbacks import BaseCallback

from agents.rl.hyperparams import load_hyperparams, parse_hyperparams
from agents.rl.model_files import META_NAME, load_model, read_metadata, replay_buffer_path
from agents.rl.run_folder import LOCK_NAME
from agents.rl.training import train
from tests.tiny_training import Trap, tiny_ppo, tiny_sac
from vibrobot_cli.main import main

ENV_ID = "vibrobot_env/VibroBot-v1"
QUIET = {"progress_bar": False, "tensorboard": False, "references": False, "n_eval_episodes": 2}
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def run(out, hp=None, **kw):
    kw = {"seed": 3, "eval_freq": 0, "checkpoint_freq": 0, **QUIET, **kw}
    return train(hp or parse_hyperparams(tiny_ppo()), out, **kw)


def files_of(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (but the lock file) by relative path, with its bytes."""
    return {
        str(p.relative_to(folder)): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != LOCK_NAME
    }


def rewrite_meta(path: Path, **changes) -> None:
    tmp = path.with_name(path.name + ".rewrite")
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(tmp, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == META_NAME:
                data = json.dumps({**json.loads(data), **changes}).encode()
            dst.writestr(item, data)
    tmp.replace(path)


def hp_file(folder: Path, entry: dict) -> Path:
    path = folder / "hp.yaml"
    path.write_text(yaml.safe_dump({ENV_ID: entry}))
    return path


CLI_QUIET = ["--no-tensorboard", "--eval-episodes", "2"]


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    """A tiny PPO run to 256 timesteps, with checkpoints and evaluations every 64."""
    out = tmp_path_factory.mktemp("long") / "run"
    run(out, n_timesteps=256, checkpoint_freq=64, eval_freq=64)
    return out


# ------------------------------------------------------------------ item 6: recorded env config
def test_model_with_an_invalid_recorded_env_config_is_refused(long_run, tmp_path):
    model = tmp_path / "model.zip"
    shutil.copy(long_run / "final_model.zip", model)
    rewrite_meta(model, env_config={"bogus": 1})
    for load in (read_metadata, load_model):
        with pytest.raises(ValueError, match=r"model\.zip.*env_config.*bogus"):
            load(model)


# ------------------------------------------------------------------ item 7: one run per folder
HOLDER = """
import sys, time, filelock
lock = filelock.FileLock(sys.argv[1])
lock.acquire(timeout=10)
print("held", flush=True)
sys.stdin.read()
"""


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(HOLDER), str(out / LOCK_NAME)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ValueError, match=r"run.*in use by another"):
            run(out)
        args = ["train", "-c", str(hp_file(tmp_path, tiny_ppo())), "--out", str(out), *CLI_QUIET]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert str(out) in err and "in use" in err
        assert files_of(out) == {}  # nothing written by the refused runs
    finally:
        holder.communicate("", timeout=30)
    assert run(out).num_timesteps == 128  # free again once the holder is gone


class Crash(BaseCallback):
    def _on_step(self) -> bool:
        raise RuntimeError("boom")


class TryLock(BaseCallback):
    """Tries, during the run, to take the run folder's lock as another holder would."""

    def __init__(self, path: Path):
        super().__init__()
        self.path, self.refused = path, None

    def _on_step(self) -> bool:
        if self.refused is None:
            try:
                filelock.FileLock(self.path).acquire(timeout=0).lock.release()
                self.refused = False
            except filelock.Timeout:
                self.refused = True
        return True


def test_the_folder_lock_is_released_after_a_run_and_after_a_crash(tmp_path):
    out = tmp_path / "run"
    probe = TryLock(out / LOCK_NAME)
    run(out, extra_callbacks=[probe])
    assert probe.refused is True  # held while the run is in the folder
    lock = filelock.FileLock(out / LOCK_NAME)
    lock.acquire(timeout=0)  # free after a run
    lock.release()
    crashed = tmp_path / "crashed"
    with pytest.raises(RuntimeError, match="boom"):
        run(crashed, extra_callbacks=[Crash()])
    lock = filelock.FileLock(crashed / LOCK_NAME)
    lock.acquire(timeout=0)  # free after a crash
    lock.release()


# ------------------------------------------------------------------ item 8: resume keeps later work
def test_resume_from_an_earlier_checkpoint_refuses_to_discard_later_work(long_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(long_run, out)
    before = files_of(out)
    rows = list(csv.DictReader(open(out / "eval_log.csv")))
    assert [int(r["timesteps"]) for r in rows] == [64, 128, 192, 256]
    ckpt = out / "checkpoints" / "ckpt_64_steps.zip"
    with pytest.raises(ValueError, match=r"ckpt_256_steps\.zip.*--overwrite") as err:
        run(out, resume=ckpt, n_timesteps=256, checkpoint_freq=64, eval_freq=64)
    assert "final_model.zip" in str(err.value) and "eval_log.csv" in str(err.value)
    assert files_of(out) == before
    # the command line says the same, in one line, exit status 2
    hp = hp_file(tmp_path, tiny_ppo())
    args = ["train", "-c", str(hp), "--out", str(out), "--resume", str(ckpt), "--timesteps", "256"]
    assert main([*args, "--checkpoint-freq", "64", "--eval-freq", "64", *CLI_QUIET, "--no-progress"]) == 2
    assert files_of(out) == before
    # into a new folder it continues from the checkpoint
    res = run(tmp_path / "new", resume=ckpt, n_timesteps=128)
    assert res.num_timesteps == 128 and files_of(out) == before
    # --overwrite discards the later work: the run goes on from 64 steps
    assert main([*args, "--checkpoint-freq", "64", "--eval-freq", "64", *CLI_QUIET, "--overwrite"]) == 0
    after = list(csv.DictReader(open(out / "eval_log.csv")))
    assert [int(r["timesteps"]) for r in after] == [64, 128, 192, 256]
    assert after[0] == rows[0] and after[1:] != rows[1:]
    assert read_metadata(out / "final_model.zip")["num_timesteps"] == 256


def test_resume_from_the_last_checkpoint_of_a_run_continues_it(long_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(long_run, out)
    before = files_of(out)
    res = run(out, resume=out / "final_model.zip", n_timesteps=320, checkpoint_freq=64)
    assert res.num_timesteps == 320
    after = files_of(out)
    kept = [k for k in before if k.startswith("checkpoints/") or k == "best_model.zip"]
    assert all(after[k] == before[k] for k in kept)


def test_resume_of_another_runs_checkpoint_into_a_nonempty_folder_is_refused(long_run, tmp_path):
    other = tmp_path / "other"
    run(other)
    before = files_of(other)
    ckpt = long_run / "checkpoints" / "ckpt_128_steps.zip"
    with pytest.raises(ValueError, match=r"other.*not the folder of.*--overwrite"):
        run(other, resume=ckpt, n_timesteps=192)
    assert files_of(other) == before
    res = run(other, resume=ckpt, n_timesteps=192, overwrite=True)
    assert res.num_timesteps == 192 and (long_run / "checkpoints" / "ckpt_128_steps.zip").exists()


# ------------------------------------------------------------------ item 9: numbers, damaged zips
@pytest.mark.parametrize(
    "option, value",
    [
        ("--timesteps", "inf"),
        ("--timesteps", "nan"),
        ("--timesteps", "-inf"),
        ("--timesteps", "1e400"),
        ("--checkpoint-freq", "inf"),
        ("--checkpoint-freq", "nan"),
        ("--eval-freq", "inf"),
        ("--eval-freq", "nan"),
        ("--timesteps", "12.5"),
        ("--timesteps", "lots"),
    ],
)
def test_non_finite_numbers_are_usage_errors_naming_the_option(tmp_path, capsys, option, value):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--out", str(tmp_path / "run"), f"{option}={value}"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert option in err and value in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_timesteps": float("inf")}, "n_timesteps"),
        ({"n_timesteps": float("nan")}, "n_timesteps"),
        ({"eval_freq": float("inf")}, "eval_freq"),
        ({"checkpoint_freq": float("nan")}, "checkpoint_freq"),
        ({"checkpoint_freq": 64.5}, "checkpoint_freq"),
    ],
)
def test_train_refuses_non_finite_budgets_and_frequencies(tmp_path, kw, name):
    with pytest.raises(ValueError, match=name):
        run(tmp_path / "run", **kw)
    assert not (tmp_path / "run").exists()


def test_large_float_syntax_still_works():
    from vibrobot_cli.main import build_parser

    args = build_parser().parse_args(["train", "--timesteps", "1.5e6", "--checkpoint-freq", "1e5"])
    assert (args.timesteps, args.checkpoint_freq) == (1_500_000, 100_000)


@pytest.mark.parametrize("keep", [0.3, 0.5, 0.7, 0.99, -22, -100])
def test_a_truncated_model_zip_is_reported_as_truncated(long_run, tmp_path, keep):
    data = (long_run / "final_model.zip").read_bytes()
    cut = tmp_path / "model.zip"
    cut.write_bytes(data[: int(len(data) * keep)] if keep > 0 else data[:keep])
    with pytest.raises(ValueError, match=r"model\.zip.*(damaged|truncated)") as err:
        read_metadata(cut)
    assert "not saved by vibrobot" not in str(err.value)
    with pytest.raises(ValueError, match="damaged|truncated"):
        load_model(cut)


# ------------------------------------------------------------------ item 10: no pickled buffer
class BufferSnapshots(BaseCallback):
    """Copies of the replay buffer: at every ``every`` calls, and at the start of training."""

    def __init__(self, every: int = 0):
        super().__init__()
        self.every, self.at = every, {}

    def snapshot(self) -> dict:
        rb = self.model.replay_buffer
        return {
            "pos": rb.pos,
            "full": rb.full,
            **{k: np.array(getattr(rb, k), copy=True) for k in BUFFER_ARRAYS},
        }

    def _on_training_start(self) -> None:
        self.at["start"] = self.snapshot()

    def _on_step(self) -> bool:
        if self.every and self.n_calls % self.every == 0:
            self.at[self.num_timesteps] = self.snapshot()
        return True


def test_a_resumed_sac_run_has_the_saved_replay_buffer_array_for_array(tmp_path):
    hp = parse_hyperparams(tiny_sac(), algo="sac")
    out = tmp_path / "run"
    first = BufferSnapshots(every=64 // hp.n_envs)
    run(out, hp, n_timesteps=128, checkpoint_freq=64, extra_callbacks=[first])
    ckpt = out / "checkpoints" / "ckpt_128_steps.zip"
    path = replay_buffer_path(ckpt)
    assert path.name == "ckpt_128_steps_replay_buffer.npz" and path.is_file()
    assert not list(out.rglob("*.pkl")) or all("vecnormalize" in p.name for p in out.rglob("*.pkl"))
    with np.load(path, allow_pickle=False) as z:  # plain arrays, no object
        assert set(BUFFER_ARRAYS) <= set(z.files)
    saved = first.at[128]
    assert saved["pos"] > 0 and not saved["full"]
    second = BufferSnapshots()
    res = run(out, hp, resume=ckpt, n_timesteps=192, checkpoint_freq=64, extra_callbacks=[second])
    assert res.num_timesteps == 192
    resumed = second.at["start"]
    assert (resumed["pos"], resumed["full"]) == (saved["pos"], saved["full"])
    for name in BUFFER_ARRAYS:
        np.testing.assert_array_equal(resumed[name], saved[name], err_msg=name)
        assert resumed[name].dtype == saved[name].dtype, name


@pytest.fixture(scope="module")
def sac_checkpoint(tmp_path_factory):
    out = tmp_path_factory.mktemp("sac") / "run"
    hp = parse_hyperparams(tiny_sac(), algo="sac")
    run(out, hp, n_timesteps=128, checkpoint_freq=64)
    return hp, out / "checkpoints" / "ckpt_128_steps.zip"


@pytest.mark.parametrize("damage", ["truncated", "garbage", "wrong_shape", "no_scalars"])
def test_a_damaged_replay_buffer_is_refused_naming_the_file(sac_checkpoint, tmp_path, damage):
    hp, ckpt = sac_checkpoint
    copy = tmp_path / "ckpt.zip"
    shutil.copy(ckpt, copy)
    good = replay_buffer_path(ckpt).read_bytes()
    bad = replay_buffer_path(copy)
    if damage == "truncated":
        bad.write_bytes(good[: len(good) // 2])
    elif damage == "garbage":
        bad.write_bytes(b"\x00garbage" * 100)
    else:
        with np.load(replay_buffer_path(ckpt), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        if damage == "wrong_shape":
            arrays["observations"] = arrays["observations"][:3]
        else:
            arrays = {k: v for k, v in arrays.items() if k in BUFFER_ARRAYS}
        with open(bad, "wb") as fh:
            np.savez(fh, **arrays)
    with pytest.raises(ValueError, match=r"ckpt_replay_buffer\.npz"):
        run(tmp_path / "resumed", hp, resume=copy, n_timesteps=192)


def test_an_old_pickled_replay_buffer_is_never_unpickled(sac_checkpoint, tmp_path):
    hp, ckpt = sac_checkpoint
    copy = tmp_path / "ckpt.zip"
    shutil.copy(ckpt, copy)
    marker = tmp_path / "pwned"
    copy.with_name("ckpt_replay_buffer.pkl").write_bytes(pickle.dumps(Trap(marker)))
    with pytest.warns(UserWarning, match="replay buffer"):
        run(tmp_path / "resumed", hp, resume=copy, n_timesteps=192)
    assert not marker.exists()


# ------------------------------------------------------------------ item 11: first line, progress
def test_nothing_is_announced_before_the_arguments_are_accepted(long_run, tmp_path, capsys):
    hp = hp_file(tmp_path, tiny_ppo())
    base = ["train", "-c", str(hp), *CLI_QUIET, "--no-progress"]
    for extra in (
        ["--out", str(tmp_path / "a"), "--resume", str(tmp_path / "missing.zip")],
        ["--out", str(long_run)],
        ["--out", str(tmp_path / "b"), "--resume", str(long_run / "final_model.zip"), "--timesteps", "64"],
    ):
        assert main(base + extra) == 2, extra
        captured = capsys.readouterr()
        assert captured.out == "", extra
        assert len(captured.err.strip().splitlines()) == 1


def test_progress_lines_when_stdout_is_not_a_terminal(tmp_path, capsys):
    hp = hp_file(tmp_path, tiny_ppo())
    args = ["train", "-c", str(hp), "--out", str(tmp_path / "run"), *CLI_QUIET, "--eval-freq", "0"]
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("training PPO")
    progress = [line for line in lines if line.startswith("progress:")]
    assert len(progress) >= 4 and "128/128 timesteps" in progress[-1]
    assert main([*args[:4], str(tmp_path / "quiet"), *args[5:], "--no-progress"]) == 0
    assert not [line for line in capsys.readouterr().out.splitlines() if line.startswith("progress")]


def test_packaged_hyperparameters_by_name_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for algo in ("ppo", "sac"):
        hp = load_hyperparams("vibrobot", algo=algo)
        assert Path(hp.source).is_file() and Path(hp.source).parent.name == algo
