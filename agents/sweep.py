"""Sweeps of PPO training on Ray Tune: seeds x hyperparameters x env settings, then the benchmark.

A *trial* is one PPO training run (:func:`agents.ppo.train`, stable-baselines3 on the batched
SB3 adapter of VibroBot-v0) followed by the tracking benchmark (:func:`agents.benchmark.
run_benchmark`) of the trained policy.  A *sweep* runs one trial per combination of seed,
hyperparameter values and env setting on a Ray cluster -- a local Ray instance by default --
and summarises the benchmark metrics over the seeds of each configuration (mean, standard
deviation, min, max) against the model-based baselines
(:class:`~agents.policies.AveragedModelController`, :class:`~agents.policies.FeedbackController`),
which are deterministic and run once per sweep.  ``vibrobot sweep`` is the command line.

Sweep file (``configs/sweep/*.yaml``)
-------------------------------------
::

    name: lr_x_env                 # experiment folder name (default: the file's stem)
    hyperparams: ../ppo/vibrobot.yaml   # zoo-style file (relative to this file) or an inline entry
    env_id: vibrobot_env/VibroBot-v0    # entry of that file
    n_timesteps: 200000            # per trial (default: the file's n_timesteps)
    seeds: [0, 1, 2]               # or an integer n: seeds 0 .. n-1
    grid:                          # hyperparameter axes, full product; values replace the entry's
      learning_rate: [lin_3e-4, lin_1e-3]
      n_epochs: [5, 10]
    env_settings:                  # named training-env variants (default: {default: {}})
      randomized: {}               # {} = the hyperparameter file's env
      nominal: {config_file: ../env/default.yaml}   # a config file replaces it first,
      noisy: {observation_noise: {velocity: 0.03}}  # then these overrides are merged in
    train: {eval_freq: 50000, n_eval_episodes: 16, checkpoint_freq: 50000, threads: 1}
    benchmark:
      suite: quick                 # default | quick | a suite YAML (relative to this file)
      baselines: [averaged, feedback]   # names of agents.benchmark.standard_policies
    resources: {cpus_per_trial: 1, max_concurrent: null}
    failure: {max_failures: 2}     # Ray Tune FailureConfig: retries of a crashing trial

Env settings change the *training* env only; every trial and baseline is benchmarked on the
same suite (so the numbers are comparable).  A setting may not change the nominal plant
(``plant``): the benchmark and the PPO model's velocity normalisation are defined on the
prototype -- vary the plant with ``domain_randomization`` instead.

Fault tolerance
---------------
* A trial reports a Ray Tune checkpoint (the SB3 checkpoint files written by
  :func:`agents.ppo.train` every ``train.checkpoint_freq`` timesteps, then the final model).
  A crashing trial is retried up to ``failure.max_failures`` times (Tune's ``FailureConfig``),
  from its latest checkpoint: training resumes from the last SB3 checkpoint, a trial that
  had finished training only reruns the benchmark.  The other trials go on; a trial that
  still fails is reported (``status: error`` with the error) and the sweep completes.
* Everything lives in the experiment folder ``<out>/<name>``: Tune's experiment state, one
  folder per trial (``params.json``, ``result.json``, checkpoints), and this module's
  ``sweep_spec.json``, ``baselines.json`` and results.  An interrupted sweep (Ctrl-C, a
  killed driver) is resumed with ``vibrobot sweep --resume <out>/<name>``
  (:func:`resume_sweep`, ``Tuner.restore``): finished trials are kept, unfinished ones restart
  from their latest checkpoint; ``--retry-failed`` also reruns the trials that errored.

Results (in the experiment folder)
----------------------------------
``sweep_results.json`` (``schema`` "vibrobot-sweep", version 1)::

    {"schema", "schema_version", "name", "created", "command", "experiment_path",
     "complete": bool,                  # every trial finished (ok or error)
     "metrics": [...], "groups": [...], # benchmark metric and group names ("overall" last)
     "baselines": {policy: {group: {metric: float}}},
     "configs": [{"label", "hyperparams", "env_setting", "seeds", "n_ok", "failed_seeds",
                  "metrics": {group: {metric: {"mean", "std", "min", "max", "n", "values"}}},
                  "ratio_to": {baseline: {"mean", "std", "min", "max", "n", "values"}}}],
     "trials": [{"trial_id", "label", "seed", "hyperparams", "env_setting", "status",
                 "error", "failures", "path", "num_timesteps", "train_time_s", "overall"}],
     "n_trials", "n_ok", "n_error", "n_unfinished"}

``std`` is the sample standard deviation over seeds (null for one seed); ``ratio_to`` is the
per-seed ratio of the overall ``mean_abs_error`` to each baseline's.  Also written:
``sweep_table.txt`` (the table printed by ``vibrobot sweep``) and ``sweep.png`` (overall
tracking error per configuration: every seed, mean +- std, and the baselines).

This module imports Ray only inside the functions that need it; loading a sweep file does not.
"""

