"""The DAgger study's table in docs/rl_study.md is what ``scripts/dagger_study.py`` gives today.

Three links, as for the README's benchmark tables: the docs table is ``table`` of the committed
``study.json``; ``study.json`` is ``study`` of the committed ``results.json`` (a seeded
bootstrap, so bit for bit); and ``results.json`` is a fresh run of the committed students,
within the committed replicate spread (learned rows: their float arithmetic may round
differently on another CPU, issue 19).
"""

from __future__ import annotations

import importlib.util
import json
import re

import pytest
from conftest import ROOT

DAGGER = ROOT / "docs" / "rl_study" / "dagger"


def _script():
    spec = importlib.util.spec_from_file_location("dagger_study", ROOT / "scripts" / "dagger_study.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _learners(report: dict) -> dict[str, list[str]]:
    return {name: list(entry["runs"]) for name, entry in report["learners"].items()}


def test_docs_table_is_the_committed_study():
    text = (ROOT / "docs" / "rl_study.md").read_text()
    match = re.search(r"<!-- dagger-study:begin -->\n(.*?)<!-- dagger-study:end -->", text, re.S)
    assert match is not None, "docs/rl_study.md has no dagger-study block"
    report = json.loads((DAGGER / "study.json").read_text())
    assert match.group(1) == _script().table(report)


def test_committed_study_follows_from_the_committed_results():
    pytest.importorskip("rliable")
    script = _script()
    report = json.loads((DAGGER / "study.json").read_text())
    results = json.loads((DAGGER / "results.json").read_text())
    assert script.study(results, _learners(report)) == report
    # the study covers every run folder of the committed students, each once
    runs = [r for entry in report["learners"].values() for r in entry["runs"]]
    assert len(set(runs)) == len(runs)
    assert all((ROOT / r / "best_model.zip").is_file() for r in runs)


def test_committed_results_are_a_fresh_run():
    pytest.importorskip("torch")
    from agents.benchmarking.benchmark import compare_results

    script = _script()
    report = json.loads((DAGGER / "study.json").read_text())
    committed = json.loads((DAGGER / "results.json").read_text())
    fresh = script.evaluate(_learners(report), root=ROOT, replicates=1)  # replicate 0: the results
    learned = tuple(n for n in committed["results"] if "#" in n)
    assert learned, "the committed results hold no student"
    assert compare_results(fresh, committed, tolerant=learned) == []
