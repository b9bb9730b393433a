"""The command line's integrity (issue 20, items 5, 9 and 11): a study refuses duplicated or
tampered run folders naming the file and the run; user-input errors (and only those) are one
line with exit status 2, any other exception is a traceback with status 1; options refuse
inf/nan; the default paths work from another working directory; long commands print progress
lines into logs."""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from vibrobot_cli.main import main

RUNS = ROOT / "docs" / "rl_study" / "runs"


def one_line_error(capsys, command: str) -> str:
    """The one line of stderr of a failed command (asserting that it is one line)."""
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"vibrobot {command}: error:"), err
    return err


@pytest.fixture
def no_sweep(monkeypatch):
    """Replace the sweep run: the checks under test must come before it."""
    pytest.importorskip("ray")
    import agents.distributed.sweep as sweep

    def fake(*args, **kwargs):
        raise AssertionError("the sweep ran before the arguments were checked")

    monkeypatch.setattr(sweep, "run_sweep", fake)


# ============================================================== item 9: the exit statuses
def test_an_internal_value_error_is_a_traceback_with_status_1(monkeypatch, capsys):
    import vibrobot_cli.demo

    def broken(args):
        raise ValueError("an internal bug, not the user's input")

    monkeypatch.setattr(vibrobot_cli.demo, "run", broken)
    assert main(["demo"]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err
    assert "ValueError: an internal bug, not the user's input" in err
    assert "vibrobot demo: error:" not in err  # not shown as a usage error


def test_a_user_input_error_is_one_line_with_status_2(monkeypatch, capsys):
    import vibrobot_cli.demo
    from vibrobot_env import UserInputError

    def refuses(args):
        raise UserInputError("--periods 'x' is not a number")

    monkeypatch.setattr(vibrobot_cli.demo, "run", refuses)
    assert main(["demo"]) == 2
    assert one_line_error(capsys, "demo").endswith("--periods 'x' is not a number")
    assert issubclass(UserInputError, ValueError)  # existing `except ValueError` still catch it


def test_config_validation_raises_user_input_errors():
    from vibrobot_env.config import load_config, make_config
    from vibrobot_env.errors import UserInputError

    with pytest.raises(UserInputError, match=r"unknown config key 'plant\.epsx'"):
        make_config({"plant": {"epsx": 1.0}})
    with pytest.raises(UserInputError, match=r"config key 'periods_per_step'"):
        make_config({"periods_per_step": 0})
    with pytest.raises(UserInputError, match="no_such_config"):
        load_config("no_such_config")


def test_a_bad_config_key_in_a_sweep_file_is_one_line_and_status_2(tmp_path, no_sweep, capsys):
    sweep = tmp_path / "bad_env.yaml"
    sweep.write_text("name: bad_env\nenv_settings:\n  noisy: {plant: {epsx: 0.05}}\n")
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = one_line_error(capsys, "sweep")
    assert "'plant.epsx'" in err and "env_settings.noisy" in err and str(sweep) in err
    assert not (tmp_path / "out").exists()


def test_files_and_sweep_specs_raise_user_input_errors(tmp_path):
    from agents.distributed.sweep_spec import read_sweep_file
    from vibrobot_env.errors import UserInputError
    from vibrobot_env.files import read_yaml, writable_folder

    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(UserInputError, match="not valid YAML"):
        read_yaml(bad)
    with pytest.raises(UserInputError, match="cannot read"):
        read_yaml(tmp_path / "missing.yaml")
    (tmp_path / "file").write_text("")
    with pytest.raises(UserInputError, match="not usable"):
        writable_folder(tmp_path / "file" / "sub")
    listed = tmp_path / "list.yaml"
    listed.write_text("- a\n")
    with pytest.raises(UserInputError, match="must hold a mapping"):
        read_sweep_file(listed)


# ============================================================== item 9: numeric options
@pytest.mark.parametrize("value", ["inf", "nan", "-inf", "1e400", "1.5", "0", "-3", "many"])
def test_sweep_timesteps_must_be_a_positive_integer(value, no_sweep, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", "smoke", f"--timesteps={value}"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--timesteps" in err and value in err
    assert "Traceback" not in err


def test_positive_int_reads_integer_counts():
    import argparse

    from vibrobot_cli.arguments import positive_int

    assert positive_int("3") == 3
    assert positive_int("1e6") == 1_000_000  # as the sweep files write budgets
    assert positive_int(" 2000.0 ") == 2000
    for text in ("inf", "nan", "0.5", "0", "-1", "", "1e400", "true"):
        with pytest.raises(argparse.ArgumentTypeError, match="integer >= 1"):
            positive_int(text)


def test_non_negative_int_allows_zero_only_extra():
    import argparse

    from vibrobot_cli.arguments import non_negative_int

    assert non_negative_int("0") == 0 and non_negative_int("5e4") == 50_000
    for text in ("inf", "-inf", "nan", "-1", "2.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match="integer >= 0"):
            non_negative_int(text)


@pytest.mark.parametrize(
    "argv, option",
    [
        (["map", "--n-phi", "1"], "--n-phi"),
        (["map", "--alpha", "nan"], "--alpha"),
        (["map", "--max-periods", "0"], "--max-periods"),
        (["reproduce", "--periods", "3"], "--periods"),
    ],
)
def test_option_values_the_library_refuses_are_one_line_and_status_2(tmp_path, argv, option, capsys):
    if argv[0] == "map":
        pytest.importorskip("ray")
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    assert option in one_line_error(capsys, argv[0])
    assert not (tmp_path / "out").exists()


def test_resuming_a_folder_with_a_damaged_spec_names_it(tmp_path, capsys):
    pytest.importorskip("ray")
    (tmp_path / "sweep_spec.json").write_text('{"name": "x", ')
    assert main(["sweep", "--resume", str(tmp_path)]) == 2
    assert "sweep_spec.json" in one_line_error(capsys, "sweep")


# ============================================================== item 5 and 9: the study's folder
def copy_runs(tmp_path: Path, *names: str) -> Path:
    """Copies of committed run folders in ``tmp_path/runs``."""
    runs = tmp_path / "runs"
    runs.mkdir()
    for name in names:
        shutil.copytree(RUNS / name, runs / name)
    return runs


def test_two_distinct_committed_runs_load(tmp_path):
    from agents.study import load_runs

    runs = copy_runs(tmp_path, "ppo_seed0", "ppo_seed1")
    loaded = load_runs(runs)
    assert [(r.algorithm, r.seed, r.folder.name) for r in loaded] == [
        ("ppo", 0, "ppo_seed0"),
        ("ppo", 1, "ppo_seed1"),
    ]


def test_a_duplicated_run_folder_is_refused_naming_both(tmp_path, capsys):
    from agents.study import load_runs
    from vibrobot_env.errors import UserInputError

    runs = copy_runs(tmp_path, "ppo_seed0", "ppo_seed1")
    shutil.copytree(runs / "ppo_seed1", runs / "ppo_seed1_copy")
    with pytest.raises(UserInputError, match=r"'ppo_seed1'.*'ppo_seed1_copy'"):
        load_runs(runs)
    rc = main(
        ["study", "--results", str(runs), "--references", "none", "--no-plots", "--out", str(tmp_path / "o")]
    )
    assert rc == 2
    err = one_line_error(capsys, "study")
    assert "ppo_seed1_copy" in err and "'ppo_seed1'" in err
    assert not (tmp_path / "o" / "study.json").exists()


def test_a_copied_run_relabelled_as_another_algorithm_is_refused(tmp_path):
    """The same files under another algorithm name and seed: the same run all the same."""
    from agents.study import load_runs
    from vibrobot_env.errors import UserInputError

    runs = copy_runs(tmp_path, "ppo_seed1")
    shutil.copytree(runs / "ppo_seed1", runs / "other_seed7")
    result = json.loads((runs / "other_seed7" / "result.json").read_text())
    result.update(algorithm="other", seed=7)
    (runs / "other_seed7" / "result.json").write_text(json.dumps(result))
    with pytest.raises(UserInputError, match=r"'other_seed7'.*'ppo_seed1'|'ppo_seed1'.*'other_seed7'"):
        load_runs(runs)


def test_the_same_algorithm_and_seed_twice_is_refused(tmp_path):
    """Two folders of one (algorithm, seed) made with other settings: which one is the run?"""
    from agents.study import load_runs
    from vibrobot_env.errors import UserInputError

    runs = copy_runs(tmp_path, "ppo_seed1", "ppo_seed2")
    result = json.loads((runs / "ppo_seed2" / "result.json").read_text())
    result["seed"] = 1
    (runs / "ppo_seed2" / "result.json").write_text(json.dumps(result))
    with pytest.raises(UserInputError, match=r"'ppo_seed1'.*'ppo_seed2'.*seed 1"):
        load_runs(runs)


def tamper_json(folder: Path, name: str, change) -> None:
    data = json.loads((folder / name).read_text())
    change(data)
    (folder / name).write_text(json.dumps(data))


def tamper_csv(folder: Path, row: int, column: str, value: str) -> None:
    path = folder / "eval_log.csv"
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0])
    rows[row][column] = value
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


@pytest.mark.parametrize(
    "file, tamper, match",
    [
        (
            "result.json",
            lambda f: tamper_json(f, "result.json", lambda d: d.update(metrics=[1, 2])),
            "metrics",
        ),
        ("result.json", lambda f: tamper_json(f, "result.json", lambda d: d.pop("seed")), "seed"),
        (
            "result.json",
            lambda f: tamper_json(
                f, "result.json", lambda d: d["metrics"].update({"overall/collisions": "x"})
            ),
            "overall/collisions",
        ),
        ("benchmark.json", lambda f: tamper_json(f, "benchmark.json", lambda d: d.pop("suite")), "suite"),
        (
            "benchmark.json",
            lambda f: tamper_json(f, "benchmark.json", lambda d: d["episodes"]["ppo"].pop("steps")),
            "steps",
        ),
        ("benchmark.json", lambda f: (f / "benchmark.json").write_text("{not json"), "not valid JSON"),
        (
            "eval_log.csv",
            lambda f: tamper_csv(f, 2, "mean_abs_error", "abc"),
            r"line 4.*mean_abs_error.*'abc'",
        ),
        ("eval_log.csv", lambda f: tamper_csv(f, 0, "timesteps", ""), r"line 2.*timesteps"),
    ],
)
def test_a_tampered_run_file_is_an_error_naming_the_file_and_the_run(tmp_path, capsys, file, tamper, match):
    from agents.study import load_runs
    from vibrobot_env.errors import UserInputError

    runs = copy_runs(tmp_path, "ppo_seed0", "ppo_seed1")
    tamper(runs / "ppo_seed1")
    with pytest.raises(UserInputError) as exc:
        load_runs(runs)
    message = str(exc.value)
    assert "ppo_seed1" in message and file in message, message
    import re

    assert re.search(match, message), message
    rc = main(
        ["study", "--results", str(runs), "--references", "none", "--no-plots", "--out", str(tmp_path / "o")]
    )
    assert rc == 2 and file in one_line_error(capsys, "study")


def test_a_malformed_references_file_is_named(tmp_path, capsys):
    runs = copy_runs(tmp_path, "ppo_seed0")
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps({"results": {}}))  # no suite
    rc = main(
        ["study", "--results", str(runs), "--references", str(refs), "--no-plots", "--out", str(tmp_path)]
    )
    assert rc == 2
    err = one_line_error(capsys, "study")
    assert "--references" in err and str(refs) in err