from __future__ import annotations

import copy
import dataclasses
import io
import itertools
import json
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "SCHEMA_VERSION",
    "SweepSpec",
    "TrialFailure",
    "load_sweep",
    "parse_sweep",
    "plot_sweep",
    "resume_sweep",
    "run_sweep",
    "run_trial",
    "summarize",
    "sweep_table",
]

SCHEMA_VERSION = 1
SPEC_FILE = "sweep_spec.json"
BASELINES_FILE = "baselines.json"
RESULTS_FILE = "sweep_results.json"
TABLE_FILE = "sweep_table.txt"
PLOT_FILE = "sweep.png"
#: Metric reported by a trial when its benchmark has finished.
DONE_KEY = "benchmark_done"

_TOP_KEYS = {"name", "hyperparams", "env_id", "n_timesteps", "seeds", "grid", "env_settings",
             "train", "benchmark", "resources", "failure", "faults"}
_TRAIN_KEYS = {"eval_freq": 0, "n_eval_episodes": 8, "checkpoint_freq": 0, "threads": 1}
_BENCH_KEYS = {"suite", "baselines"}
_RESOURCE_KEYS = {"cpus_per_trial", "max_concurrent"}
_FAILURE_KEYS = {"max_failures"}


class TrialFailure(RuntimeError):
    """Raised inside a trial by the fault injection of a sweep spec (tests)."""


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
    faults: list[dict[str, Any]] = field(default_factory=list)
    source: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SweepSpec:
        return cls(**data)

    # ------------------------------------------------------------------ trials
    def hyperparam_combos(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, values, strict=True))
                for values in itertools.product(*(self.grid[k] for k in keys))]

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
        """The :class:`agents.ppo.Hyperparams` of one trial (imports stable-baselines3)."""
        from agents.ppo import parse_hyperparams

        return parse_hyperparams(self.trial_entry(hyperparams), base_dir=self.base_dir,
                                 env_config=self.env_configs[env_setting],
                                 source=self.hyperparams_source)

    def make_suite(self) -> Any:
        from agents.benchmark import Group, Suite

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
def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _mapping(value: Any, what: str, allowed: set[str] | None = None) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"sweep key {what!r} must be a mapping, got {value!r}")
    if allowed is not None:
        unknown = set(value) - allowed
        if unknown:
            raise ValueError(f"unknown sweep key(s) {sorted(what + '.' + k for k in unknown)}; "
                             f"known: {sorted(allowed)}")
    return dict(value)


def _suite_dict(value: Any, base_dir: Path) -> dict[str, Any]:
    from agents.benchmark import default_suite, load_suite

    if value in (None, "default", "quick"):
        suite = default_suite(quick=value == "quick")
    elif isinstance(value, str):
        suite = load_suite(base_dir / value)
    else:
        raise ValueError(f"sweep key 'benchmark.suite' must be 'default', 'quick' or a suite "
                         f"YAML path, got {value!r}")
    return dataclasses.asdict(suite)


