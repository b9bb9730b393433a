"""The RL study end to end, tiny: `vibrobot sweep study_smoke` (2 algorithms x 2 seeds, tiny
budgets, Ray Tune) into a results folder, a rerun that finds every trial there, and the
study's statistics (agents.study) checked against independent computations from
the runs' own files (benchmark.json, eval_log.csv)."""

from __future__ import annotations

import csv
import json

import gymnasium as gym
import numpy as np
import pytest
import scipy.stats

pytest.importorskip("ray")
pytest.importorskip("rliable")

import vibrobot_env  # noqa: F401
from agents.distributed.sweep import run_sweep
from agents.distributed.sweep_spec import load_sweep
from agents.rl.policy import SB3Policy
from agents.study import load_runs, plot_study, select_models, study_report, study_table

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    spec = load_sweep("study_smoke")
    spec.results_dir = str(root / "runs")
    summary = run_sweep(spec, root / "sweep", num_cpus=2, verbose=0)
    return root, spec, summary


def _episode_errors(folder):
    bench = json.loads((folder / "benchmark.json").read_text())
    (name,) = bench["episodes"]
    return [e for g in bench["suite"]["groups"] for e in bench["episodes"][name][g["name"]]["mean_abs_error"]]


def _model_validation(folder):
    """(error, terminated episodes) of the run's kept model on the validation episodes."""
    rows = list(csv.DictReader(open(folder / "eval_log.csv")))
    best = max(rows, key=lambda r: float(r["mean_reward"]))  # first maximum, as SB3 keeps it
    return float(best["mean_abs_error"]), int(best["terminated"])


@pytest.mark.slow  # a real Ray Tune sweep of the smoke study: minutes on 2 cores
def test_every_trial_lands_in_the_results_folder(study):
    root, spec, summary = study
    assert summary["n_ok"] == 4 and summary["complete"]
    folders = sorted(p.name for p in (root / "runs").iterdir())
    assert folders == ["ppo_seed0", "ppo_seed1", "sac_seed0", "sac_seed1"]
    for f in (root / "runs").iterdir():
        result = json.loads((f / "result.json").read_text())
        assert result["model_selected_from"] == "best_model.zip"
        assert result["metrics"]["algorithm"] == result["algorithm"].split("_")[0]
        assert {"model.zip", "benchmark.json", "eval_log.csv", "train_info.json"} <= {
            p.name for p in f.iterdir()
        }
    labels = sorted(c["label"] for c in summary["configs"])
    assert labels == ["ppo", "sac"]


@pytest.mark.slow  # a real Ray Tune sweep of the smoke study: minutes on 2 cores
def test_a_rerun_takes_the_finished_trials_from_the_results_folder(study, tmp_path):
    root, spec, _ = study
    before = {p.name: (p / "result.json").read_text() for p in (root / "runs").iterdir()}
    spec.name = "study_smoke_again"
    again = run_sweep(spec, tmp_path / "sweep", num_cpus=2, verbose=0)
    assert again["n_ok"] == 4
    assert all(t["train_time_s"] is not None for t in again["trials"])
    assert {p.name: (p / "result.json").read_text() for p in (root / "runs").iterdir()} == before
    for t in again["trials"]:
        result = json.loads((tmp_path / "sweep" / spec.name / "sweep_results.json").read_text())
        assert result["n_ok"] == 4
        assert not (tmp_path / "sweep" / spec.name / t["path"].split("/")[-1] / "training").exists()


@pytest.mark.slow  # a real Ray Tune sweep of the smoke study: minutes on 2 cores
def test_statistics_of_the_tiny_study(study, tmp_path):
    root, spec, _ = study
    runs_dir = root / "runs"
    expected = {"ppo": [0, 1], "sac": [0, 1, 7]}
    report, curves = study_report(runs_dir, None, expected, n_validation=4, reps=300)
    assert list(report["algorithms"]) == ["ppo", "sac"]
    for name in ("ppo", "sac"):
        block = report["algorithms"][name]
        folders = [runs_dir / f"{name}_seed{s}" for s in (0, 1)]
        pooled = np.concatenate([_episode_errors(f) for f in folders])
        iqm = block["aggregates"]["iqm"]
        assert iqm["point"] == pytest.approx(scipy.stats.trim_mean(pooled, 0.25))
        assert iqm["low"] <= iqm["point"] <= iqm["high"]
        assert block["aggregates"]["mean"]["point"] == pytest.approx(pooled.mean())
        assert block["n_runs"] == 2 and block["seeds"] == [0, 1]
        val = {s: _model_validation(runs_dir / f"{name}_seed{s}") for s in (0, 1)}
        clear = [s for s in val if val[s][1] == 0] or list(val)
        best = min(clear, key=lambda s: (val[s][0], s))
        assert block["selected"]["seed"] == best
        assert block["selected"]["validation_error"] == pytest.approx(val[best][0])
        assert len(block["runs"]) == 2  # every run reported
        frac = np.asarray(block["profile"]["fraction"])
        assert np.all(np.diff(frac) >= 0) and frac[-1] == pytest.approx(np.mean(pooled <= 0.3))
    assert report["algorithms"]["sac"]["missing_seeds"] == [7]
    assert report["algorithms"]["ppo"]["missing_seeds"] == []
    table = study_table(report)
    assert table.count("\n| ppo |") + table.count("\n| sac |") == 2
    # deterministic: the same folder gives the same report
    assert study_report(runs_dir, None, expected, n_validation=4, reps=300)[0] == report
    figures = plot_study(report, curves, tmp_path / "fig")
    assert all(p.stat().st_size > 0 for p in figures)
    # the selected models load and act through gym.make
    for path in select_models(report, runs_dir, tmp_path / "models"):
        policy = SB3Policy.load(path)
        env = gym.make("vibrobot_env/VibroBot-v1", config=policy.env_overrides or None)
        obs, _ = env.reset(seed=3)
        action, _ = policy.predict(obs)
        assert env.action_space.contains(action.astype(np.float32))
        assert json.loads(path.with_suffix(".json").read_text())["selected"]["seed"] in (0, 1)
    assert len(load_runs(runs_dir)) == 4


def test_command_line_seeds_and_budget_reach_every_algorithm(monkeypatch, tmp_path):
    """`vibrobot sweep study_smoke --seeds 3 --timesteps 256` overrides each algorithm's own
    seeds and budget (they would otherwise win over the top-level keys silently)."""
    import argparse

    from vibrobot_cli import sweep as cli

    seen = {}

    def fake_run_sweep(spec, *args, **kwargs):
        seen["spec"] = spec
        return {}

    monkeypatch.setattr("agents.distributed.sweep.run_sweep", fake_run_sweep)
    args = argparse.Namespace(
        sweep_file="study_smoke",
        seeds="3",
        timesteps=256.0,
        name="x",
        max_concurrent=None,
        max_failures=None,
        quiet=True,
        out=str(tmp_path),
        address=None,
        num_cpus=2,
    )

    class Console:
        def print(self, *a, **k):
            pass

    cli._start(args, "test", Console())
    spec = seen["spec"]
    for name, block in spec.algorithms.items():
        assert block["seeds"] == [0, 1, 2], name
        assert spec.trial_entry({}, name)["n_timesteps"] == 256
