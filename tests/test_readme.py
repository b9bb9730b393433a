"""The README's measured tables are what their commands print today (issue 13, item 14).

The benchmark's tables must equal ``markdown_table`` and ``markdown_statistics_table`` of the
committed ``docs/benchmark/results.json``, and that file's results must be a fresh run on any
machine: bit for bit for the rows whose arithmetic is the same on every CPU, within the
committed replicate spread for the others (issue 19).  Speed figures are checked for their
presence and their command only (shared, noisy machines).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from conftest import ROOT

from agents.benchmarking.registry import TRAINED_NAMES
from agents.benchmarking.report import markdown_statistics_table, markdown_table
from agents.controllers.feedback import FeedbackGains

README = (ROOT / "README.md").read_text()
RESULTS = ROOT / "docs" / "benchmark" / "results.json"
#: Rows too slow for the test suite: they are checked against the committed JSON only.
SLOW_POLICIES = ("oracle", "averaged_mpc", "corrected_mpc")
#: Rows compared within the committed replicate spread, not bit for bit: the learned ones (their
#: exported actors are bit-reproducible, tests/test_exported_actor.py, but a libm that rounds
#: tanh differently would move them) and the averaged MPC (numpy's vectorised kernels differ
#: between CPUs at the last bit, issue 19), and the corrected open-loop controller (its
#: steady-state inverse is a Newton solve through LAPACK, whose kernels OpenBLAS picks per CPU).
TOLERANT_POLICIES = (*TRAINED_NAMES, "averaged_mpc", "corrected", "corrected_mpc")


def _block(text: str, name: str) -> str:
    match = re.search(rf"<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
    assert match is not None, f"README has no {name} block"
    return match.group(1).strip()


def test_benchmark_tables_are_the_committed_results():
    data = json.loads(RESULTS.read_text())
    assert _block(README, "benchmark") == markdown_table(data).strip()
    assert _block(README, "benchmark-statistics") == markdown_statistics_table(data).strip()


def _fresh(names: list[str], replicates: int = 1, wrap=None) -> dict:
    from agents.benchmarking.benchmark import run_benchmark
    from agents.benchmarking.registry import packaged_models, standard_policies
    from agents.benchmarking.suite import load_suite

    committed = json.loads(RESULTS.read_text())
    models = {n: path for n, path in packaged_models().items() if n in names}
    policies = standard_policies(None, names, models=models)
    if wrap is not None:
        policies = {n: wrap(p) for n, p in policies.items()}
    suite = load_suite(committed["suite"]["name"])  # a packaged suite (full)
    fresh, _ = run_benchmark(policies, suite, replicates=replicates)
    return fresh


def test_committed_results_are_a_fresh_run():
    """Every row but the slow MPC ones, run again: bit for bit, or within the committed spread
    for the rows of TOLERANT_POLICIES."""
    from agents.benchmarking.benchmark import compare_results

    committed = json.loads(RESULTS.read_text())
    names = [n for n in committed["results"] if n not in SLOW_POLICIES]
    fresh = _fresh(names)
    assert compare_results(fresh, committed, tolerant=TOLERANT_POLICIES) == []


def test_committed_statistics_follow_from_the_committed_episodes():
    """The intervals and paired comparisons are a function of the per-episode errors (seeded
    bootstrap): recomputed from the committed episodes, they are the committed ones."""
    from agents.benchmarking.benchmark import REFERENCES
    from agents.benchmarking.statistics import stratified_mean_interval

    data = json.loads(RESULTS.read_text())
    groups = [g["name"] for g in data["suite"]["groups"]]
    reps, seed = data["replicates"]["bootstrap_reps"], data["replicates"]["bootstrap_seed"]
    for name in data["results"]:
        per_group, overall = stratified_mean_interval(
            [data["episodes"][name][g]["mean_abs_error"] for g in groups], reps=reps, seed=seed
        )
        ci = data["statistics"][name]["mean_abs_error_ci"]
        for g, est in zip(groups, per_group, strict=True):
            assert ci[g] == pytest.approx([est.low, est.high], rel=1e-12, abs=1e-15), (name, g)
            assert est.point == pytest.approx(data["results"][name][g]["mean_abs_error"], rel=1e-12)
        assert ci["overall"] == pytest.approx([overall.low, overall.high], rel=1e-12, abs=1e-15)
        for ref in REFERENCES:
            diffs = [
                np.subtract(
                    data["episodes"][name][g]["mean_abs_error"], data["episodes"][ref][g]["mean_abs_error"]
                )
                for g in groups
            ]
            _, est = stratified_mean_interval(diffs, reps=reps, seed=seed)
            got = data["comparisons"][name][ref]["overall"]
            assert got["ci"] == pytest.approx([est.low, est.high], rel=1e-12, abs=1e-15), (name, ref)
            want = "lower" if est.high < 0 else "higher" if est.low > 0 else "tie"
            assert got["verdict"] == want


def test_committed_replicate_spread_is_a_fresh_run():
    """The perturbation replicates of two rows run again: the feedback controller's bit for
    bit (its arithmetic is the same on every CPU), PPO's within the committed spread."""
    from agents.benchmarking.benchmark import resolvable_tolerance

    committed = json.loads(RESULTS.read_text())
    fresh = _fresh(["feedback", "ppo"], replicates=committed["replicates"]["k"])
    assert fresh["statistics"]["feedback"]["replicates"] == committed["statistics"]["feedback"]["replicates"]
    got = fresh["statistics"]["ppo"]["replicates"]
    for group, block in committed["statistics"]["ppo"]["replicates"].items():
        tol = resolvable_tolerance(committed, "ppo", group)
        assert np.allclose(got[group]["mean_abs_error"], block["mean_abs_error"], rtol=0, atol=tol), group