def parse_sweep(data: dict[str, Any], base_dir: str | os.PathLike[str] = ".",
                name: str = "sweep", source: str | None = None) -> SweepSpec:
    """Validate a sweep mapping (the content of a sweep file) and resolve its paths.

    Raises ``ValueError`` naming the offending key.  Parses every trial's hyperparameters
    once (imports stable-baselines3 and torch, not Ray).
    """
    from vibrobot_env.config import load_config, make_config, plant_params
    from vibrobot_env.params import VibroParams
    from vibrobot_env.registration import ENV_ID

    if not isinstance(data, dict):
        raise ValueError(f"a sweep file must hold a mapping, got {type(data).__name__}")
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ValueError(f"unknown sweep key(s) {sorted(unknown)}; known: {sorted(_TOP_KEYS)}")
    base = Path(base_dir).resolve()
    env_id = str(data.get("env_id", ENV_ID))

    hp = data.get("hyperparams", "../ppo/vibrobot.yaml")
    if isinstance(hp, str):
        import yaml

        hp_path = (base / hp).resolve()
        try:
            content = yaml.safe_load(hp_path.read_text())
        except OSError as err:
            raise ValueError(f"sweep key 'hyperparams': cannot read {str(hp_path)!r}: {err}") \
                from None
        if not isinstance(content, dict) or env_id not in content:
            raise ValueError(f"sweep key 'hyperparams': {str(hp_path)!r} has no entry {env_id!r}")
        entry, hp_dir, hp_source = dict(content[env_id]), hp_path.parent, str(hp_path)
    elif isinstance(hp, dict):
        entry, hp_dir, hp_source = dict(hp), base, f"{source or '<sweep>'}:hyperparams"
    else:
        raise ValueError(f"sweep key 'hyperparams' must be a file path or a mapping, got {hp!r}")

    seeds = data.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(seeds))
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)):
        raise ValueError(f"sweep key 'seeds' must be a positive integer or a non-empty list of "
                         f"integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"sweep key 'seeds' has duplicates: {seeds!r}")

    grid = _mapping(data.get("grid"), "grid")
    for key, values in grid.items():
        if key in ("env_kwargs", "n_timesteps"):
            raise ValueError(f"sweep key 'grid.{key}': use "
                             f"{'env_settings' if key == 'env_kwargs' else 'n_timesteps'} instead")
        if not isinstance(values, list) or not values:
            raise ValueError(f"sweep key 'grid.{key}' must be a non-empty list, got {values!r}")

    n_timesteps = data.get("n_timesteps")
    if n_timesteps is not None:
        try:
            n_timesteps = int(float(n_timesteps))
        except (TypeError, ValueError):
            raise ValueError(f"sweep key 'n_timesteps' must be a number, got {n_timesteps!r}") \
                from None
        if n_timesteps < 1:
            raise ValueError(f"sweep key 'n_timesteps' must be >= 1, got {n_timesteps}")

    train = {**_TRAIN_KEYS, **_mapping(data.get("train"), "train", set(_TRAIN_KEYS))}
    for key, value in train.items():
        try:
            train[key] = int(float(value))
        except (TypeError, ValueError):
            raise ValueError(f"sweep key 'train.{key}' must be a number, got {value!r}") from None
        if train[key] < (1 if key in ("threads", "n_eval_episodes") else 0):
            raise ValueError(f"sweep key 'train.{key}' = {train[key]} is out of range")

    bench = _mapping(data.get("benchmark"), "benchmark", _BENCH_KEYS)
    suite = _suite_dict(bench.get("suite"), base)
    baselines = bench.get("baselines", ["averaged", "feedback"])
    if not isinstance(baselines, list) or not all(isinstance(b, str) for b in baselines):
        raise ValueError(f"sweep key 'benchmark.baselines' must be a list of names, got "
                         f"{baselines!r}")
    known = {"averaged", "exact_map", "feedback", "feedback_averaged", "random", "constant"}
    bad = [b for b in baselines if b not in known]
    if bad:
        raise ValueError(f"sweep key 'benchmark.baselines': unknown policy name(s) {bad}; "
                         f"known: {sorted(known)}")

    res = _mapping(data.get("resources"), "resources", _RESOURCE_KEYS)
    cpus = float(res.get("cpus_per_trial", 1))
    if not cpus > 0:
        raise ValueError(f"sweep key 'resources.cpus_per_trial' must be > 0, got {cpus!r}")
    max_conc = res.get("max_concurrent")
    if max_conc is not None and (isinstance(max_conc, bool) or not isinstance(max_conc, int)
                                 or max_conc < 1):
        raise ValueError(f"sweep key 'resources.max_concurrent' must be null or an integer >= 1, "
                         f"got {max_conc!r}")
    fail = _mapping(data.get("failure"), "failure", _FAILURE_KEYS)
    max_failures = fail.get("max_failures", 2)
    if isinstance(max_failures, bool) or not isinstance(max_failures, int) or max_failures < -1:
        raise ValueError(f"sweep key 'failure.max_failures' must be an integer >= -1 (-1: retry "
                         f"forever), got {max_failures!r}")

    spec = SweepSpec(name=str(data.get("name", name)), entry=entry, base_dir=str(hp_dir),
                     hyperparams_source=hp_source, env_id=env_id, seeds=list(seeds), grid=grid,
                     env_configs={}, suite=suite, baselines=list(baselines),
                     n_timesteps=n_timesteps, train=train, cpus_per_trial=cpus,
                     max_concurrent=max_conc, max_failures=max_failures,
                     faults=_faults(data.get("faults")), source=source)
    if not spec.name or "/" in spec.name or spec.name.startswith("."):
        raise ValueError(f"sweep key 'name' must be a plain folder name, got {spec.name!r}")

    # the hyperparameter file's own env config, then each named setting on top of it
    from agents.ppo import parse_hyperparams

    base_hp = parse_hyperparams(dict(entry), base_dir=hp_dir, source=hp_source)
    settings = data.get("env_settings") or {"default": {}}
    settings = _mapping(settings, "env_settings")
    nominal = VibroParams.prototype()
    for sname, over in settings.items():
        over = _mapping(over, f"env_settings.{sname}")
        cfg = base_hp.env_config
        if over.get("config_file"):
            cfg = load_config(base / over.pop("config_file"))
        try:
            cfg = make_config(_deep_merge(cfg, over))
        except ValueError as err:
            raise ValueError(f"sweep key 'env_settings.{sname}': {err}") from None
        if plant_params(cfg) != nominal:
            raise ValueError(f"sweep key 'env_settings.{sname}' changes the nominal plant: the "
                             "benchmark and the PPO velocity normalisation are defined on the "
                             "prototype; vary the plant with domain_randomization instead")
        spec.env_configs[str(sname)] = cfg
    for combo in spec.hyperparam_combos():  # every trial's hyperparameters parse
        for sname in spec.env_configs:
            try:
                spec.hyperparams_for(combo, sname)
            except ValueError as err:
                raise ValueError(f"sweep {spec.name!r}, hyperparameters {combo}: {err}") from None
    json.dumps(spec.to_dict())  # plain data only
    return spec


def _faults(value: Any) -> list[dict[str, Any]]:
    if value is None:
        return []
    ok = isinstance(value, list) and all(
        isinstance(f, dict) and f.get("kind") in ("crash", "hang") and "marker_dir" in f
        and isinstance(f.get("seed"), int) for f in value)
    if not ok:
        raise ValueError("sweep key 'faults' (a test hook) must be a list of {kind: crash|hang, "
                         f"seed, phase, times, marker_dir}}, got {value!r}")
    return [dict(f) for f in value]


def load_sweep(path: str | os.PathLike[str]) -> SweepSpec:
    """Read and validate a sweep YAML file (see the module docstring)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"cannot read sweep file {str(path)!r}: {err}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"sweep file {str(path)!r} is not valid YAML: {err}") from None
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


def _trial_dirname(trial: Any) -> str:
    cfg = trial.config
    return f"{trial.trial_id}_seed{cfg.get('seed')}_{cfg.get('env_setting')}"


# ============================================================================ the trial
def _metrics_flat(results: dict[str, Any]) -> dict[str, float]:
    return {f"{group}/{metric}": float(value) for group, block in results.items()
            for metric, value in block.items()}


def _inject_faults(spec: dict[str, Any], config: dict[str, Any], phase: str) -> None:
    """Test hook.  ``faults`` is a list of ``{kind, seed, phase, times, marker_dir}``:

    * ``kind: crash`` raises :class:`TrialFailure`;
    * ``kind: hang`` sleeps ``wait_s`` seconds (default 300), e.g. while a test interrupts
      the driver, then raises.

    Each fault fires at most ``times`` times (counted with marker files in ``marker_dir``, an
    absolute path on a filesystem the trials share) in the trials of seed ``seed``, when the
    trial reaches ``phase``: ``start`` (before training) or ``trained`` (before the benchmark).
    """
    for i, fault in enumerate(spec.get("faults") or []):
        if fault.get("seed") != config.get("seed") or fault.get("phase", "start") != phase:
            continue
        marker_dir = Path(fault["marker_dir"])
        marker_dir.mkdir(parents=True, exist_ok=True)
        tag = f"fault{i}_{fault['kind']}_seed{config['seed']}_{phase}"
        fired = len(list(marker_dir.glob(tag + "_*")))
        if fired >= int(fault.get("times", 1)):
            continue
        (marker_dir / f"{tag}_{fired}").write_text(str(time.time()))
        if fault["kind"] == "crash":
            raise TrialFailure(f"injected crash #{fired + 1} (seed {config['seed']}, {phase})")
        if fault["kind"] == "hang":
            time.sleep(float(fault.get("wait_s", 300)))
            raise TrialFailure("injected hang: nobody stopped the trial")
        raise ValueError(f"unknown fault kind {fault['kind']!r}")


def _sb3_checkpoints(folder: Path) -> list[Path]:
    """``ckpt_<steps>_steps.zip`` files of :func:`agents.ppo.train`, oldest first."""
    def steps(p: Path) -> int:
        try:
            return int(p.name.split("_")[1])
        except (IndexError, ValueError):
            return -1

    return sorted(folder.glob("ckpt_*_steps.zip"), key=steps)


def _report_callback(out_dir: Path, every: int, report: Any) -> Any:
    """SB3 callback: after each SB3 checkpoint, report it to Tune as a checkpoint."""
    from stable_baselines3.common.callbacks import BaseCallback

    class TuneCheckpointReport(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_step(self) -> bool:
            if every > 0 and self.num_timesteps - self.last >= every:
                ckpts = _sb3_checkpoints(out_dir / "checkpoints")
                if ckpts:
                    self.last = self.num_timesteps
                    report({"phase": "training", "timesteps": int(self.num_timesteps)},
                           ckpts[-1])
            return True

    return TuneCheckpointReport()


def run_trial(config: dict[str, Any], spec: dict[str, Any],
              baselines: dict[str, float] | None = None) -> None:
    """The Tune function trainable: train PPO for ``config``, then benchmark it.

    ``config`` holds ``seed``, ``env_setting`` and ``hyperparams`` (one grid point);
    ``spec`` is :meth:`SweepSpec.to_dict` and ``baselines`` maps baseline names to their
    overall mean_abs_error (both bound with ``tune.with_parameters``).
    """
    import tempfile

    import numba
    from ray import tune

    from agents.benchmark import run_benchmark
    from agents.ppo import PPOPolicy, train
    from vibrobot_env.envs import VibroBotEngine

    sp = SweepSpec.from_dict(spec)
    seed = int(config["seed"])
    hyper = dict(config.get("hyperparams") or {})
    env_setting = str(config["env_setting"])
    threads = int(sp.train["threads"])
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    ctx = tune.get_context()
    work = Path(ctx.get_trial_dir())
    work.mkdir(parents=True, exist_ok=True)
    _inject_faults(spec, config, "start")

    def report(metrics: dict[str, Any], model_zip: Path | None = None) -> None:
        if model_zip is None:
            tune.report(metrics)
            return
        with tempfile.TemporaryDirectory() as tmp:
            for f in (model_zip, model_zip.with_name(model_zip.stem + "_vecnormalize.pkl")):
                if f.exists():
                    shutil.copy2(f, Path(tmp) / f.name)
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))

    # restore from the latest Tune checkpoint (a retried or resumed trial)
    restored = work / "restored"
    final: Path | None = None
    resume: Path | None = None
    restored_from = None
    ckpt = tune.get_checkpoint()
    if ckpt is not None:
        shutil.rmtree(restored, ignore_errors=True)
        ckpt.to_directory(str(restored))
        if (restored / "final_model.zip").exists():
            final = restored / "final_model.zip"
            restored_from = final.name
        else:
            zips = _sb3_checkpoints(restored)
            resume = zips[-1] if zips else None
            restored_from = None if resume is None else resume.name

    t0 = time.perf_counter()
    info: dict[str, Any] = {}
    if final is None:
        hp = sp.hyperparams_for(hyper, env_setting)
        ppo_dir = work / "ppo"
        every = int(sp.train["checkpoint_freq"])
        result = train(hp, ppo_dir, seed=seed, resume=resume, eval_freq=sp.train["eval_freq"],
                       n_eval_episodes=sp.train["n_eval_episodes"], checkpoint_freq=every,
                       progress_bar=False, tensorboard=False, threads=threads,
                       extra_callbacks=[_report_callback(ppo_dir, every, report)],
                       references=False, command=f"vibrobot sweep ({sp.name}, trial "
                       f"{ctx.get_trial_id()})")
        if result.interrupted:
            raise TrialFailure(f"training was interrupted at {result.num_timesteps} timesteps")
        info = {"num_timesteps": result.num_timesteps,
                "train_time_s": round(time.perf_counter() - t0, 2)}
        final = Path(result.model_path)
        report({"phase": "trained", **info}, final)
    _inject_faults(spec, config, "trained")

    core = VibroBotEngine(1, None)
    policy = PPOPolicy.load(final, v_top=core.scales.velocity)
    t1 = time.perf_counter()
    data, _ = run_benchmark({"ppo": policy}, sp.make_suite(),
                            command=f"vibrobot sweep ({sp.name})")
    (work / "benchmark.json").write_text(json.dumps(data, indent=1))
    metrics = _metrics_flat(data["results"]["ppo"])
    metrics.update({"phase": "benchmarked", DONE_KEY: True, "restored_from": restored_from,
                    "num_timesteps": int(policy.meta.get("num_timesteps", 0)),
                    "benchmark_time_s": round(time.perf_counter() - t1, 2), **info})
    for name, value in (baselines or {}).items():
        if value:
            metrics[f"ratio_to_{name}"] = metrics["overall/mean_abs_error"] / value
    tune.report(metrics)


# ============================================================================ driver
def _init_ray(address: str | None, num_cpus: int | None) -> None:
    from agents.distributed_map import init_ray

    # tiny trials checkpoint often; Tune's warning about frequent state snapshots is noise here
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    init_ray(address, num_cpus)


def compute_baselines(spec: SweepSpec) -> dict[str, Any]:
    """Benchmark results of the baseline policies on the sweep's suite (deterministic)."""
    from agents.benchmark import run_benchmark, standard_policies

    policies = standard_policies(None, include=list(spec.baselines))
    data, _ = run_benchmark(policies, spec.make_suite(), command=f"vibrobot sweep ({spec.name})")
    return {"results": data["results"], "suite": data["suite"], "wall_time_s": data["wall_time_s"]}


def _load_or_compute_baselines(spec: SweepSpec, exp: Path) -> dict[str, Any]:
    path = exp / BASELINES_FILE
    if path.exists():
        data = json.loads(path.read_text())
        if set(data.get("results", {})) >= set(spec.baselines):
            return data
    data = compute_baselines(spec)
    path.write_text(json.dumps(data, indent=1))
    return data


def _trainable(spec: SweepSpec, baselines: dict[str, Any]) -> Any:
    from ray import tune

    overall = {name: res["overall"]["mean_abs_error"]
               for name, res in baselines["results"].items()}
    fn = tune.with_parameters(run_trial, spec=spec.to_dict(), baselines=overall)
    return tune.with_resources(fn, {"cpu": spec.cpus_per_trial})


def _run_config(spec: SweepSpec, exp: Path, verbose: int) -> Any:
    from ray import tune

    return tune.RunConfig(
        name=exp.name, storage_path=str(exp.parent),
        failure_config=tune.FailureConfig(max_failures=spec.max_failures),
        checkpoint_config=tune.CheckpointConfig(num_to_keep=2), verbose=verbose)


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str] = "out/sweep",
              address: str | None = None, num_cpus: int | None = 2, verbose: int = 1,
              command: str = "") -> dict[str, Any]:
    """Run a sweep into the experiment folder ``<out_dir>/<spec.name>``; returns the summary
    (also written there, see the module docstring).  Raises ``ValueError`` if that folder
    already holds an experiment (resume it with :func:`resume_sweep`)."""
    from ray import tune

    exp = Path(out_dir).resolve() / spec.name
    if (exp / SPEC_FILE).exists() or (exp.exists() and tune.Tuner.can_restore(str(exp))):
        raise ValueError(f"{str(exp)!r} already holds a sweep; resume it with "
                         f"'vibrobot sweep --resume {exp}' or choose another --out/--name")
    exp.mkdir(parents=True, exist_ok=True)
    (exp / SPEC_FILE).write_text(json.dumps(spec.to_dict(), indent=1))
    _init_ray(address, num_cpus)
    baselines = _load_or_compute_baselines(spec, exp)
    tuner = tune.Tuner(
        _trainable(spec, baselines),
        param_space=spec.param_space(),
        tune_config=tune.TuneConfig(max_concurrent_trials=spec.max_concurrent,
                                    trial_dirname_creator=_trial_dirname),
        run_config=_run_config(spec, exp, verbose),
    )
    grid = tuner.fit()
    return _finish(spec, exp, grid, baselines, command)