# ============================================================== item 11: other working directories
@pytest.fixture
def fake_report(monkeypatch):
    """Record what ``vibrobot study`` passes to the statistics (the real ones take a minute)."""
    import agents.study as study

    calls = []

    def record(results, references, expected, **kwargs):
        calls.append({"results": Path(results), "references": references, "expected": expected})
        return {"algorithms": {}}, {}

    monkeypatch.setattr(study, "study_report", record)
    return calls


def test_study_defaults_work_from_another_working_directory(tmp_path, monkeypatch, fake_report, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["study", "--no-plots", "--out", str(tmp_path / "out")]) == 0
    (call,) = fake_report
    assert call["results"].resolve() == RUNS.resolve()
    committed = json.loads((ROOT / "docs" / "benchmark" / "results.json").read_text())
    assert call["references"] == committed
    assert "ppo" in call["expected"]
    assert (tmp_path / "out" / "study.json").exists()
    out = capsys.readouterr()
    assert str(ROOT / "docs" / "benchmark" / "results.json") in out.err  # says which file it took


def test_study_defaults_outside_a_checkout_say_what_to_pass(tmp_path, monkeypatch, fake_report, capsys):
    import vibrobot_cli.study

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(vibrobot_cli.study, "checkout_root", lambda: None)  # e.g. a wheel install
    rc = main(["study", "--no-plots", "--out", str(tmp_path / "out")])
    assert rc == 2 and not fake_report
    err = one_line_error(capsys, "study")
    assert "--results" in err and "docs/rl_study/runs" in err
    runs = copy_runs(tmp_path, "ppo_seed0")
    rc = main(["study", "--results", str(runs), "--no-plots", "--out", str(tmp_path / "out")])
    assert rc == 2 and not fake_report
    err = one_line_error(capsys, "study")
    assert "--references" in err and "docs/benchmark/results.json" in err and "none" in err