class _LastBit:
    """A policy whose every action is moved by one float32 ulp, as a CPU whose kernels round
    differently would move it."""

    def __init__(self, policy):
        self.policy = policy
        self.env_overrides = getattr(policy, "env_overrides", {})

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        actions, state = self.policy.predict(obs, state, episode_start, deterministic)
        return np.nextafter(actions, np.float32(2.0)).astype(np.float32), state


def test_a_last_bit_change_of_a_learned_row_stays_within_the_tolerance():
    """The tolerance of the committed check is not vacuous and not too tight: PPO with every
    action moved by its last bit is another run (its errors differ), and it passes."""
    from agents.benchmarking.benchmark import compare_results

    committed = json.loads(RESULTS.read_text())
    fresh = _fresh(["ppo"], wrap=_LastBit)
    assert fresh["results"]["ppo"] != committed["results"]["ppo"]
    assert compare_results(fresh, committed, tolerant=("ppo",)) == []
    assert compare_results(fresh, committed)  # and a bit-exact check would have refused it


def test_speed_section_names_its_command_and_both_comparisons():
    block = _block(README, "bench")
    assert "vibrobot bench" in README
    assert "against CartPole-v1" in block and "SyncVectorEnv" in block
    assert "one core busy" in block


def test_tuned_gains_table_matches_the_class_defaults():
    text = (ROOT / "agents" / "README.md").read_text()
    gains = FeedbackGains()
    rows = dict(re.findall(r"^\| (ki|kp|kd|keep) \| ([0-9.]+) \|", text, re.M))
    assert set(rows) == {"ki", "kp", "kd", "keep"}
    for name, value in rows.items():
        assert getattr(gains, name) == pytest.approx(float(value)), name


STUDY = ROOT / "docs" / "rl_study" / "study.json"


def test_rl_study_table_is_the_committed_study():
    from agents.study import study_table

    report = json.loads(STUDY.read_text())
    assert _block(README, "rl-study") == study_table(report).strip()


def test_committed_study_is_recomputed_from_its_runs():
    """docs/rl_study/study.json is `vibrobot study` of the committed runs (the bootstrap is
    seeded, so the report is a deterministic function of the runs' files)."""
    pytest.importorskip("rliable")
    pytest.importorskip("torch")
    from agents.distributed.sweep_spec import load_sweep
    from agents.study import study_report

    committed = json.loads(STUDY.read_text())
    spec = load_sweep("study")
    expected = {name: list(block["seeds"]) for name, block in spec.algorithms.items()}
    fresh, _ = study_report(
        ROOT / "docs" / "rl_study" / "runs",
        json.loads(RESULTS.read_text()),
        expected,
        n_validation=int(spec.train["n_eval_episodes"]),
        reps=committed["bootstrap"]["reps"],
        seed=committed["bootstrap"]["seed"],
    )
    assert fresh == committed