def resume_sweep(experiment: str | os.PathLike[str], address: str | None = None,
                 num_cpus: int | None = 2, retry_failed: bool = False, command: str = "",
                 ) -> dict[str, Any]:
    """Continue an interrupted sweep from its experiment folder (``Tuner.restore``).

    Finished trials are kept; unfinished ones restart from their latest checkpoint;
    ``retry_failed`` also reruns the trials that had errored.  A sweep that had completed
    is only summarised again.
    """
    from ray import tune

    exp = Path(experiment).resolve()
    spec_path = exp / SPEC_FILE
    if not spec_path.exists():
        raise ValueError(f"{str(exp)!r} is not a sweep experiment folder (no {SPEC_FILE})")
    spec = SweepSpec.from_dict(json.loads(spec_path.read_text()))
    _init_ray(address, num_cpus)
    baselines = _load_or_compute_baselines(spec, exp)
    trainable = _trainable(spec, baselines)
    if not tune.Tuner.can_restore(str(exp)):
        raise ValueError(f"{str(exp)!r} has no Ray Tune experiment state to restore (the sweep "
                         "was stopped before Tune started); delete the folder and start again")
    tuner = tune.Tuner.restore(str(exp), trainable=trainable, resume_unfinished=True,
                               resume_errored=retry_failed, restart_errored=False)
    grid = tuner.fit()
    return _finish(spec, exp, grid, baselines, command)


