"""Sweep files: parsing and validation into a :class:`SweepSpec` (the format is described in
:mod:`agents.distributed.sweep`).  Loading a sweep file does not import Ray."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.evaluation.registry import BASELINE_NAMES
from vibrobot_env.files import deep_merge, find_file, read_yaml

__all__ = ["SweepSpec", "config_label", "load_sweep", "parse_sweep", "read_sweep_file"]

_TOP_KEYS = {
    "name",
    "hyperparams",
    "env_id",
    "n_timesteps",
    "seeds",
    "grid",
    "env_settings",
    "train",
    "benchmark",
    "resources",
    "failure",
}
_TRAIN_KEYS = {"eval_freq": 0, "n_eval_episodes": 8, "checkpoint_freq": 0, "threads": 1}
_BENCH_KEYS = {"suite", "baselines"}
_RESOURCE_KEYS = {"cpus_per_trial", "max_concurrent"}
_FAILURE_KEYS = {"max_failures"}


@dataclass
class SweepSpec:
    """A parsed sweep file (see the module docstring); plain data, JSON-serialisable."""

    name: str
    entry: dict[str, Any]
    base_dir: str
    hyperparams_source: str
    env_id: str
    seeds: list[int]
    grid: dict[str, list[Any]]
    env_configs: dict[str, dict[str, Any]]
    suite: dict[str, Any]
    baselines: list[str] = field(default_factory=lambda: ["averaged", "feedback"])
    n_timesteps: int | None = None
    train: dict[str, Any] = field(default_factory=lambda: dict(_TRAIN_KEYS))
    cpus_per_trial: float = 1.0
    max_concurrent: int | None = None
    max_failures: int = 2
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepSpec:
        data = dict(data)
        if not data.pop("faults", None):  # empty in folders written before the hook moved to tests/
            return cls(**data)
        raise ValueError(
            "this sweep was started with fault injection in its spec, which sweep "
            "files no longer accept (see tests/sweep_faults.py)"
        )

    # ------------------------------------------------------------------ trials
    def hyperparam_combos(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [
            dict(zip(keys, values, strict=True))
            for values in itertools.product(*(self.grid[k] for k in keys))
        ]

    @property
    def n_trials(self) -> int:
        return len(self.seeds) * len(self.hyperparam_combos()) * len(self.env_configs)

    def trial_entry(self, hyperparams: dict[str, Any]) -> dict[str, Any]:
        entry = {**copy.deepcopy(self.entry), **copy.deepcopy(hyperparams)}
        entry.pop("env_kwargs", None)
        if self.n_timesteps is not None:
            entry["n_timesteps"] = int(self.n_timesteps)
        return entry

    def hyperparams_for(self, hyperparams: dict[str, Any], env_setting: str) -> Any:
        """The :class:`agents.rl.Hyperparams` of one trial."""
        from agents.rl.hyperparams import parse_hyperparams

        return parse_hyperparams(
            self.trial_entry(hyperparams),
            base_dir=self.base_dir,
            env_config=self.env_configs[env_setting],
            source=self.hyperparams_source,
        )

    def make_suite(self) -> Any:
        from agents.evaluation.suite import Group, Suite

        data = dict(self.suite)
        return Suite(**{**data, "groups": [Group(**g) for g in data["groups"]]})

    def param_space(self) -> dict[str, Any]:
        """Tune's param space: grid searches over seeds, env settings and every axis."""
        from ray import tune

        return {
            "seed": tune.grid_search(list(self.seeds)),
            "env_setting": tune.grid_search(list(self.env_configs)),
            "hyperparams": {k: tune.grid_search(list(v)) for k, v in self.grid.items()},
        }


# ============================================================================ parsing
def _mapping(value: Any, what: str, allowed: set[str] | None = None) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"sweep key {what!r} must be a mapping, got {value!r}")
    if allowed is not None:
        unknown = set(value) - allowed
        if unknown:
            raise ValueError(
                f"unknown sweep key(s) {sorted(what + '.' + k for k in unknown)}; known: {sorted(allowed)}"
            )
    return dict(value)


def _suite_dict(value: Any, base_dir: Path) -> dict[str, Any]:
    from agents.evaluation.suite import default_suite, load_suite

    if value in (None, "default", "quick"):
        suite = default_suite(quick=value == "quick")
    elif isinstance(value, str):
        suite = load_suite(value, base_dir)
    else:
        raise ValueError(
            f"sweep key 'benchmark.suite' must be 'default', 'quick' or a suite YAML path, got {value!r}"
        )
    return dataclasses.asdict(suite)


