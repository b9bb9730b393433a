"""The README's measured tables are what their commands print today (issue 13, item 14).

The benchmark is deterministic: its table must equal ``markdown_table`` of the committed
``docs/benchmark/results.json``, and that file's results must equal a fresh run.  Speed
figures are checked for their presence and their command only (shared, noisy machines).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from agents.controllers.feedback import FeedbackGains
from agents.evaluation.report import markdown_table

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
RESULTS = ROOT / "docs" / "benchmark" / "results.json"
#: Rows too slow for the test suite: they are checked against the committed JSON only.
SLOW_POLICIES = ("oracle", "averaged_mpc")


def _block(text: str, name: str) -> str:
    match = re.search(rf"<!-- {name}:begin -->\n(.*?)\n<!-- {name}:end -->", text, re.S)
    assert match is not None, f"README has no {name} block"
    return match.group(1).strip()


def test_benchmark_table_is_the_committed_results():
    data = json.loads(RESULTS.read_text())
    assert _block(README, "benchmark") == markdown_table(data).strip()


def test_committed_results_are_a_fresh_run():
    pytest.importorskip("torch")
    from agents.evaluation.benchmark import run_benchmark
    from agents.evaluation.registry import TRAINED_NAMES, standard_policies

    committed = json.loads(RESULTS.read_text())
    names = [n for n in committed["results"] if n not in SLOW_POLICIES]
    models = {n: ROOT / "agents" / "pretrained" / f"{n}.zip" for n in names if n in TRAINED_NAMES}
    fresh, _ = run_benchmark(standard_policies(None, names, models=models))
    for name in names:
        assert fresh["results"][name] == committed["results"][name], name
        assert fresh["episodes"][name] == committed["episodes"][name], name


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
    from agents.evaluation.study import study_table

    report = json.loads(STUDY.read_text())
    assert _block(README, "rl-study") == study_table(report).strip()


def test_committed_study_is_recomputed_from_its_runs():
    """docs/rl_study/study.json is `vibrobot study` of the committed runs (the bootstrap is
    seeded, so the report is a deterministic function of the runs' files)."""
    pytest.importorskip("rliable")
    pytest.importorskip("torch")
    from agents.distributed.sweep_spec import load_sweep
    from agents.evaluation.study import study_report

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