def _finish(spec: SweepSpec, exp: Path, grid: Any, baselines: dict[str, Any], command: str,
            ) -> dict[str, Any]:
    failures = {}
    analysis = getattr(grid, "_experiment_analysis", None)
    for trial in getattr(analysis, "trials", []) or []:
        failures[trial.trial_id] = int(getattr(trial, "num_failures", 0) or 0)
    trials = []
    for res in grid:
        cfg = res.config or {}
        metrics = dict(res.metrics or {})
        trial_id = metrics.get("trial_id") or Path(res.path).name.split("_")[0]
        done = bool(metrics.get(DONE_KEY))
        status = "ok" if done and res.error is None else ("error" if res.error is not None
                                                         else "unfinished")
        trials.append({
            "trial_id": trial_id, "seed": cfg.get("seed"),
            "hyperparams": dict(cfg.get("hyperparams") or {}),
            "env_setting": cfg.get("env_setting"),
            "status": status,
            "error": None if res.error is None else f"{type(res.error).__name__}: {res.error}",
            "failures": failures.get(trial_id, 0), "path": str(res.path),
            "num_timesteps": metrics.get("num_timesteps"),
            "train_time_s": metrics.get("train_time_s"),
            "metrics": {k: v for k, v in metrics.items() if "/" in k} if done else {},
        })
    summary = summarize(spec, trials, baselines, exp, command)
    write_outputs(summary, exp)
    return summary