def _hyperparams_entry(
    hp: Any, base: Path, env_id: str, source: str | None
) -> tuple[dict[str, Any], Path, str]:
    """(zoo entry, its base folder, its source) of the sweep key ``hyperparams``: a zoo file
    (relative to the sweep file, or the name of one in agents/configs/ppo/) or an entry."""
    if isinstance(hp, str):
        try:
            hp_path = find_file(hp, "agents", "configs/ppo", base).resolve()
            content = read_yaml(hp_path)
        except ValueError as err:
            raise ValueError(f"sweep key 'hyperparams': {err}") from None
        if not isinstance(content, dict) or env_id not in content:
            raise ValueError(f"sweep key 'hyperparams': {str(hp_path)!r} has no entry {env_id!r}")
        return dict(content[env_id]), hp_path.parent, str(hp_path)
    if isinstance(hp, dict):
        return dict(hp), base, f"{source or '<sweep>'}:hyperparams"
    raise ValueError(f"sweep key 'hyperparams' must be a file path or a mapping, got {hp!r}")


def _seeds(seeds: Any) -> list[int]:
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(seeds))
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)
    ):
        raise ValueError(
            f"sweep key 'seeds' must be a positive integer or a non-empty list of integers, got {seeds!r}"
        )
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"sweep key 'seeds' has duplicates: {seeds!r}")
    return list(seeds)


def _grid(value: Any) -> dict[str, list[Any]]:
    grid = _mapping(value, "grid")
    for key, values in grid.items():
        if key in ("env_kwargs", "n_timesteps"):
            raise ValueError(
                f"sweep key 'grid.{key}': use "
                f"{'env_settings' if key == 'env_kwargs' else 'n_timesteps'} instead"
            )
        if not isinstance(values, list) or not values:
            raise ValueError(f"sweep key 'grid.{key}' must be a non-empty list, got {values!r}")
    return grid


def _n_timesteps(value: Any) -> int | None:
    if value is None:
        return None
    try:
        n = int(float(value))
    except (TypeError, ValueError):
        raise ValueError(f"sweep key 'n_timesteps' must be a number, got {value!r}") from None
    if n < 1:
        raise ValueError(f"sweep key 'n_timesteps' must be >= 1, got {n}")
    return n


def _train(value: Any) -> dict[str, int]:
    train = {**_TRAIN_KEYS, **_mapping(value, "train", set(_TRAIN_KEYS))}
    for key, v in train.items():
        try:
            train[key] = int(float(v))
        except (TypeError, ValueError):
            raise ValueError(f"sweep key 'train.{key}' must be a number, got {v!r}") from None
        if train[key] < (1 if key in ("threads", "n_eval_episodes") else 0):
            raise ValueError(f"sweep key 'train.{key}' = {train[key]} is out of range")
    return train


def _baselines(value: Any) -> list[str]:
    baselines = ["averaged", "feedback"] if value is None else value
    if not isinstance(baselines, list) or not all(isinstance(b, str) for b in baselines):
        raise ValueError(f"sweep key 'benchmark.baselines' must be a list of names, got {baselines!r}")
    bad = [b for b in baselines if b not in BASELINE_NAMES]
    if bad:
        raise ValueError(
            f"sweep key 'benchmark.baselines': unknown policy name(s) {bad}; known: {sorted(BASELINE_NAMES)}"
        )
    return list(baselines)


def _resources(res: dict[str, Any], fail: dict[str, Any]) -> tuple[float, int | None, int]:
    """(cpus_per_trial, max_concurrent, max_failures)."""
    cpus = float(res.get("cpus_per_trial", 1))
    if not cpus > 0:
        raise ValueError(f"sweep key 'resources.cpus_per_trial' must be > 0, got {cpus!r}")
    max_conc = res.get("max_concurrent")
    if max_conc is not None and (isinstance(max_conc, bool) or not isinstance(max_conc, int) or max_conc < 1):
        raise ValueError(
            f"sweep key 'resources.max_concurrent' must be null or an integer >= 1, got {max_conc!r}"
        )
    max_failures = fail.get("max_failures", 2)
    if isinstance(max_failures, bool) or not isinstance(max_failures, int) or max_failures < -1:
        raise ValueError(
            f"sweep key 'failure.max_failures' must be an integer >= -1 (-1: retry "
            f"forever), got {max_failures!r}"
        )
    return cpus, max_conc, max_failures


def _env_configs(settings: Any, base_env: dict[str, Any], base: Path) -> dict[str, dict[str, Any]]:
    """The training env of every named setting: the hyperparameter file's env config, replaced
    by ``config_file`` if given (a path relative to the sweep file or a packaged env config
    name), with the setting's overrides merged in; the nominal plant may not change."""
    from vibrobot_env.config import load_config, make_config, plant_params
    from vibrobot_env.params import VibroParams

    nominal = VibroParams.prototype()
    out = {}
    for sname, over in _mapping(settings or {"default": {}}, "env_settings").items():
        over = _mapping(over, f"env_settings.{sname}")
        cfg = base_env
        try:
            if over.get("config_file"):
                cfg = load_config(over.pop("config_file"), base)
            cfg = make_config(deep_merge(cfg, over))
        except ValueError as err:
            raise ValueError(f"sweep key 'env_settings.{sname}': {err}") from None
        if plant_params(cfg) != nominal:
            raise ValueError(
                f"sweep key 'env_settings.{sname}' changes the nominal plant: the "
                "benchmark and the PPO velocity normalisation are defined on the "
                "prototype; vary the plant with domain_randomization instead"
            )
        out[str(sname)] = cfg
    return out


