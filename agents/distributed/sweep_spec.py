"""Sweep files: parsing and validation into a :class:`SweepSpec` (the format: docs/agents_design.md,
section ``agents/distributed/sweep.py``).  Loading a sweep file does not import Ray."""

from __future__ import annotations

import copy
import dataclasses
import itertools
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.benchmarking.suite import Group, Suite, default_suite, load_suite
from agents.distributed.sweep_schema import TRAIN_DEFAULTS, check_sweep_schema
from agents.rl.hyperparams import packaged_folder, parse_hyperparams, resolve_algorithm
from vibrobot_env.config import load_config, make_config, plant_params
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import CONFIGS_PACKAGE, deep_merge, find_file, read_yaml
from vibrobot_env.params import VibroParams
from vibrobot_env.registration import ENV_ID

__all__ = ["SweepSpec", "config_label", "load_sweep", "parse_sweep", "read_sweep_file", "trial_point"]


def trial_point(config: dict[str, Any]) -> dict[str, Any]:
    """``{algorithm, seed, env_setting, hyperparams}`` of a trial's Tune config: a sweep with
    ``algorithms`` draws ``run = {algorithm, seed}`` from one list (each algorithm has its own
    seeds), a sweep without has a ``seed`` axis and no algorithm name (None)."""
    run = config.get("run") or {}
    return {
        "algorithm": run.get("algorithm"),
        "seed": run.get("seed", config.get("seed")),
        "env_setting": config.get("env_setting"),
        "hyperparams": dict(config.get("hyperparams") or {}),
    }