# ============================================================================ summary
def _stats(values: list[float]) -> dict[str, Any]:
    import numpy as np

    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0, "values": []}
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else None,
            "min": float(v.min()), "max": float(v.max()), "n": int(v.size),
            "values": [float(x) for x in v]}


def summarize(spec: SweepSpec, trials: list[dict[str, Any]], baselines: dict[str, Any],
              experiment_path: str | os.PathLike[str] = "", command: str = "") -> dict[str, Any]:
    """Group trials by configuration (hyperparameters x env setting) and compute the seed
    statistics; returns the ``sweep_results.json`` content (see the module docstring)."""
    from agents.benchmark import METRICS

    groups = [g["name"] for g in spec.suite["groups"]] + ["overall"]
    base_res = baselines.get("results", {})
    n_set = len(spec.env_configs)
    configs = []
    for combo in spec.hyperparam_combos():
        for sname in spec.env_configs:
            label = config_label(combo, sname, n_set)
            mine = sorted((t for t in trials if t["hyperparams"] == combo
                           and t["env_setting"] == sname), key=lambda t: t["seed"])
            for t in mine:
                t["label"] = label
            ok = [t for t in mine if t["status"] == "ok"]
            block = {g: {m: _stats([t["metrics"][f"{g}/{m}"] for t in ok
                                    if f"{g}/{m}" in t["metrics"]]) for m in METRICS}
                     for g in groups}
            ratio_to = {}
            for name, res in base_res.items():
                ref = res["overall"]["mean_abs_error"]
                if ref > 0:
                    ratio_to[name] = _stats([t["metrics"]["overall/mean_abs_error"] / ref
                                             for t in ok])
            configs.append({"label": label, "hyperparams": combo, "env_setting": sname,
                            "seeds": [t["seed"] for t in ok],
                            "n_ok": len(ok),
                            "failed_seeds": [t["seed"] for t in mine if t["status"] == "error"],
                            "unfinished_seeds": [t["seed"] for t in mine
                                                 if t["status"] == "unfinished"],
                            "metrics": block, "ratio_to": ratio_to})
    counts = {s: sum(t["status"] == s for t in trials) for s in ("ok", "error", "unfinished")}
    return {
        "schema": "vibrobot-sweep", "schema_version": SCHEMA_VERSION, "name": spec.name,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "command": command,
        "experiment_path": str(experiment_path),
        "complete": counts["unfinished"] == 0 and len(trials) == spec.n_trials,
        "metrics": list(METRICS), "groups": groups,
        "baselines": {name: {g: {m: res[g][m] for m in METRICS} for g in groups}
                      for name, res in base_res.items()},
        "configs": configs,
        "trials": [{k: v for k, v in t.items() if k != "metrics"}
                   | {"overall": {m: t["metrics"].get(f"overall/{m}") for m in METRICS}
                      if t["metrics"] else None}
                   for t in sorted(trials, key=lambda t: (t.get("label", ""), t["seed"]))],
        "n_trials": spec.n_trials, "n_ok": counts["ok"], "n_error": counts["error"],
        "n_unfinished": spec.n_trials - counts["ok"] - counts["error"],
    }


