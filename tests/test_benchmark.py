"""The benchmark: suite files, a one-episode suite end to end, JSON schema, table, plots, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT

from agents.benchmarking.benchmark import METRICS, run_benchmark
from agents.benchmarking.registry import standard_policies
from agents.benchmarking.report import plot_results, results_table
from agents.benchmarking.schema import JSON_SCHEMA, validate_results
from agents.benchmarking.suite import Group, Suite, default_suite, full_suite, load_suite

DR = {
    "domain_randomization": {
        "eps": [0.045, 0.06],
        "alpha": [0.4, 0.44],
        "beta": [4.0, 4.8],
        "delta": [0.9, 1.1],
    }
}


def tiny_suite() -> Suite:
    return Suite(
        "tiny",
        [
            Group("constant", "constant", 1, 12, 0),
            Group("steps", "steps", 1, 16, 10, n_changes=1, fixed=True),
            Group("steps_dr", "steps", 1, 16, 20, n_changes=1, env_overrides=DR),
        ],
    )


@pytest.fixture(scope="module")
def tiny_results():
    pols = standard_policies(None, ["averaged", "feedback", "constant"])
    return run_benchmark(pols, tiny_suite(), command="pytest")


def test_one_episode_suite_follows_the_schema(tiny_results):
    data, rollouts = tiny_results
    validate_results(data)
    again = json.loads(json.dumps(data))  # plain JSON (no NaN/inf, no numpy types)
    validate_results(again)
    assert set(data["results"]) == {"averaged", "feedback", "constant"}
    for res in data["results"].values():
        assert set(res) == {"constant", "steps", "steps_dr", "overall"}
        for block in res.values():
            assert set(METRICS) <= set(block)
    assert data["ratio_to_averaged"]["averaged"]["overall"] == pytest.approx(1.0)
    assert data["targets"]["feedback"]["max_ratio"] == 0.5
    assert data["targets"]["ppo"]["ratio"] is None
    groups = {g["name"]: g for g in data["suite"]["groups"]}
    assert groups["steps_dr"]["plant"] == "randomized" and groups["steps"]["plant"] == "nominal"
    # the randomized group ran on an off-nominal plant, drawn from the episode's seed
    p = data["episodes"]["averaged"]["steps_dr"]["params"][0]
    assert 0.045 <= p["eps"] <= 0.06 and p != data["episodes"]["averaged"]["steps"]["params"][0]
    assert rollouts["feedback"]["steps"].velocity.shape == (1, 16)


def test_schema_validator_rejects_broken_results(tiny_results):
    data = json.loads(json.dumps(tiny_results[0]))
    del data["results"]["feedback"]["steps"]["settling_time"]
    with pytest.raises(ValueError, match="settling_time"):
        validate_results(data)
    data = json.loads(json.dumps(tiny_results[0]))
    data["schema_version"] = 99
    with pytest.raises(ValueError, match="schema_version"):
        validate_results(data)
    assert JSON_SCHEMA["properties"]["schema_version"]["const"] == 3  # 3: replicates, intervals


def test_benchmark_is_deterministic(tiny_results):
    pols = standard_policies(None, ["feedback"])
    data, _ = run_benchmark(pols, tiny_suite())
    assert data["results"]["feedback"] == tiny_results[0]["results"]["feedback"]


def test_table_and_plots(tiny_results, tmp_path):
    from rich.console import Console

    data, rollouts = tiny_results
    console = Console(width=150, record=True)
    console.print(results_table(data))
    text = console.export_text()
    assert "feedback" in text and "overall" in text
    paths = plot_results(rollouts, data, tmp_path)
    names = {p.name for p in paths}
    assert {"velocity_averaged.png", "velocity_feedback.png", "steady_velocity_vs_target.png"} <= names
    assert all(p.stat().st_size > 1000 for p in paths)


def test_suite_files_match_the_builtin_suites():
    for quick, name in ((False, "default.yaml"), (True, "quick.yaml")):
        from_file = load_suite(ROOT / "configs" / "benchmark" / name)
        builtin = default_suite(quick=quick)
        assert [g.__dict__ for g in from_file.groups] == [g.__dict__ for g in builtin.groups]
        assert from_file.seed_base == builtin.seed_base == 9_000_000
    # the full suite is the RL study's four groups, unchanged, and three more (issue 19)
    full, default = full_suite(), default_suite()
    assert [g.__dict__ for g in full.groups[:4]] == [g.__dict__ for g in default.groups]
    assert [(g.name, g.kind) for g in full.groups[4:]] == [
        ("ramps", "ramp"),
        ("sines", "sine"),
        ("steps_ood", "steps"),
    ]
    assert full.groups[6].randomized and full.groups[6].env_overrides != default.groups[3].env_overrides


def test_suite_episodes_are_seeded_and_span_both_directions():
    suite = default_suite()
    g = suite.groups[0]
    eps = g.episodes((-2.0, 3.0))
    targets = [e.schedule for e in eps]
    assert min(targets) == -2.0 and max(targets) == 3.0
    steps = suite.groups[1].episodes((-2.0, 3.0))
    again = suite.groups[1].episodes((-2.0, 3.0))
    assert [e.schedule for e in steps] == [e.schedule for e in again]
    assert steps[0].schedule == [(0, 3.0), (50, -2.0), (100, 1.5), (150, -1.0)]
    assert all(e.seed >= 9_000_000 for e in steps)


def test_bad_suite_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("groups:\n  - {name: a, kind: constant, colour: red}\n")
    with pytest.raises(ValueError, match="colour"):
        load_suite(p)
    p.write_text("groups:\n  - {name: a, kind: ramps}\n")  # (the kind is 'ramp')
    with pytest.raises(ValueError, match="kind"):
        load_suite(p)


def test_cli_benchmark(tmp_path):
    from vibrobot_cli.main import main

    suite = tmp_path / "suite.yaml"
    suite.write_text(
        "name: cli\nrange_fraction: 0.8\ngroups:\n"
        "  - {name: constant, kind: constant, n_episodes: 1, steps: 8}\n"
        "  - {name: dr, kind: steps, n_episodes: 1, steps: 10, n_changes: 1,\n"
        f"     env_config: {ROOT / 'configs' / 'env' / 'domain_randomized.yaml'}}}\n"
    )
    out = tmp_path / "out"
    rc = main(
        [
            "benchmark",
            "--suite",
            str(suite),
            "--no-ppo",
            "--policies",
            "averaged,exact_map,random",
            "--out",
            str(out),
            "--no-plots",
        ]
    )
    assert rc == 0
    data = json.loads((out / "results.json").read_text())
    validate_results(data)
    assert data["suite"]["name"] == "cli" and data["suite"]["range_fraction"] == 0.8
    assert list(data["results"]) == ["averaged", "exact_map", "random"]
    assert np.isfinite(data["results"]["random"]["overall"]["mean_abs_error"])
    assert data["replicates"]["k"] == 2  # the default
    assert len(data["statistics"]["random"]["replicates"]["overall"]["mean_abs_error"]) == 2
    rc = main(["benchmark", "--suite", str(suite), "--ppo", str(tmp_path / "missing.zip"), "--out", str(out)])
    assert rc == 2
    for option in ("--replicates", "--workers"):
        for bad in ("0", "-1", "1.5", "inf"):
            try:
                rc = main(["benchmark", option, bad, "--out", str(out)])
            except SystemExit as exc:  # argparse's usage error
                rc = exc.code
            assert rc == 2, (option, bad)


def test_cli_benchmark_agent_rows(tmp_path, capsys):
    """``--agent NAME=MODEL.zip`` adds a row of one's own: the same episodes as the standard
    row of that model, and a model with observation options (a DAgger student with the
    history) runs with them; a taken name, a repeated one, a missing file or a malformed
    item is a usage error naming it."""
    from vibrobot_cli.main import main

    suite = tmp_path / "suite.yaml"
    suite.write_text(
        "name: cli\ngroups:\n  - {name: steps, kind: steps, n_episodes: 2, steps: 12, n_changes: 1}\n"
    )
    out = tmp_path / "out"
    memory = ROOT / "agents" / "pretrained" / "ppo_memory.zip"
    student = ROOT / "docs" / "rl_study" / "dagger" / "history_seed0" / "best_model.zip"
    base = ["benchmark", "--suite", str(suite), "--replicates", "1", "--no-plots", "--out", str(out)]
    argv = [*base, "--policies", "ppo_memory", "--agent", f"mine={memory}", "--agent", f"student={student}"]
    assert main(argv) == 0
    data = json.loads((out / "results.json").read_text())
    validate_results(data)
    assert list(data["results"]) == ["ppo_memory", "mine", "student"]
    assert data["episodes"]["mine"] == data["episodes"]["ppo_memory"]
    assert data["episodes"]["student"] != data["episodes"]["mine"]
    capsys.readouterr()
    for items, needle in (
        ([f"feedback={memory}"], "'feedback' is taken"),
        ([f"a={memory}", f"a={memory}"], "'a' is taken"),
        ([f"a={tmp_path / 'missing.zip'}"], "does not exist"),
        (["a"], "expected NAME=MODEL.zip"),
        ([f"={memory}"], "expected NAME=MODEL.zip"),
    ):
        argv = [*base, "--policies", "feedback"] + [x for item in items for x in ("--agent", item)]
        assert main(argv) == 2, items
        assert needle in capsys.readouterr().err, items


def test_every_registry_row_has_a_display_name():
    """The README table names every row of the registry (a new row without one would show its
    registry key)."""
    from agents.benchmarking.registry import POLICY_NAMES
    from agents.benchmarking.report import DISPLAY_NAMES

    assert set(POLICY_NAMES) <= set(DISPLAY_NAMES), set(POLICY_NAMES) - set(DISPLAY_NAMES)


def test_cli_benchmark_agent_row_of_an_ensemble_folder(tmp_path):
    """``--agent NAME=FOLDER``: the ensemble of the folder's model zips; two copies of one
    student are that student, episode for episode."""
    import shutil

    from vibrobot_cli.main import main

    suite = tmp_path / "suite.yaml"
    suite.write_text(
        "name: cli\ngroups:\n  - {name: steps, kind: steps, n_episodes: 2, steps: 12, n_changes: 1}\n"
    )
    student = ROOT / "docs" / "rl_study" / "dagger" / "history_seed0" / "best_model.zip"
    folder = tmp_path / "ensemble"
    folder.mkdir()
    for name in ("a.zip", "b.zip"):
        shutil.copy(student, folder / name)
    out = tmp_path / "out"
    argv = ["benchmark", "--suite", str(suite), "--replicates", "1", "--no-plots", "--out", str(out)]
    argv += ["--policies", "feedback", "--agent", f"student={student}", "--agent", f"pair={folder}"]
    assert main(argv) == 0
    data = json.loads((out / "results.json").read_text())
    assert list(data["results"]) == ["feedback", "student", "pair"]
    assert data["episodes"]["pair"] == data["episodes"]["student"]


class SignToggling:
    """Open loop: phi0 = pi with the detuning sign flipped every step (v0's resonance exploit)."""

    def __init__(self):
        self.k = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        n = observation.shape[0]
        self.k += 1
        return np.tile(np.array([1.0, 1.0 if self.k % 2 else -1.0], dtype=np.float32), (n, 1)), None


def test_sign_toggling_terminates_in_every_episode_of_the_suite():
    from agents.benchmarking.benchmark import velocity_range
    from agents.benchmarking.suite import default_suite
    from agents.evaluation.rollout import rollout

    suite = default_suite()
    _, v_range = velocity_range(suite)
    for group in suite.groups:
        episodes = group.episodes(v_range, suite.seed_base)
        ro = rollout(SignToggling(), episodes, group.config, steps=group.steps)
        assert (ro.terminal_step >= 0).all(), group.name
        assert ro.terminal_step.max() < 20
        # the lost steps are scored as standing still: e = |target| / v_top
        i = int(np.argmax(ro.terminal_step))
        after = slice(ro.terminal_step[i] + 1, None)
        np.testing.assert_array_equal(ro.velocity[i, after], 0.0)


def test_benchmark_with_the_mpc_rows_reports_ratios_to_the_oracle():
    """The benchmark JSON has the oracle's and the averaged MPC's rows and ``ratio_to_oracle``
    (the oracle is built for each rollout's own engine), and the README table gains
    ``× oracle`` (issue 11)."""
    from agents.benchmarking.report import markdown_table

    pols = standard_policies(None, ["averaged", "feedback", "averaged_mpc", "oracle"])
    data, _ = run_benchmark(pols, tiny_suite(), command="pytest")
    validate_results(data)
    assert set(data["results"]) == {"averaged", "feedback", "averaged_mpc", "oracle"}
    ratios = data["ratio_to_oracle"]
    assert ratios["oracle"]["overall"] == pytest.approx(1.0)
    for name in ("averaged", "feedback", "averaged_mpc"):
        expected = (
            data["results"][name]["overall"]["mean_abs_error"]
            / (data["results"]["oracle"]["overall"]["mean_abs_error"])
        )
        assert ratios[name]["overall"] == pytest.approx(expected)
    assert all(data["results"][n]["overall"]["collisions"] == 0 for n in data["results"])
    table = markdown_table(data)
    assert "× oracle" in table.splitlines()[0]


def parallel_suite() -> Suite:
    """Two episodes per group, one of them with the randomized, noisy plant of
    configs/env/domain_randomized.yaml (its noise streams come from the replicate seeds)."""
    noisy = load_suite(ROOT / "configs" / "benchmark" / "quick.yaml").groups[2].env_overrides
    return Suite(
        "parallel",
        [
            Group("steps", "steps", 2, 12, 10, n_changes=1, fixed=True),
            Group("sines", "sine", 2, 12, 30),
            Group("constant_dr", "constant", 2, 10, 20, env_overrides=noisy),
        ],
    )


def test_worker_processes_give_the_serial_results_bit_for_bit():
    """``workers=2`` (spawned processes; the MPC rows split into one job per replicate and
    group, RandomPolicy, whose generator runs across rollouts, kept in one job) against the
    serial run: every row, every statistic, every per-episode number and rollout equal."""
    from agents.benchmarking.benchmark import independent_rollouts

    names = ["feedback", "random", "averaged_mpc", "oracle"]
    pols = standard_policies(None, names)
    assert [independent_rollouts(pols[n]) for n in names] == [True, False, True, True]
    serial, serial_rollouts = run_benchmark(pols, parallel_suite(), replicates=2, workers=1)
    pols = standard_policies(None, names)
    parallel, parallel_rollouts = run_benchmark(pols, parallel_suite(), replicates=2, workers=2)
    for key in ("results", "statistics", "comparisons", "episodes", "ratio_to_averaged"):
        assert parallel.get(key) == serial.get(key), key
    assert set(parallel["policies"]) == set(names)
    for name in names:
        for group, ro in serial_rollouts[name].items():
            other = parallel_rollouts[name][group]
            for field in ("velocity", "phase_command", "sign", "deflection"):
                np.testing.assert_array_equal(getattr(other, field), getattr(ro, field))
    # the replicate jobs ran (on the noisy group they differ from replicate 0)
    reps = parallel["statistics"]["oracle"]["replicates"]["constant_dr"]["mean_abs_error"]
    assert len(reps) == 2 and reps[0] != reps[1]


def test_workers_must_be_a_positive_integer():
    pols = standard_policies(None, ["constant"])
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            run_benchmark(pols, tiny_suite(), workers=bad)


def test_quick_mpc_rows_use_the_lighter_search():
    from agents.controllers.mpc_common import QUICK_SEARCH, MPCSettings
    from vibrobot_env.envs import VibroBotEngine

    full = standard_policies(None, ["averaged_mpc", "oracle"])
    quick = standard_policies(None, ["averaged_mpc", "oracle"], quick_mpc=True)
    assert full["averaged_mpc"].settings.refine_passes == MPCSettings().refine_passes == 3
    assert full["averaged_mpc"].settings.min_sign_hold == quick["averaged_mpc"].settings.min_sign_hold == 3
    engine = VibroBotEngine(1, None)
    oracles = {"full": full["oracle"].for_engine(engine), "quick": quick["oracle"].for_engine(engine)}
    assert oracles["full"].settings == MPCSettings()
    for key, value in QUICK_SEARCH.items():
        assert getattr(quick["averaged_mpc"].settings, key) == value
        assert getattr(oracles["quick"].settings, key) == value
        assert getattr(oracles["full"].settings, key) != value
    assert "quick search" in repr(quick["oracle"]) and "quick" not in repr(full["oracle"])
