"""The shared file helpers of vibrobot_env.files: merge, YAML, JSON, packaged configs."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import ROOT

from vibrobot_env.config import config_file, load_config, make_config, packaged_config_names
from vibrobot_env.files import CONFIGS_PACKAGE, deep_merge, find_file, json_safe, packaged_file, read_yaml


def test_deep_merge_merges_mappings_and_replaces_the_rest():
    base = {"a": {"x": 1, "y": [1, 2]}, "b": 2, "c": {"z": 0}}
    over = {"a": {"y": [3], "w": {"q": 1}}, "b": {"n": 1}}
    out = deep_merge(base, over)
    assert out == {"a": {"x": 1, "y": [3], "w": {"q": 1}}, "b": {"n": 1}, "c": {"z": 0}}
    assert base == {"a": {"x": 1, "y": [1, 2]}, "b": 2, "c": {"z": 0}}  # untouched
    out["c"]["z"] = 5
    assert base["c"]["z"] == 0  # no shared parts


def test_json_safe_rule():
    value = {
        1: (np.float64(math.inf), -math.inf, math.nan),
        "a": np.arange(2),
        "b": np.bool_(1),
        "c": None,
        "d": object,
    }
    out = json_safe(value)
    assert out == {"1": ["inf", "-inf", None], "a": [0, 1], "b": True, "c": None, "d": repr(object)}
    json.dumps(out, allow_nan=False)
    # the rule of the committed tuning log: its floats written back give the same file
    path = ROOT / "agents" / "feedback_tuning.json"
    log = json.loads(path.read_text())
    raw = {**log, "best": {k: float(v) for k, v in log["best"].items()}}
    assert json_safe(raw) == log


def test_read_yaml_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1,\n")
    with pytest.raises(ValueError, match="thing .*bad.yaml.* is not valid YAML"):
        read_yaml(bad, "thing")
    with pytest.raises(ValueError, match="cannot read thing .*missing.yaml"):
        read_yaml(tmp_path / "missing.yaml", "thing")


def test_packaged_configs_by_name_or_path(tmp_path, monkeypatch):
    assert {"default", "domain_randomized", "one_period"} <= set(packaged_config_names())
    dr = load_config("domain_randomized")
    assert (
        dr
        == load_config("domain_randomized.yaml")
        == load_config(ROOT / "configs" / "env" / "domain_randomized.yaml")
    )
    assert load_config("default") == make_config()
    assert config_file("one_period") == packaged_file(CONFIGS_PACKAGE, "env", "one_period.yaml")
    # a file in the working directory (or base_dir) wins over the packaged one of that name
    (tmp_path / "default.yaml").write_text("env: {periods_per_step: 2}\n")
    assert load_config("default.yaml", tmp_path)["periods_per_step"] == 2
    monkeypatch.chdir(tmp_path)
    assert load_config("default.yaml")["periods_per_step"] == 2
    assert find_file("vibrobot", CONFIGS_PACKAGE, "ppo").name == "vibrobot.yaml"
    with pytest.raises(ValueError, match="cannot read config file"):
        load_config("no_such_config")


def test_a_shipped_config_is_recorded_by_its_place_in_configs(tmp_path, monkeypatch):
    """Run records name a shipped config the same way from any checkout or working folder;
    any other file keeps the path it was given."""
    from vibrobot_env.files import recorded_config_path

    shipped = find_file("vibrobot_history", CONFIGS_PACKAGE, "ppo")
    assert recorded_config_path(shipped) == "configs/ppo/vibrobot_history.yaml"
    monkeypatch.chdir(tmp_path)
    relative = ROOT / "configs" / "ppo" / ".." / "dagger" / "vibrobot_history.yaml"
    assert recorded_config_path(relative) == "configs/dagger/vibrobot_history.yaml"
    own = tmp_path / "mine.yaml"
    own.write_text("{}\n")
    assert recorded_config_path(own) == str(own)
    assert recorded_config_path("mine.yaml") == "mine.yaml"
    assert recorded_config_path("") == ""