def _pm(stats: dict[str, Any], fmt: str = ".4f") -> str:
    if stats["mean"] is None:
        return "—"
    text = format(stats["mean"], fmt)
    return text if stats["std"] is None else f"{text} ± {format(stats['std'], fmt)}"


def sweep_table(summary: dict[str, Any]) -> Any:
    """A rich Table: one row per configuration (mean ± std over seeds) and per baseline."""
    from rich.table import Table

    table = Table(title=f"vibrobot sweep '{summary['name']}': benchmark 'overall', mean ± std "
                  f"over seeds (errors / v_top)")
    names = list(summary["baselines"])
    cols = [("configuration", "left"), ("seeds ok", "right"), ("mean |e|", "right")]
    cols += [(f"x {n}", "right") for n in names]
    cols += [("steady |e|", "right"), ("settle t", "right"), ("settled", "right"),
             ("changes", "right")]
    for col, just in cols:
        table.add_column(col, justify=just)
    for c in summary["configs"]:
        o = c["metrics"]["overall"]
        n_all = c["n_ok"] + len(c["failed_seeds"]) + len(c.get("unfinished_seeds", []))
        settled = o["settled_fraction"]
        table.add_row(
            c["label"], f"{c['n_ok']}/{n_all}", _pm(o["mean_abs_error"]),
            *[_pm(c["ratio_to"][n], ".2f") if n in c["ratio_to"] else "—" for n in names],
            _pm(o["steady_state_error"]), _pm(o["settling_time"], ".0f"),
            "—" if settled["mean"] is None else f"{100 * settled['mean']:.0f}%",
            _pm(o["control_changes"], ".1f"))
    for i, (name, res) in enumerate(summary["baselines"].items()):
        o = res["overall"]
        ref = {n: summary["baselines"][n]["overall"]["mean_abs_error"] for n in names}
        table.add_row(
            f"baseline: {name}", "—", f"{o['mean_abs_error']:.4f}",
            *[f"{o['mean_abs_error'] / ref[n]:.2f}" if ref[n] > 0 else "—" for n in names],
            f"{o['steady_state_error']:.4f}", f"{o['settling_time']:.0f}",
            f"{100 * o['settled_fraction']:.0f}%", f"{o['control_changes']:.1f}",
            style="dim", end_section=False if i else None)
    return table


