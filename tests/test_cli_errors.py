"""The command line's input checks and exit statuses (issue 13, items 8 and 10): bad
arguments fail at once, before any suite runs or Ray starts, with one line and status 2."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from conftest import ROOT

from vibrobot_cli.main import build_parser, main


@pytest.fixture
def no_benchmark(monkeypatch):
    """Replace the benchmark run: the checks under test must come before it."""
    import agents.benchmarking.benchmark as benchmark

    calls = []

    def fake(*args, **kwargs):
        calls.append(args)
        raise AssertionError("the suite ran before the arguments were checked")

    monkeypatch.setattr(benchmark, "run_benchmark", fake)
    return calls


def ray_started() -> bool:
    try:
        import ray
    except ImportError:
        return False
    return ray.is_initialized()


# --------------------------------------------------------------------- item 8: benchmark
def test_benchmark_out_is_checked_before_the_suite_runs(tmp_path, no_benchmark, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    for out in (blocker, blocker / "sub"):
        rc = main(["benchmark", "--quick", "--no-ppo", "--no-plots", "--out", str(out)])
        assert rc == 2 and not no_benchmark
        err = capsys.readouterr().err.strip()
        assert "--out folder" in err and len(err.splitlines()) == 1
    created = tmp_path / "new" / "deep"
    # a good --out gets made, then the fake suite's AssertionError: a traceback and status 1
    assert main(["benchmark", "--quick", "--no-ppo", "--no-plots", "--out", str(created)]) == 1
    assert "AssertionError: the suite ran" in capsys.readouterr().err
    assert created.is_dir() and list(created.iterdir()) == []


@pytest.mark.parametrize("policies", ["", " , ", "ppo"])
def test_benchmark_empty_policy_list_is_an_error(tmp_path, no_benchmark, capsys, policies):
    rc = main(["benchmark", "--quick", "--no-ppo", "--policies", policies, "--out", str(tmp_path / "out")])
    assert rc == 2 and not no_benchmark
    assert "--policies" in capsys.readouterr().err


# --------------------------------------------------------------------- item 10: Ray commands
@pytest.mark.parametrize(
    "argv",
    [
        ["map", "--num-cpus", "0"],
        ["map", "--num-cpus", "-3"],
        ["sweep", "smoke", "--num-cpus", "0"],
        ["sweep", "--resume", "x", "--num-cpus", "-1"],
    ],
)
def test_num_cpus_below_one_is_a_usage_error_before_ray_starts(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "--num-cpus" in capsys.readouterr().err
    assert not ray_started()


def test_library_refuses_zero_cpus_before_ray_starts(tmp_path):
    pytest.importorskip("ray")
    from agents.distributed.map_grid import check_num_cpus, compute_map_grid
    from agents.distributed.sweep import run_sweep
    from agents.distributed.sweep_spec import load_sweep

    with pytest.raises(ValueError, match="integer >= 1"):
        compute_map_grid([1.0], [0.05], tmp_path / "map", num_cpus=0, progress=False)
    spec = load_sweep("smoke")
    with pytest.raises(ValueError, match="integer >= 1"):
        run_sweep(spec, tmp_path / "sweep", num_cpus=0)
    with pytest.raises(ValueError, match="less than the 2 CPU"):
        check_num_cpus(None, 1, needed=2)
    check_num_cpus("auto", 0)  # a cluster has its own CPUs
    assert not (tmp_path / "map").exists() and not (tmp_path / "sweep").exists()
    assert not ray_started()


@pytest.mark.parametrize(
    "text, match",
    [
        ("name: x\nseeds: [1, 2\ngrid: {a: 1}\n", r"not valid YAML \(line 3, column 5\)"),
        ("name: [1]\n", "sweep key 'name'"),
        ("name: ../../elsewhere\n", "sweep key 'name'"),
        ("- a\n- b\n", "must hold a mapping"),
    ],
)
def test_malformed_sweep_file_is_one_line_and_status_2(tmp_path, capsys, text, match):
    pytest.importorskip("ray")
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("vibrobot sweep: error:")
    import re

    assert re.search(match, err), err
    assert not (tmp_path / "out").exists() and not ray_started()


def test_map_with_failed_tasks_exits_1(tmp_path, monkeypatch, capsys):
    pytest.importorskip("ray")
    import agents.distributed.map_grid as map_grid

    def half_done(deltas, eps, out, **kw):
        return {
            "maps": [
                {"delta": deltas[0], "eps": eps[0], "v_min": -1.0, "v_max": 1.0, "converged": 4, "n_nodes": 4}
            ],
            "n_phi": 2,
            "complete": False,
        }

    monkeypatch.setattr(map_grid, "compute_map_grid", half_done)
    rc = main(["map", "--delta", "1,1.2", "--out", str(tmp_path), "--no-plot", "--no-progress"])
    assert rc == 1 and "1 of 2 map task(s) failed" in capsys.readouterr().err


def test_exit_statuses_are_documented():
    from vibrobot_cli.main import EXIT_STATUSES

    assert set(EXIT_STATUSES) == {0, 1, 2, 130}
    helptext = build_parser().format_help()
    for code in EXIT_STATUSES:
        assert f"{code} " in helptext
    readme = (ROOT / "agents" / "README.md").read_text()
    section = readme.split("## Exit statuses", 1)[1].split("\n## ", 1)[0]
    for code in EXIT_STATUSES:
        assert f"| {code} |" in section


def test_malformed_hyperparameter_yaml_is_one_line(tmp_path, capsys):
    path = tmp_path / "hp.yaml"
    path.write_text(yaml.safe_dump({"vibrobot_env/VibroBot-v1": {"n_envs": 1}}) + "  - x: [\n")
    assert main(["train", "-c", str(path), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not valid YAML (line" in err
    assert not (tmp_path / "run").exists()


# --------------------------------------------------------------------- config-path (issue 21)
def test_config_path_prints_the_shipped_file_from_any_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["config-path", "ppo/vibrobot"]) == 0
    printed = Path(capsys.readouterr().out.strip())
    assert printed.is_absolute() and printed == (ROOT / "configs" / "ppo" / "vibrobot.yaml").resolve()
    assert main(["config-path", "env/domain_randomized.yaml"]) == 0
    assert capsys.readouterr().out.strip().endswith("domain_randomized.yaml")


def test_config_path_of_an_unknown_name_lists_the_known_ones(capsys):
    assert main(["config-path", "ppo/no_such"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "'ppo/no_such'" in err and "ppo/vibrobot" in err and "benchmark/full" in err