@dataclass
class SweepSpec:
    """A parsed sweep file (the format: docs/agents_design.md); plain data, JSON-serialisable."""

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
    train: dict[str, Any] = field(default_factory=lambda: dict(TRAIN_DEFAULTS))
    cpus_per_trial: float = 1.0
    max_concurrent: int | None = None
    max_failures: int = 2
    source: str | None = None
    algorithms: dict[str, dict[str, Any]] = field(default_factory=dict)
    results_dir: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepSpec:
        data = dict(data)
        if not data.pop("faults", None):  # empty in folders written before the hook moved to tests/
            return cls(**data)
        raise UserInputError(
            "this sweep was started with fault injection in its spec, which sweep "
            "files no longer accept (see tests/sweep_faults.py)"
        )

    # ------------------------------------------------------------------ trials
    def runs(self) -> list[dict[str, Any]]:
        """``{algorithm, seed}`` of every run: each algorithm's seeds (``algorithm`` None
        for a sweep without ``algorithms``)."""
        if not self.algorithms:
            return [{"algorithm": None, "seed": s} for s in self.seeds]
        return [{"algorithm": a, "seed": s} for a, block in self.algorithms.items() for s in block["seeds"]]

    def algo_of(self, algorithm: str | None) -> str:
        """The SB3 algorithm (``ppo``, ``sac``, ...) of a run."""
        return "ppo" if algorithm is None else str(self.algorithms[algorithm]["algo"])

    def hyperparam_combos(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [
            dict(zip(keys, values, strict=True))
            for values in itertools.product(*(self.grid[k] for k in keys))
        ]

    @property
    def n_trials(self) -> int:
        return len(self.runs()) * len(self.hyperparam_combos()) * len(self.env_configs)

    def trial_entry(self, hyperparams: dict[str, Any], algorithm: str | None = None) -> dict[str, Any]:
        block = self.algorithms[algorithm] if algorithm is not None else None
        base = self.entry if block is None else block["entry"]
        entry = {**copy.deepcopy(base), **copy.deepcopy(hyperparams)}
        entry.pop("env_kwargs", None)
        n_timesteps = (
            self.n_timesteps if block is None or block.get("n_timesteps") is None else block["n_timesteps"]
        )
        if n_timesteps is not None:
            entry["n_timesteps"] = int(n_timesteps)
        return entry

    def env_config_for(self, env_setting: str, algorithm: str | None = None) -> dict[str, Any]:
        """The training env config of a trial: its algorithm's (a sweep with ``algorithms``)
        or its env setting's."""
        if algorithm is None:
            return self.env_configs[env_setting]
        return self.algorithms[algorithm]["env_config"]

    def hyperparams_for(
        self, hyperparams: dict[str, Any], env_setting: str, algorithm: str | None = None
    ) -> Any:
        """The :class:`agents.rl.Hyperparams` of one trial (of ``algorithm``, a name of
        ``algorithms``, when the sweep has them: its own file, env and budget)."""

        block = None if algorithm is None else self.algorithms[algorithm]
        return parse_hyperparams(
            self.trial_entry(hyperparams, algorithm),
            base_dir=self.base_dir if block is None else block["base_dir"],
            env_config=self.env_config_for(env_setting, algorithm),
            source=self.hyperparams_source if block is None else block["hyperparams_source"],
            algo=self.algo_of(algorithm),
        )

    def make_suite(self) -> Any:

        data = dict(self.suite)
        return Suite(**{**data, "groups": [Group(**g) for g in data["groups"]]})

    def param_space(self) -> dict[str, Any]:
        """Tune's param space: grid searches over seeds, env settings and every axis."""
        # deferred: Ray (ray extra) is optional
        from ray import tune

        if self.algorithms:
            # seed by seed across the algorithms, so that a study stopped early has every
            # algorithm's first seeds
            order = {name: k for k, name in enumerate(self.algorithms)}
            runs = sorted(
                self.runs(),
                key=lambda r: (
                    self.algorithms[r["algorithm"]]["seeds"].index(r["seed"]),
                    order[r["algorithm"]],
                ),
            )
            return {
                "run": tune.grid_search(runs),
                "env_setting": tune.grid_search(list(self.env_configs)),
                "hyperparams": {k: tune.grid_search(list(v)) for k, v in self.grid.items()},
            }
        return {
            "seed": tune.grid_search(list(self.seeds)),
            "env_setting": tune.grid_search(list(self.env_configs)),
            "hyperparams": {k: tune.grid_search(list(v)) for k, v in self.grid.items()},
        }


# ============================================================================ parsing
def _count(value: Any, what: str, minimum: int) -> int:
    """``value`` (a number or a numeric string, as the schema allows) as an int >= ``minimum``."""
    n = int(float(value))
    if n < minimum:
        raise UserInputError(f"sweep key {what!r} must be >= {minimum}, got {n}")
    return n


def _seed_list(seeds: int | list[int]) -> list[int]:
    """The sweep key ``seeds``: a count ``n`` (seeds ``0 .. n-1``) or the list of seeds."""
    return list(range(seeds)) if isinstance(seeds, int) else list(seeds)


def _n_timesteps(value: Any, what: str = "n_timesteps") -> int | None:
    return None if value is None else _count(value, what, 1)


def _suite_dict(value: str | None, base_dir: Path) -> dict[str, Any]:
    if value in (None, "default", "quick"):
        suite = default_suite(quick=value == "quick")
    else:
        suite = load_suite(value, base_dir)
    return dataclasses.asdict(suite)


def _hyperparams_entry(
    hp: str | dict[str, Any], base: Path, env_id: str, source: str | None, folder: str = "ppo"
) -> tuple[dict[str, Any], Path, str]:
    """(zoo entry, its base folder, its source) of the sweep key ``hyperparams``: a zoo file
    (relative to the sweep file, or the name of one in configs/``folder``/) or an entry."""
    if isinstance(hp, dict):
        return dict(hp), base, f"{source or '<sweep>'}:hyperparams"
    try:
        hp_path = find_file(hp, CONFIGS_PACKAGE, folder, base).resolve()
        content = read_yaml(hp_path)
    except ValueError as err:
        raise UserInputError(f"sweep key 'hyperparams': {err}") from None
    if not isinstance(content, dict) or env_id not in content:
        raise UserInputError(f"sweep key 'hyperparams': {str(hp_path)!r} has no entry {env_id!r}")
    return dict(content[env_id]), hp_path.parent, str(hp_path)


def _check_grid(grid: dict[str, list[Any]]) -> None:
    for key in grid:
        if key in ("env_kwargs", "n_timesteps"):
            instead = "env_settings" if key == "env_kwargs" else "n_timesteps"
            raise UserInputError(f"sweep key 'grid.{key}': use {instead} instead")


def _train(value: dict[str, Any] | None) -> dict[str, int]:
    train = {**TRAIN_DEFAULTS, **(value or {})}
    return {
        k: _count(v, f"train.{k}", 1 if k in ("threads", "n_eval_episodes") else 0) for k, v in train.items()
    }


def _env_configs(
    settings: dict[str, Any] | None, base_env: dict[str, Any], base: Path
) -> dict[str, dict[str, Any]]:
    """The training env of every named setting: the hyperparameter file's env config, replaced
    by ``config_file`` if given (a path relative to the sweep file or a packaged env config
    name), with the setting's overrides merged in; the nominal plant may not change."""
    nominal = VibroParams.prototype()
    out = {}
    for sname, over in (settings or {"default": {}}).items():
        over = dict(over or {})
        cfg = base_env
        try:
            if over.get("config_file"):
                cfg = load_config(over.pop("config_file"), base)
            cfg = make_config(deep_merge(cfg, over))
        except ValueError as err:
            raise UserInputError(f"sweep key 'env_settings.{sname}': {err}") from None
        if plant_params(cfg) != nominal:
            raise UserInputError(
                f"sweep key 'env_settings.{sname}' changes the nominal plant: the "
                "benchmark and the PPO velocity normalisation are defined on the "
                "prototype; vary the plant with domain_randomization instead"
            )
        out[str(sname)] = cfg
    return out


def _algorithms(
    blocks: dict[str, Any], base: Path, env_id: str, seeds: list[int], source: str | None
) -> dict[str, Any]:
    """The sweep key ``algorithms``: name -> ``{hyperparams, algo, seeds, n_timesteps}``
    (``hyperparams`` as the top-level key; ``algo`` default: the file's folder name or ppo;
    ``seeds`` default: the sweep's), each parsed once."""
    out: dict[str, Any] = {}
    for name, block in blocks.items():
        what = f"algorithms.{name}"
        given = block.get("algo")
        try:
            entry, hp_dir, hp_source = _hyperparams_entry(
                block["hyperparams"], base, env_id, source, packaged_folder(given)
            )
            algo = resolve_algorithm(given, hp_source)
            hp = parse_hyperparams(dict(entry), base_dir=hp_dir, source=hp_source, algo=algo)
            n_timesteps = _n_timesteps(block.get("n_timesteps"), f"{what}.n_timesteps")
        except ValueError as err:
            raise UserInputError(f"sweep key {what!r}: {err}") from None
        out[str(name)] = {
            "algo": algo,
            "entry": entry,
            "base_dir": str(hp_dir),
            "hyperparams_source": hp_source,
            "env_config": hp.env_config,
            "seeds": _seed_list(block["seeds"]) if "seeds" in block else list(seeds),
            "n_timesteps": n_timesteps,
        }
    return out


def parse_sweep(
    data: dict[str, Any],
    base_dir: str | os.PathLike[str] = ".",
    name: str = "sweep",
    source: str | None = None,
) -> SweepSpec:
    """Validate a sweep mapping (the content of a sweep file) and resolve its paths.

    Raises ``UserInputError`` (a ``ValueError``) naming the offending key: first the schema
    (:data:`SWEEP_SCHEMA`), then the rules across keys and files.  Parses every trial's
    hyperparameters once (imports stable-baselines3 and torch, not Ray).
    """
    if not isinstance(data, dict):
        raise UserInputError(f"a sweep file must hold a mapping, got {type(data).__name__}")
    check_sweep_schema({**data, "name": data.get("name", name)})
    base = Path(base_dir).resolve()
    env_id = str(data.get("env_id", ENV_ID))
    if "algorithms" in data:
        clash = [k for k in ("hyperparams", "grid", "env_settings") if data.get(k)]
        if clash:
            raise UserInputError(
                f"sweep keys {clash} cannot be combined with 'algorithms' (each algorithm "
                "trains on its own hyperparameter file and its env)"
            )
    entry, hp_dir, hp_source = _hyperparams_entry(data.get("hyperparams", "vibrobot"), base, env_id, source)
    bench = data.get("benchmark") or {}
    resources = data.get("resources") or {}
    grid = dict(data.get("grid") or {})
    _check_grid(grid)
    results_dir = data.get("results_dir")
    spec = SweepSpec(
        name=data.get("name", name),
        entry=entry,
        base_dir=str(hp_dir),
        hyperparams_source=hp_source,
        env_id=env_id,
        seeds=_seed_list(data.get("seeds", [0])),
        grid=grid,
        env_configs={},
        suite=_suite_dict(bench.get("suite"), base),
        baselines=list(bench.get("baselines") or ["averaged", "feedback"]),
        n_timesteps=_n_timesteps(data.get("n_timesteps")),
        train=_train(data.get("train")),
        cpus_per_trial=float(resources.get("cpus_per_trial", 1)),
        max_concurrent=resources.get("max_concurrent"),
        max_failures=(data.get("failure") or {}).get("max_failures", 2),
        source=source,
        results_dir=None if results_dir is None else str(Path(results_dir).resolve()),
    )
    if "algorithms" in data:
        spec.algorithms = _algorithms(data["algorithms"], base, env_id, spec.seeds, source)
    base_hp = parse_hyperparams(dict(entry), base_dir=hp_dir, source=hp_source)
    spec.env_configs = _env_configs(data.get("env_settings"), base_hp.env_config, base)
    for combo in spec.hyperparam_combos():  # every trial's hyperparameters parse
        for sname in spec.env_configs:
            try:
                spec.hyperparams_for(combo, sname)
            except ValueError as err:
                raise UserInputError(f"sweep {spec.name!r}, hyperparameters {combo}: {err}") from None
    json.dumps(spec.to_dict())  # plain data only
    return spec


def read_sweep_file(path: str | os.PathLike[str]) -> tuple[dict[str, Any], Path]:
    """The mapping in a sweep YAML and the file's path: ``path`` is a file path or the name of
    a sweep shipped in ``configs/sweep/`` (``default``, ``smoke``)."""
    path = find_file(path, CONFIGS_PACKAGE, "sweep")
    data = read_yaml(path, "sweep file")
    if not isinstance(data, dict):
        raise UserInputError(f"sweep file {str(path)!r} must hold a mapping")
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
        raise UserInputError(f"sweep file {str(path)!r}: {err}") from None


# ============================================================================ labels
def _short(value: Any) -> str:
    text = value if isinstance(value, str) else json.dumps(value)
    return text if len(text) <= 24 else text[:21] + "..."


def config_label(
    hyperparams: dict[str, Any], env_setting: str, n_settings: int = 2, algorithm: str | None = None
) -> str:
    """``"algorithm key=value,... env=name"`` (the env part only when the sweep has several)."""
    parts = [] if algorithm is None else [algorithm]
    parts += [f"{k}={_short(v)}" for k, v in hyperparams.items()]
    if n_settings > 1 or not parts:
        parts.append(f"env={env_setting}")
    return " ".join(parts)
