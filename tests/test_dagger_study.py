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
SWITCHED = ROOT / "docs" / "rl_study" / "switched"
SWITCHED_AGE = ROOT / "docs" / "rl_study" / "switched_age"
ENSEMBLE3 = ROOT / "docs" / "rl_study" / "ensemble3"
SWITCHED_ENSEMBLE3 = ROOT / "docs" / "rl_study" / "switched_ensemble3"
ENSEMBLE4 = ROOT / "docs" / "rl_study" / "ensemble4"
SWITCHED_ENSEMBLE4 = ROOT / "docs" / "rl_study" / "switched_ensemble4"
PRIVILEGED = ROOT / "docs" / "rl_study" / "privileged_asymmetric"
DISTILLED = ROOT / "docs" / "rl_study" / "distil_study"
SWITCHED_DISTILLED = ROOT / "docs" / "rl_study" / "switched_distilled"
TERMINAL_PENALTY = ROOT / "docs" / "rl_study" / "terminal_penalty" / "study"


def _script(name: str = "dagger_study"):
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _learners(report: dict) -> dict[str, list[str]]:
    return {name: list(entry["runs"]) for name, entry in report["learners"].items()}


@pytest.mark.parametrize(
    "block,folder",
    [
        ("dagger-study", DAGGER),
        ("switched-study", SWITCHED),
        ("switched-age-study", SWITCHED_AGE),
        ("ensemble3-study", ENSEMBLE3),
        ("switched-ensemble3-study", SWITCHED_ENSEMBLE3),
        ("ensemble4-study", ENSEMBLE4),
        ("switched-ensemble4-study", SWITCHED_ENSEMBLE4),
        ("privileged-study", PRIVILEGED),
        ("distilled-study", DISTILLED),
        ("switched-distilled-study", SWITCHED_DISTILLED),
        ("terminal-penalty-study", TERMINAL_PENALTY),
    ],
)
def test_docs_table_is_the_committed_study(block, folder):
    text = (ROOT / "docs" / "rl_study.md").read_text()
    match = re.search(rf"<!-- {block}:begin -->\n(.*?)<!-- {block}:end -->", text, re.S)
    assert match is not None, f"docs/rl_study.md has no {block} block"
    report = json.loads((folder / "study.json").read_text())
    assert match.group(1) == _script().table(report)


@pytest.mark.parametrize(
    "folder",
    [
        DAGGER,
        SWITCHED,
        SWITCHED_AGE,
        ENSEMBLE3,
        SWITCHED_ENSEMBLE3,
        ENSEMBLE4,
        SWITCHED_ENSEMBLE4,
        PRIVILEGED,
        DISTILLED,
        SWITCHED_DISTILLED,
        TERMINAL_PENALTY,
    ],
)
def test_committed_study_follows_from_the_committed_results(folder):
    pytest.importorskip("rliable")
    script = _script()
    report = json.loads((folder / "study.json").read_text())
    results = json.loads((folder / "results.json").read_text())
    groups = list(results["episodes"]["feedback"])
    oracle = script.oracle_overall(ROOT / "docs" / "benchmark" / "results.json", groups)
    assert report["oracle"]["overall"] == oracle  # the committed benchmark's oracle row
    assert script.study(results, _learners(report), oracle) == report
    # the study covers every run folder of the committed students, each once (an ensemble's
    # members too: no student is in two runs)
    runs = [f for entry in report["learners"].values() for r in entry["runs"] for f in script.run_folders(r)]
    assert len(set(runs)) == len(runs)
    assert all((ROOT / r / "best_model.zip").is_file() for r in runs)


@pytest.mark.parametrize("folder", [DAGGER, ENSEMBLE3, ENSEMBLE4, DISTILLED, TERMINAL_PENALTY])
def test_committed_results_are_a_fresh_run(folder):
    pytest.importorskip("torch")
    from agents.benchmarking.benchmark import compare_results

    script = _script()
    report = json.loads((folder / "study.json").read_text())
    committed = json.loads((folder / "results.json").read_text())
    fresh = script.evaluate(_learners(report), root=ROOT, replicates=1)  # replicate 0: the results
    learned = tuple(n for n in committed["results"] if "#" in n)
    assert learned, "the committed results hold no student"
    assert compare_results(fresh, committed, tolerant=learned) == []


@pytest.mark.parametrize(
    "folder", [SWITCHED, SWITCHED_AGE, SWITCHED_ENSEMBLE3, SWITCHED_ENSEMBLE4, SWITCHED_DISTILLED]
)
def test_committed_switched_results_are_a_fresh_run(folder):
    """The first student switched with the feedback controller at the selected
    transient_steps, handover and amplitude guard, run again (the other runs are the same
    code with other students)."""
    pytest.importorskip("torch")
    from agents.benchmarking.benchmark import compare_results

    script = _script("switched_student")
    report = json.loads((folder / "study.json").read_text())
    selection = json.loads((folder / "selection.json").read_text())
    (name,) = report["learners"]
    committed = json.loads((folder / "results.json").read_text())
    first = report["learners"][name]["runs"][:1]
    fresh = script.evaluate(
        first,
        selection["transient_steps"],
        root=ROOT,
        replicates=1,
        bumpless=selection["bumpless"],
        amplitude_guard=selection.get("amplitude_guard", float("inf")),  # session 9's has none
        name=name,
    )
    assert set(fresh["results"]) == {"feedback", f"{name}#0"}
    assert compare_results(fresh, committed, tolerant=(f"{name}#0",)) == []


def test_committed_privileged_and_asymmetric_results_are_a_fresh_run():
    """The first run of the privileged teacher (its rows carry the privileged part) and of
    asymmetric PPO (its env has none), run again."""
    pytest.importorskip("torch")
    from agents.benchmarking.benchmark import compare_results

    report = json.loads((PRIVILEGED / "study.json").read_text())
    committed = json.loads((PRIVILEGED / "results.json").read_text())
    firsts = {name: entry["runs"][:1] for name, entry in report["learners"].items()}
    fresh = _script().evaluate(firsts, root=ROOT, replicates=1)
    assert set(fresh["results"]) == {"feedback", "privileged#0", "asymmetric#0"}
    assert compare_results(fresh, committed, tolerant=("privileged#0", "asymmetric#0")) == []
