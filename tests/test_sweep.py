"""``vibrobot sweep`` (agents.distributed.sweep): sweep files, the summary, and a real Ray Tune sweep with a
crashing trial, a trial that keeps failing, an interrupted driver and the resume."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
import yaml
from conftest import ROOT

from agents.benchmarking.schema import METRICS
from agents.distributed.sweep import SweepSpec, load_sweep, parse_sweep, summarize
from tests.tiny_training import tiny_ppo

TINY_HP = tiny_ppo(policy_kwargs="dict(net_arch=[8, 8], activation_fn=nn.Tanh)")
TINY_SUITE = {
    "name": "tiny",
    "groups": [
        {"name": "constant", "kind": "constant", "n_episodes": 2, "steps": 12, "seed_offset": 0},
        {
            "name": "steps",
            "kind": "steps",
            "n_episodes": 2,
            "steps": 16,
            "n_changes": 1,
            "fixed": True,
            "seed_offset": 1000,
        },
    ],
}


def write_sweep(tmp_path: Path, **changes) -> Path:
    (tmp_path / "tiny_suite.yaml").write_text(yaml.safe_dump(TINY_SUITE))
    data = {
        "name": "t",
        "hyperparams": TINY_HP,
        "seeds": [0, 1],
        "train": {"eval_freq": 0, "checkpoint_freq": 64, "n_eval_episodes": 2},
        "benchmark": {"suite": "tiny_suite.yaml", "baselines": ["averaged", "feedback"]},
        "resources": {"cpus_per_trial": 1, "max_concurrent": 1},
        "failure": {"max_failures": 1},
        **changes,
    }
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


# ----------------------------------------------------------------------------- files
def test_shipped_sweep_files_parse():
    files = sorted((ROOT / "configs" / "sweep").glob("*.yaml"))
    assert {f.name for f in files} >= {"default.yaml", "smoke.yaml"}
    for f in files:
        spec = load_sweep(f)
        assert spec.n_trials >= 2 and spec.seeds and spec.env_configs
        assert spec.suite["groups"]
        json.dumps(spec.to_dict())
        assert SweepSpec.from_dict(json.loads(json.dumps(spec.to_dict()))).n_trials == spec.n_trials
    default = load_sweep(ROOT / "configs" / "sweep" / "default.yaml")
    assert default.n_trials == 3 * 2 * 2
    assert default.env_configs["randomized"]["domain_randomization"]["eps"] is not None
    assert default.env_configs["nominal"]["domain_randomization"]["eps"] is None


def test_sweep_file_errors(tmp_path):
    write_sweep(tmp_path)
    base = yaml.safe_load((tmp_path / "sweep.yaml").read_text())

    def bad(match, **changes):
        with pytest.raises(ValueError, match=match):
            parse_sweep({**base, **changes}, tmp_path)

    bad("colour", colour=1)
    bad("seeds", seeds=[0, 0])
    bad("grid.gamma", grid={"gamma": []})
    bad("env_settings", grid={"env_kwargs": [{}]})
    bad("nominal plant", env_settings={"heavy": {"plant": {"eps": 0.06}}})
    bad("env_settings.x", env_settings={"x": {"target": {"kind": "nope"}}})
    bad("unknown hyperparameter", grid={"colour": [1, 2]})
    bad("baselines", benchmark={"suite": "quick", "baselines": ["no_such_policy"]})  # "oracle" is one now
    bad("max_failures", failure={"max_failures": "often"})
    with pytest.raises(ValueError, match="cannot read"):
        load_sweep(tmp_path / "missing.yaml")


def test_grid_and_env_settings_expand(tmp_path):
    spec = load_sweep(
        write_sweep(
            tmp_path,
            seeds=3,
            grid={"gamma": [0.9, 0.95], "n_epochs": [1, 2]},
            env_settings={"a": {}, "b": {"observation_noise": {"velocity": 0.02}}},
        )
    )
    assert spec.seeds == [0, 1, 2] and spec.n_trials == 3 * 4 * 2
    assert spec.env_configs["b"]["observation_noise"]["velocity"] == 0.02
    assert spec.env_configs["a"]["max_episode_steps"] == 16  # the entry's env_kwargs
    hp = spec.hyperparams_for({"gamma": 0.95, "n_epochs": 2}, "b")
    assert hp.algo_kwargs["gamma"] == 0.95 and hp.algo_kwargs["n_epochs"] == 2
    assert hp.env_config["observation_noise"]["velocity"] == 0.02


def test_summary_statistics(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, seeds=3, grid={"gamma": [0.9, 0.95]}))
    block = {m: 1.0 for m in METRICS}  # a benchmark row of the reference controllers
    baselines = {
        "results": {
            "averaged": {g: {**block, "mean_abs_error": 0.2} for g in ("constant", "steps", "overall")},
            "feedback": {g: {**block, "mean_abs_error": 0.1} for g in ("constant", "steps", "overall")},
        }
    }
    trials = []
    for gamma, errors in ((0.9, [0.1, 0.2, None]), (0.95, [0.3, None, None])):
        for seed, e in enumerate(errors):
            ok = e is not None
            trials.append(
                {
                    "trial_id": f"{gamma}_{seed}",
                    "seed": seed,
                    "hyperparams": {"gamma": gamma},
                    "env_setting": "default",
                    "status": "ok" if ok else ("error" if seed == 2 else "unfinished"),
                    "error": None if ok or seed != 2 else "boom",
                    "failures": 0,
                    "path": "",
                    "num_timesteps": 128,
                    "train_time_s": 1.0,
                    "metrics": {
                        f"{g}/{m}": (e if m == "mean_abs_error" else 1.0)
                        for g in ("constant", "steps", "overall")
                        for m in METRICS
                    }
                    if ok
                    else {},
                }
            )
    s = summarize(spec, trials, baselines)
    assert s["n_trials"] == 6 and s["n_ok"] == 3 and s["n_error"] == 2
    assert s["n_unfinished"] == 1 and not s["complete"]
    c0, c1 = s["configs"]
    st = c0["metrics"]["overall"]["mean_abs_error"]
    assert st["mean"] == pytest.approx(0.15) and st["std"] == pytest.approx(math.sqrt(0.005))
    assert (st["min"], st["max"], st["n"]) == (0.1, 0.2, 2)
    assert c0["ratio_to"]["averaged"]["mean"] == pytest.approx(0.75)
    assert c0["ratio_to"]["feedback"]["values"] == pytest.approx([1.0, 2.0])
    assert c0["failed_seeds"] == [2] and c1["failed_seeds"] == [2]
    assert c1["unfinished_seeds"] == [1]
    assert c1["metrics"]["overall"]["mean_abs_error"]["std"] is None  # one seed
    assert s["baselines"]["feedback"]["overall"]["mean_abs_error"] == 0.1


# ----------------------------------------------------------------------------- Ray Tune
def _cli(args, faults=(), **kw):
    """``vibrobot ARGS`` in a subprocess, with ``faults`` injected into the sweep's trials
    (tests/sweep_faults.py)."""
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "PYTHONUNBUFFERED": "1",
        "VIBROBOT_TEST_FAULTS": json.dumps(list(faults)),
    }
    return subprocess.Popen(
        [sys.executable, str(ROOT / "tests" / "sweep_faults.py"), *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def _results(trial_dir: Path) -> list[dict]:
    lines = (trial_dir / "result.json").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


def _phases(trial_dir: Path) -> list[str]:
    return [r.get("phase") for r in _results(trial_dir)]


@pytest.mark.ray
@pytest.mark.slow  # three Ray trials with a crash, a hang and a resume: about 2 minutes
def test_sweep_crash_retry_interrupt_and_resume(tmp_path):
    """3 trials, one at a time.  Seed 0 runs through.  Seed 1 hangs at its first start, while
    the test interrupts the driver (SIGINT, as Ctrl-C): the sweep stops with exit 130.
    ``--resume`` keeps seed 0 and reruns seed 1, which now trains, crashes once after
    training (retried by FailureConfig from its checkpoint: no second training, and its local
    training folder wiped, as on another node: the logs come back from the checkpoint) and
    finishes.
    Seed 2 crashes at every start: reported as failed after max_failures=1 retry, exit 1."""
    markers = tmp_path / "markers"
    faults = [
        {"kind": "hang", "seed": 1, "phase": "start", "times": 1, "marker_dir": str(markers)},
        {
            "kind": "crash",
            "seed": 1,
            "phase": "trained",
            "times": 1,
            "marker_dir": str(markers),
            "wipe": True,
        },
        {"kind": "crash", "seed": 2, "phase": "start", "times": 99, "marker_dir": str(markers)},
    ]
    sweep = write_sweep(tmp_path, seeds=[0, 1, 2], results_dir=str(tmp_path / "kept"))
    out = tmp_path / "out"
    exp = out / "t"

    t0 = time.perf_counter()
    proc = _cli(["sweep", str(sweep), "--out", str(out), "--quiet"], faults)
    try:
        hang_marker = markers / "fault0_hang_seed1_start_0"
        deadline = time.monotonic() + 300
        while not hang_marker.exists():
            assert proc.poll() is None, proc.communicate()[0][-4000:]
            assert time.monotonic() < deadline, "seed 1 never started"
            time.sleep(0.5)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        log1, _ = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, log1[-4000:]
    assert "resume with: vibrobot sweep --resume" in log1
    first = json.loads((exp / "sweep_results.json").read_text())
    assert first["n_ok"] == 1 and first["n_unfinished"] == 2 and not first["complete"]
    (done,) = [t for t in first["trials"] if t["status"] == "ok"]
    assert done["seed"] == 0
    seed0_dir = Path(done["path"])
    phases0 = _phases(seed0_dir)
    assert phases0 == ["training", "training", "trained", "benchmarked"]
    t_first = time.perf_counter() - t0

    proc = _cli(["sweep", "--resume", str(exp), "--quiet"], faults)
    try:
        log2, _ = proc.communicate(timeout=600)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, log2[-4000:]  # seed 2 failed for good
    s = json.loads((exp / "sweep_results.json").read_text())
    by_seed = {t["seed"]: t for t in s["trials"]}
    assert s["complete"] and s["n_ok"] == 2 and s["n_error"] == 1 and s["n_unfinished"] == 0
    # seed 0: finished before the interrupt, kept as it was
    assert _phases(seed0_dir) == phases0
    assert by_seed[0]["overall"] == done["overall"]
    # seed 1: one training (the crash after it resumed from the checkpoint), then benchmarked
    assert by_seed[1]["status"] == "ok" and by_seed[1]["failures"] == 1
    results1 = _results(Path(by_seed[1]["path"]))
    # SB3 checkpoints at 64 and 128 timesteps reported once each: trained once
    assert [r["timesteps"] for r in results1 if r.get("phase") == "training"] == [64, 128]
    assert results1[-1]["phase"] == "benchmarked"
    assert results1[-1]["restored_from"] == "final_model.zip"  # the retry skipped training
    assert by_seed[1]["num_timesteps"] == 128
    # its training logs came back with the model, though the retry's training folder was gone
    kept = json.loads((tmp_path / "kept" / "ppo_seed1" / "train_info.json").read_text())
    assert kept["num_timesteps"] == 128 and kept["seed"] == 1
    # seed 2: crashed at every attempt (1 + max_failures), reported, the sweep went on
    assert by_seed[2]["status"] == "error" and "injected crash" in by_seed[2]["error"]
    assert len(list(markers.glob("fault2_crash_seed2_start_*"))) == 2
    assert "failed after" in log2 and "injected crash" in log2
    # outputs: JSON, table with both baselines, plot
    (cfg,) = s["configs"]
    assert cfg["n_ok"] == 2 and cfg["seeds"] == [0, 1] and cfg["failed_seeds"] == [2]
    st = cfg["metrics"]["overall"]["mean_abs_error"]
    assert st["n"] == 2 and st["std"] is not None and st["min"] <= st["mean"] <= st["max"]
    for name in ("averaged", "feedback"):
        ref = s["baselines"][name]["overall"]["mean_abs_error"]
        assert cfg["ratio_to"][name]["mean"] == pytest.approx(st["mean"] / ref)
    table = (exp / "sweep_table.txt").read_text()
    assert "baseline: averaged" in table and "baseline: feedback" in table and "±" in table
    assert (exp / "sweep.png").stat().st_size > 1000
    bench = json.loads((Path(by_seed[1]["path"]) / "benchmark.json").read_text())
    assert bench["schema"] == "vibrobot-benchmark" and "ppo" in bench["results"]
    print(f"\nsweep test: first run {t_first:.0f} s, resume {time.perf_counter() - t0 - t_first:.0f} s")


@pytest.mark.ray
def test_sweep_refuses_existing_experiment(tmp_path):
    sweep = write_sweep(tmp_path)
    exp = tmp_path / "out" / "t"
    exp.mkdir(parents=True)
    (exp / "sweep_spec.json").write_text("{}")
    from vibrobot_cli.main import main

    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out")]) == 2
    assert main(["sweep", "--resume", str(tmp_path / "nowhere")]) == 2
    assert main(["sweep", "--resume", str(exp), "--seeds", "3"]) == 2
    assert main(["sweep"]) == 2