def plot_sweep(summary: dict[str, Any], path: str | os.PathLike[str]) -> Path | None:
    """Overall mean tracking error per configuration: each seed, mean ± std, baselines as
    horizontal lines.  None without matplotlib."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    configs = summary["configs"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.2 * len(configs) + 3), 4.5))
    for i, c in enumerate(configs):
        st = c["metrics"]["overall"]["mean_abs_error"]
        if st["n"]:
            jitter = [i + 0.08 * (k - (st["n"] - 1) / 2) for k in range(st["n"])]
            ax.plot(jitter, st["values"], "o", color="tab:blue", ms=4, alpha=0.6,
                    label="PPO, one seed" if i == 0 else None)
            ax.errorbar([i + 0.3], [st["mean"]], yerr=[[st["std"] or 0.0], [st["std"] or 0.0]],
                        fmt="s", color="tab:blue", capsize=4,
                        label="PPO, mean ± std over seeds" if i == 0 else None)
    for (name, res), style in zip(summary["baselines"].items(), ("--", ":", "-.", "-"),
                                  strict=False):
        level = res["overall"]["mean_abs_error"]
        ax.axhline(level, ls=style, color="gray", lw=1, label=f"{name}: {level:.3f}")
    ax.set_xticks(range(len(configs)), [c["label"] for c in configs], rotation=20, ha="right",
                  fontsize=8)
    ax.set_xlim(-0.6, len(configs) - 0.4)
    ax.set_ylabel("benchmark overall mean |v - v_target| / v_top")
    ax.set_yscale("log")
    ax.set_title(f"vibrobot sweep '{summary['name']}' ({summary['n_ok']}/{summary['n_trials']} "
                 "trials ok)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def write_outputs(summary: dict[str, Any], exp: str | os.PathLike[str]) -> list[Path]:
    """Write ``sweep_results.json``, ``sweep_table.txt`` and ``sweep.png`` into ``exp``."""
    from rich.console import Console

    exp = Path(exp)
    out = [exp / RESULTS_FILE]
    out[0].write_text(json.dumps(_clean(summary), indent=1, allow_nan=False))
    console = Console(width=160, record=True, file=io.StringIO())
    console.print(sweep_table(summary))
    (exp / TABLE_FILE).write_text(console.export_text())
    out.append(exp / TABLE_FILE)
    png = plot_sweep(summary, exp / PLOT_FILE)
    if png is not None:
        out.append(png)
    return out


def _clean(value: Any) -> Any:
    """JSON-safe copy: non-finite floats -> None, numpy scalars -> Python, tuples -> lists."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, str | bytes):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return repr(value)