def _experiment_name(name: Any) -> str:
    """The experiment folder name: letters, digits, ``.``, ``_``, ``-`` (not leading ``.``)."""
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9._-]*", name):
        raise ValueError(
            "sweep key 'name' (the experiment folder name) must be a string of "
            f"letters, digits, '.', '_' and '-', got {name!r}"
        )
    return name


def parse_sweep(
    data: dict[str, Any],
    base_dir: str | os.PathLike[str] = ".",
    name: str = "sweep",
    source: str | None = None,
) -> SweepSpec:
    """Validate a sweep mapping (the content of a sweep file) and resolve its paths.

    Raises ``ValueError`` naming the offending key.  Parses every trial's hyperparameters
    once (imports stable-baselines3 and torch, not Ray).
    """
    from agents.rl.hyperparams import parse_hyperparams
    from vibrobot_env.registration import ENV_ID

    if not isinstance(data, dict):
        raise ValueError(f"a sweep file must hold a mapping, got {type(data).__name__}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ValueError(f"unknown sweep key(s) {sorted(unknown)}; known: {sorted(_TOP_KEYS)}")
    base = Path(base_dir).resolve()
    env_id = str(data.get("env_id", ENV_ID))
    entry, hp_dir, hp_source = _hyperparams_entry(data.get("hyperparams", "vibrobot"), base, env_id, source)
    bench = _mapping(data.get("benchmark"), "benchmark", _BENCH_KEYS)
    cpus, max_conc, max_failures = _resources(
        _mapping(data.get("resources"), "resources", _RESOURCE_KEYS),
        _mapping(data.get("failure"), "failure", _FAILURE_KEYS),
    )
    spec = SweepSpec(
        name=_experiment_name(data.get("name", name)),
        entry=entry,
        base_dir=str(hp_dir),
        hyperparams_source=hp_source,
        env_id=env_id,
        seeds=_seeds(data.get("seeds", [0])),
        grid=_grid(data.get("grid")),
        env_configs={},
        suite=_suite_dict(bench.get("suite"), base),
        baselines=_baselines(bench.get("baselines")),
        n_timesteps=_n_timesteps(data.get("n_timesteps")),
        train=_train(data.get("train")),
        cpus_per_trial=cpus,
        max_concurrent=max_conc,
        max_failures=max_failures,
        source=source,
    )
    if not spec.name or "/" in spec.name or spec.name.startswith("."):
        raise ValueError(f"sweep key 'name' must be a plain folder name, got {spec.name!r}")
    base_hp = parse_hyperparams(dict(entry), base_dir=hp_dir, source=hp_source)
    spec.env_configs = _env_configs(data.get("env_settings"), base_hp.env_config, base)
    for combo in spec.hyperparam_combos():  # every trial's hyperparameters parse
        for sname in spec.env_configs:
            try:
                spec.hyperparams_for(combo, sname)
            except ValueError as err:
                raise ValueError(f"sweep {spec.name!r}, hyperparameters {combo}: {err}") from None
    json.dumps(spec.to_dict())  # plain data only
    return spec


def read_sweep_file(path: str | os.PathLike[str]) -> tuple[dict[str, Any], Path]:
    """The mapping in a sweep YAML and the file's path: ``path`` is a file path or the name of
    a sweep shipped in ``agents/configs/sweep/`` (``default``, ``smoke``)."""
    path = find_file(path, "agents", "configs/sweep")
    data = read_yaml(path, "sweep file")
    if not isinstance(data, dict):
        raise ValueError(f"sweep file {str(path)!r} must hold a mapping")
    return data, path


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep YAML file (a path, or a packaged name, see
    :func:`read_sweep_file`)."""
    data, path = read_sweep_file(path)
    try:
        return parse_sweep(data, path.parent, name=path.stem, source=str(path.resolve()))
    except ValueError as err:
        if str(path) in str(err):
            raise
        raise ValueError(f"sweep file {str(path)!r}: {err}") from None


# ============================================================================ labels
def _short(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= 24 else text[:21] + "..."


def config_label(hyperparams: dict[str, Any], env_setting: str, n_settings: int = 2) -> str:
    """``"key=value,... env=name"`` (the env part only when the sweep has several)."""
    parts = [f"{k}={_short(v)}" for k, v in hyperparams.items()]
    if n_settings > 1 or not parts:
        parts.append(f"env={env_setting}")
    return " ".join(parts)