def test_a_given_missing_references_file_is_not_replaced(tmp_path, monkeypatch, fake_report, capsys):
    monkeypatch.chdir(tmp_path)
    runs = copy_runs(tmp_path, "ppo_seed0")
    rc = main(
        ["study", "--results", str(runs), "--references", "elsewhere/results.json", "--out", str(tmp_path)]
    )
    assert rc == 2 and not fake_report
    assert "--references 'elsewhere/results.json'" in one_line_error(capsys, "study")


# ============================================================== item 11: progress lines in logs
def test_study_prints_progress_lines(tmp_path, monkeypatch, capsys):
    import agents.study as study

    runs = copy_runs(tmp_path, "ppo_seed0", "ppo_seed1", "sac_seed0", "sac_seed1")
    monkeypatch.setattr(study, "validation_reference", lambda env_config, n: 0.15)
    lines: list[str] = []
    report, _ = study.study_report(runs, None, reps=20, progress=lines.append)
    assert set(report["algorithms"]) == {"ppo", "sac"}
    text = "\n".join(lines)
    assert "4 runs" in text
    assert "ppo (1/2)" in text and "sac (2/2)" in text


def test_map_progress_is_lines_when_not_a_terminal(capsys):
    from agents.distributed.map_grid import MapProgress

    progress = MapProgress(total=3, done=1, stream=sys.stderr)  # capsys: not a terminal
    progress.update("Delta=1 eps=0.05")
    progress.update("Delta=1.2 eps=0.05", failed=True)
    progress.close()
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "\r" not in err
    assert any("2/3" in ln and "Delta=1 eps=0.05" in ln for ln in lines), err
    assert any("3/3" in ln and "failed" in ln for ln in lines), err


def test_sweep_prints_a_line_per_finished_trial(capsys):
    pytest.importorskip("ray")
    from types import SimpleNamespace

    from agents.distributed.sweep import TrialProgress

    progress = TrialProgress(total=3)
    trial = SimpleNamespace(trial_id="a_00001", config={"run": {"algorithm": "ppo", "seed": 1}})
    progress.on_trial_complete(iteration=4, trials=[], trial=trial)
    other = SimpleNamespace(trial_id="a_00002", config={"run": {"algorithm": "sac", "seed": 0}})
    progress.on_trial_error(iteration=5, trials=[], trial=other)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2
    assert "1/3" in lines[0] and "ppo" in lines[0] and "seed 1" in lines[0] and "a_00001" in lines[0]
    assert "2/3" in lines[1] and "sac" in lines[1] and "failed" in lines[1]
