"""The wheel: built from the repo, installed into a fresh venv, run from an unrelated folder.

The fresh venv (``python -m venv --without-pip``) reuses the dependencies of the running
interpreter's environment through a ``.pth`` file listing its site-packages (a ``.pth`` inside
a folder added that way is not executed, so an editable install of the repo does not leak in);
the test checks that the installed wheel, not the repo, is what gets imported.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest
from conftest import ROOT

SOURCES = ("pyproject.toml", "README.md", "vibrobot_env", "agents", "vibrobot_cli", "configs")


@pytest.fixture(scope="module")
def fresh_venv(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"  # build from a copy: the build leaves build/ and *.egg-info behind
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(
                ROOT / name,
                src / name,
                ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc"),
            )
        else:
            shutil.copy2(ROOT / name, src / name)
    wheels = tmp / "wheels"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "--no-index",
            "-q",
            "-w",
            str(wheels),
            str(src),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    (wheel,) = wheels.glob("vibrobot-*.whl")

    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.run(
            [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    )
    (site / "shared_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    # pip from the shared deps, installing into the fresh venv; --ignore-installed: never
    # touch an installation of vibrobot that the shared environment may hold
    run = subprocess.run(
        [py, "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q", str(wheel)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return venv


def test_pyproject_lists_every_package():
    """pyproject.toml lists the packages (configs/ is mapped to vibrobot_configs, which
    setuptools' package discovery cannot add): the list must name every package of the repo."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("vibrobot_env", "agents", "vibrobot_cli")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert (ROOT / "configs" / "__init__.py").is_file()
    assert listed == found | {"vibrobot_configs"}


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIBROBOT_CACHE_DIR")}
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.slow  # ~80 s: a fresh install compiles every numba kernel once
def test_installed_wheel_runs_the_quick_benchmark(fresh_venv, tmp_path):
    work = tmp_path / "elsewhere"
    work.mkdir()
    run_installed(fresh_venv, ["vibrobot", "benchmark", "--quick", "--no-plots", "--out", "bench"], work)
    data = json.loads((work / "bench" / "results.json").read_text())
    assert data["suite"]["name"] == "quick"
    assert data["suite"]["source"] == "agents:configs/benchmark/quick.yaml"
    assert {"ppo", "ppo_memory", "sac"} <= set(data["results"])  # the packaged models were found
    groups = {g["name"]: g for g in data["suite"]["groups"]}
    assert groups["steps_dr"]["plant"] == "randomized"  # the packaged env config was read


def run_installed(venv: Path, command: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """Run the fresh venv's ``command[0]`` (``vibrobot``, ``python``) with the rest as its
    arguments in ``cwd``; assert it exits 0."""
    rc = subprocess.run(
        [venv / "bin" / command[0], *command[1:]],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert rc.returncode == 0, rc.stdout[-3000:] + rc.stderr[-3000:]
    return rc


def run_python(venv: Path, code: str, cwd: Path) -> subprocess.CompletedProcess:
    """Run ``code`` with the fresh venv's Python in ``cwd``; assert it exits 0."""
    return run_installed(venv, ["python", "-c", code], cwd)


def test_installed_wheel_makes_the_randomized_env(fresh_venv, tmp_path):
    code = """
import sys
import gymnasium as gym
import agents, vibrobot_cli, vibrobot_env
from vibrobot_env.config import load_config, packaged_config_names
for module in (agents, vibrobot_cli, vibrobot_env):
    assert module.__file__.startswith(sys.prefix), (module.__file__, sys.prefix)
assert {"default", "domain_randomized", "one_period"} <= set(packaged_config_names())
cfg = load_config("domain_randomized")
assert cfg["domain_randomization"]["eps"] == [0.042, 0.063]
env = gym.make("vibrobot_env/VibroBot-v1", config=cfg)
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
print("ok", obs.shape)
"""
    rc = run_python(fresh_venv, code, tmp_path)
    assert rc.stdout.startswith("ok")


def test_installed_wheel_runs_the_committed_models_with_the_train_extra_only(fresh_venv, tmp_path):
    """The packaged models of the RL study load and act through gym.make in a process where
    the packages of the other extras (ray, rliable, matplotlib, pygame) cannot be imported:
    the `train` extra is all they need."""
    code = """
import sys
for blocked in ("ray", "rliable", "matplotlib", "pygame", "arch"):
    sys.modules[blocked] = None  # import raises ImportError
import gymnasium as gym
import vibrobot_env
from agents.benchmarking.registry import TRAINED_NAMES, packaged_models
from agents.rl.ensemble import load_trained_policy
models = packaged_models()
assert set(models) == set(TRAINED_NAMES), models
for name, path in models.items():
    assert str(path).startswith(sys.prefix), path
    policy = load_trained_policy(path)
    env = gym.make("vibrobot_env/VibroBot-v1", config=policy.env_overrides or None)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        action, _ = policy.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
    print(name, obs.shape)
print("ok")
"""
    rc = run_python(fresh_venv, code, tmp_path)
    assert rc.stdout.strip().endswith("ok")
    assert "ppo_memory (9,)" in rc.stdout


def test_installed_wheel_ships_every_config(fresh_venv, tmp_path):
    """configs/ is in the wheel as the package vibrobot_configs, file for file, and
    ``vibrobot config-path`` finds the installed copy from an unrelated folder."""
    (wheel,) = (fresh_venv.parent / "wheels").glob("vibrobot-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        shipped = {n.removeprefix("vibrobot_configs/") for n in zf.namelist() if n.endswith(".yaml")}
    assert shipped == {p.relative_to(ROOT / "configs").as_posix() for p in (ROOT / "configs").rglob("*.yaml")}
    rc = run_installed(fresh_venv, ["vibrobot", "config-path", "ppo/vibrobot"], tmp_path)
    path = Path(rc.stdout.strip())
    assert path.is_file() and str(path).startswith(str(fresh_venv)), path
    assert path.read_text() == (ROOT / "configs" / "ppo" / "vibrobot.yaml").read_text()
    code = """
from agents.benchmarking.suite import load_suite
suite = load_suite("quick")
assert suite.source == "agents:configs/benchmark/quick.yaml", suite.source
assert {g.name: g.randomized for g in suite.groups}["steps_dr"]
print("ok")
"""
    assert run_python(fresh_venv, code, tmp_path).stdout.strip() == "ok"
