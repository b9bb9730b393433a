"""Teacher-student distillation by DAgger: a deployable student trained against a privileged
teacher (issue 22, learner (c)).

DAgger (Ross, Gordon and Bagnell 2011, "A reduction of imitation learning and structured
prediction to no-regret online learning"), as Chen et al. 2019 ("Learning by cheating") use it
with a privileged teacher:

1. Iteration 0 rolls the teacher out on ``episodes`` training episodes and labels every visited
   state with the teacher's action.
2. Iteration ``i >= 1`` rolls out the mixture ``beta_i * teacher + (1 - beta_i) * student``
   (per step and episode: the teacher's action with probability ``beta_i``, else the current
   student's), labels every visited state with the teacher's action, adds the labels to the
   data set and refits the student on all of it.  ``beta_i = beta_decay ** i``.

The **teacher** is a policy bound to the engine it labels (``teacher(engine)``); by default
the exact-plant MPC oracle (:class:`agents.controllers.mpc_oracle.MPCOracle`), which reads the
true plant state and parameters of every copy and labels all episodes of an iteration in one
engine (every candidate of every copy in one compiled call per interval).  It is *not*
deployable; the student is: it sees the env's observation only (the hyperparameter file's
observation option, e.g. the error integral).  The teacher may also be a trained policy
(:func:`policy_teacher`: a model zip, a folder of them, i.e. an ensemble, or a packaged name
such as ``dagger_ensemble``) that reads the student's own observation, history included:
distilling an ensemble of students into one network, whose labels cost a forward pass
instead of the oracle's search.

The **student** is the actor of an SB3 model built from the hyperparameter file
(:class:`agents.rl.hyperparams.Hyperparams`: its network and observation), fitted by least
squares to the teacher's actions: its deterministic action (the Gaussian's mean, clipped to
the action box as SB3 does) is what is fitted.  Observations are normalised with statistics
of iteration 0's data, stored as VecNormalize statistics, so that the saved model is an
ordinary vibrobot model: :class:`agents.rl.policy.SB3Policy` loads it by its exported actor,
the benchmark runs it, and PPO can fine-tune it.

Validation (each iteration): the student's mean ``|v - r| / v_top`` on the training's
held-out evaluation episodes (seeds :data:`agents.evaluation.scenarios.EVAL_SEED` ``+ i``,
the evaluation callback's), run through the exported actor exactly as the benchmark runs the
saved model.  The student of the iteration with the lowest validation error among those with
no envelope event is ``best_model.zip``.

The run folder (:func:`distil`) keeps every iteration's labels (``labels_<i>.npz``) and
student (``student_<i>.zip``) and a log (``dagger_log.csv``); an interrupted run resumes
from its last complete iteration with the same settings, and no file of an earlier run is
replaced unless ``overwrite``.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.controllers.mpc_oracle import MPCOracle
from agents.evaluation.scenarios import EVAL_SEED
from agents.rl.algorithms import algorithm_class
from agents.rl.ensemble import load_trained_policy
from agents.rl.exported_actor import ExportedActor
from agents.rl.hyperparams import Hyperparams, load_hyperparams
from agents.rl.model_files import (
    build_metadata,
    load_model,
    normalization_from_metadata,
    read_metadata,
    save_model,
)
from agents.rl.run_folder import folder_content, locked_run_folder
from vibrobot_env.config import make_config
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.data_contract import O_TERMINAL_EVENT, TERMINAL_NONE
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import (
    CONFIGS_PACKAGE,
    deep_merge,
    find_file,
    json_safe,
    read_yaml,
    recorded_config_path,
)

__all__ = [
    "DAGGER_LOG_COLUMNS",
    "TEACHERS",
    "DaggerFile",
    "DaggerResult",
    "DaggerSettings",
    "LabelledData",
    "collect_labels",
    "distil",
    "fit_student",
    "load_dagger_file",
    "policy_teacher",
    "step_live",
    "teacher_of",
    "training_engine",
    "validation_error",
]

#: Seeds of the training episodes: run seed ``s``, iteration ``i``, episode ``j`` is reset with
#: ``DAGGER_SEED + 100_000 s + 1_000 i + j``: disjoint from the evaluation callback's
#: (:data:`~agents.evaluation.scenarios.EVAL_SEED`), the feedback tuning's and the suite's
#: seeds for ``s < MAX_SEED``, ``i < 100`` and ``j < 1000``.
DAGGER_SEED = 3_000_000
MAX_SEED = 60
MAX_ITERATIONS = 99
MAX_EPISODES = 1000
#: Columns of ``dagger_log.csv``.
DAGGER_LOG_COLUMNS = (
    "iteration",
    "beta",
    "labels",
    "rollout_error",
    "fit_loss",
    "validation_error",
    "validation_terminated",
    "wall_time_s",
)


@dataclass(frozen=True)
class DaggerSettings:
    """The DAgger schedule (see the module docstring).

    iterations: DAgger iterations after iteration 0 (the teacher's own rollouts).
    episodes: training episodes per iteration (all in one engine).
    beta_decay: ``beta_i = beta_decay ** i``, the teacher's share of the actions in iteration i.
    epochs: passes over the aggregated data per refit.
    batch_size, learning_rate: of the Adam least-squares fit.
    """

    iterations: int = 5
    episodes: int = 64
    beta_decay: float = 0.5
    epochs: int = 30
    batch_size: int = 256
    learning_rate: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("iterations", "episodes", "epochs", "batch_size"):
            value = getattr(self, name)
            if (
                not isinstance(value, int)
                or isinstance(value, bool)
                or value < (0 if name == "iterations" else 1)
            ):
                raise UserInputError(f"DAgger setting {name} must be a positive integer, got {value!r}")
        if self.iterations > MAX_ITERATIONS or self.episodes > MAX_EPISODES:
            raise UserInputError(
                f"DAgger settings: at most {MAX_ITERATIONS} iterations and {MAX_EPISODES} episodes "
                f"(the seed ranges), got {self.iterations} and {self.episodes}"
            )
        for name, lo, hi in (("beta_decay", 0.0, 1.0), ("learning_rate", 0.0, 1.0)):
            value = getattr(self, name)
            if not isinstance(value, float | int) or isinstance(value, bool) or not lo <= value <= hi:
                raise UserInputError(f"DAgger setting {name} must be a number in [{lo}, {hi}], got {value!r}")

    def beta(self, iteration: int) -> float:
        """The teacher's share of the actions in ``iteration`` (1 for iteration 0)."""
        return float(self.beta_decay**iteration) if iteration > 0 else 1.0


@dataclass
class LabelledData:
    """Observations (raw, the env's float32) and the teacher's actions for them."""

    obs: NDArray[np.float32]
    actions: NDArray[np.float64]

    def __len__(self) -> int:
        return self.obs.shape[0]

    def save(self, path: Path) -> None:
        np.savez(path, obs=self.obs, actions=self.actions)

    @classmethod
    def load(cls, path: Path) -> LabelledData:
        with np.load(path, allow_pickle=False) as data:
            return cls(data["obs"].astype(np.float32), data["actions"].astype(np.float64))

    @classmethod
    def concatenate(cls, parts: list[LabelledData]) -> LabelledData:
        return cls(np.concatenate([p.obs for p in parts]), np.concatenate([p.actions for p in parts]))


def step_live(
    engine: VibroBotEngine, actions: NDArray[np.float64], ended: NDArray[np.bool_]
) -> tuple[NDArray[np.float32], NDArray[np.float64]]:
    """Step the copies of ``engine`` whose episode has not ``ended`` (all of them in one call
    while none has); returns the observations and every copy's tracking error ``|v - r|`` of
    the interval (meaningful for the stepped copies only), and marks in ``ended`` the copies
    whose episode ended at the envelope."""
    obs, _, _, _ = engine.step_all(actions, active=~ended if ended.any() else None)
    info = engine.infos()
    ended |= engine.outputs[:, O_TERMINAL_EVENT] != TERMINAL_NONE
    return obs, np.abs(info["mean_velocity"] - info["target"])


def collect_labels(
    engine: VibroBotEngine,
    teacher: Any,
    student: Callable[[NDArray[np.float32]], NDArray[np.float64]] | None,
    beta: float,
    rng: np.random.Generator,
) -> tuple[LabelledData, float]:
    """Run the engine's episodes (already reset) to their end with the mixture of ``teacher``
    (a policy with ``predict``, bound to ``engine``) and ``student`` (observations -> actions;
    None: the teacher alone), labelling every visited observation with the teacher's action.
    Returns the labels and the rollout's mean ``|v - r| / v_top``.  Episodes that end at the
    envelope stop there (their later steps are neither run nor labelled)."""
    n, t_steps = engine.n, int(engine.max_steps)
    obs = engine.obs.copy()
    state, starts = None, np.ones(n, dtype=np.bool_)
    ended = np.zeros(n, dtype=np.bool_)
    seen_obs, seen_actions = [], []
    error_sum, error_count = 0.0, 0
    v_top = float(engine.scales.velocity)
    # the oracle sees the current observation (an observation history's lags follow it); a
    # trained teacher that reads the whole observation (history included) gets all of it
    full, current = engine.obs_layout.size, engine.obs_layout.current_size
    accepted = tuple(getattr(teacher, "obs_sizes", (current,)))
    width = full if full in accepted and current not in accepted else current
    for _ in range(t_steps):
        labels, state = teacher.predict(obs[:, :width], state=state, episode_start=starts)
        starts[:] = False
        labels = np.asarray(labels, dtype=np.float64).reshape(n, 2)
        live = ~ended
        seen_obs.append(obs[live].copy())
        seen_actions.append(labels[live].copy())
        actions = labels.copy()
        if student is not None and beta < 1.0:
            own = rng.random(n) >= beta
            if own.any():
                actions[own] = np.asarray(student(obs[own]), dtype=np.float64).reshape(-1, 2)
        obs, error = step_live(engine, actions, ended)
        error = error / v_top
        error_sum += float(error[live].sum())
        error_count += int(live.sum())
        if ended.all():
            break
    data = LabelledData(np.concatenate(seen_obs).astype(np.float32), np.concatenate(seen_actions))
    return data, error_sum / max(error_count, 1)


class Student:
    """The student: an SB3 model's actor behind fixed observation statistics (torch)."""

    def __init__(
        self, model: Any, obs_mean: NDArray[np.float64], obs_var: NDArray[np.float64], clip_obs: float
    ):
        self.model = model
        self.obs_mean = obs_mean
        self.obs_var = obs_var
        self.clip_obs = clip_obs
        self.epsilon = 1e-8
        self.actor: ExportedActor | None = None

    def normalize(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        x = (np.asarray(obs, dtype=np.float64) - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(x, -self.clip_obs, self.clip_obs).astype(np.float32)

    def exported(self) -> ExportedActor:
        """The exported actor of the current weights (made again after a fit)."""
        if self.actor is None:
            self.actor = ExportedActor.from_sb3(self.model)
        return self.actor

    def act(self, obs: NDArray[Any]) -> NDArray[np.float64]:
        """Deterministic actions through the exported actor, rounded to float32: what the saved
        model's ``SB3Policy.predict`` returns."""
        return np.asarray(self.exported().act(self.normalize(obs)), dtype=np.float32).astype(np.float64)


def fit_student(
    student: Student, data: LabelledData, settings: DaggerSettings, rng: np.random.Generator, threads: int = 1
) -> float:
    """Least-squares fit of the student's deterministic action (the actor's mean) to the
    teacher's actions, ``settings.epochs`` passes of Adam over ``data`` in random
    mini-batches; returns the last epoch's mean squared error.  Only the actor's layers are
    trained (the critic is left for a later fine-tuning by RL).  torch runs ``threads``
    threads during the fit and is set back to its earlier count after it (a 64-64 network
    on batches of 256 gains nothing from more, and on a loaded machine two threads took 35x
    the wall time of one)."""
    # deferred: torch (train extra) is optional
    import torch

    earlier = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        return _fit(torch, student, data, settings, rng)
    finally:
        torch.set_num_threads(earlier)


def _fit(
    torch: Any, student: Student, data: LabelledData, settings: DaggerSettings, rng: np.random.Generator
) -> float:

    policy = student.model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    if policy.features_extractor is not None:
        params += list(policy.features_extractor.parameters())
    optimiser = torch.optim.Adam(params, lr=settings.learning_rate)
    x = torch.as_tensor(student.normalize(data.obs))
    y = torch.as_tensor(np.clip(data.actions, -1.0, 1.0), dtype=torch.float32)
    n = len(data)
    loss_value = float("nan")
    policy.train()
    for _ in range(settings.epochs):
        order = torch.as_tensor(rng.permutation(n))
        total = 0.0
        for start in range(0, n, settings.batch_size):
            idx = order[start : start + settings.batch_size]
            features = policy.extract_features(x[idx], policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
            loss = torch.mean((mean - y[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        loss_value = total / n
    policy.eval()
    student.actor = None  # the weights changed
    return loss_value


def validation_error(
    act: Callable[[NDArray[np.float32]], NDArray[np.float64]], config: dict[str, Any], n_episodes: int
) -> tuple[float, int]:
    """Mean ``|v - r| / v_top`` of ``act`` on the held-out evaluation episodes (seeds
    ``EVAL_SEED + i``, the evaluation callback's) and how many ended at the envelope; an
    ended episode's error is over the steps it ran (as the callback counts)."""
    engine = VibroBotEngine(n_episodes, config)
    for i in range(n_episodes):
        engine.reset_one(i, seed=EVAL_SEED + i)
    v_top = float(engine.scales.velocity)
    sums, counts = np.zeros(n_episodes), np.zeros(n_episodes)
    ended = np.zeros(n_episodes, dtype=np.bool_)
    obs = engine.obs.copy()
    for _ in range(int(engine.max_steps)):
        live = ~ended
        obs, error = step_live(engine, np.asarray(act(obs), dtype=np.float64), ended)
        sums[live] += error[live]
        counts[live] += 1
        if ended.all():
            break
    return float(np.mean(sums / counts / v_top)), int(ended.sum())


@dataclass
class DaggerResult:
    """What :func:`distil` made: the folder, the best iteration and the log rows."""

    out: Path
    best_iteration: int
    log: list[dict[str, Any]]


def oracle_teacher(engine: VibroBotEngine) -> MPCOracle:
    """The default teacher: the exact-plant MPC oracle bound to ``engine``."""
    return MPCOracle.from_engine(engine)


def _new_student(hp: Hyperparams, obs_mean, obs_var, clip_obs: float, seed: int) -> Student:
    # deferred: stable-baselines3 (train extra) is optional
    from agents.rl.sb3_vec_env import make_sb3_vec_env

    venv = make_sb3_vec_env(1, hp.env_config, seed=seed)
    model = algorithm_class(hp.algo)(hp.policy, venv, seed=seed, device="cpu", **hp.algo_kwargs)
    return Student(model, obs_mean, obs_var, clip_obs)


def _save_student(student: Student, hp: Hyperparams, path: Path, seed: int, extra: dict[str, Any]) -> Path:
    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.vec_env import VecNormalize

    venv = student.model.get_env()
    vecnorm = VecNormalize(venv, training=False, norm_obs=True, norm_reward=False, clip_obs=student.clip_obs)
    vecnorm.obs_rms.mean = student.obs_mean.copy()
    vecnorm.obs_rms.var = student.obs_var.copy()
    vecnorm.obs_rms.count = float(extra.get("labels", 1))
    engine = venv.venv.engine if hasattr(venv, "venv") else venv.engine
    meta = build_metadata(
        student.model,
        hp.env_config,
        float(engine.scales.velocity),
        float(engine.scales.amplitude),
        vecnorm=vecnorm,
        seed=seed,
        extra={"dagger": extra},
    )
    return save_model(student.model, path, meta)


def distil(
    hp: Hyperparams,
    out: str | Path,
    settings: DaggerSettings | None = None,
    teacher: Callable[[VibroBotEngine], Any] = oracle_teacher,
    seed: int = 0,
    n_eval_episodes: int = 16,
    overwrite: bool = False,
    threads: int = 1,
    log: Callable[[str], None] = print,
    teacher_name: str = "oracle",
) -> DaggerResult:
    """Train a deployable student of ``hp``'s network and observation by DAgger against
    ``teacher`` (see the module docstring) into the run folder ``out``; resumes a run of
    the same settings found there, ``teacher_name`` included (the DAgger file's ``teacher``,
    recorded).  ``threads``: torch's threads during each fit."""
    settings = DaggerSettings() if settings is None else settings
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < MAX_SEED:
        raise UserInputError(f"DAgger seed must be an integer in [0, {MAX_SEED}), got {seed!r}")
    out = Path(out)
    record = {
        "settings": asdict(settings),
        "seed": seed,
        "teacher": str(teacher_name),
        "n_eval_episodes": n_eval_episodes,
        "hyperparams": recorded_config_path(hp.source),  # not compared on resume (see below)
        "student_hyperparams": json_safe(hp.raw),
        "env_config": json_safe(hp.env_config),
    }
    eval_config = deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}})
    with locked_run_folder(out):
        rows = _open_run_folder(out, record, overwrite)
        log_path = out / "dagger_log.csv"
        done = len(rows)
        parts = [LabelledData.load(out / f"labels_{i}.npz") for i in range(done)]
        student: Student | None = None
        t_start = time.perf_counter() - (float(rows[-1]["wall_time_s"]) if rows else 0.0)
        for iteration in range(settings.iterations + 1):
            if iteration < done:
                continue
            if student is None and done > 0:
                student = _load_student(hp, out / f"student_{done - 1}.zip", seed)
            rng = np.random.default_rng([seed, iteration])  # the same whether resumed or not
            beta = settings.beta(iteration)
            engine = training_engine(hp.env_config, settings.episodes, seed, iteration)
            data, rollout_error = collect_labels(
                engine, teacher(engine), None if student is None else student.act, beta, rng
            )
            data.save(out / f"labels_{iteration}.npz")
            parts.append(data)
            if student is None:  # normalised with iteration 0's statistics
                obs = data.obs.astype(np.float64)
                clip = float((hp.normalize or {}).get("clip_obs", 10.0))
                student = _new_student(hp, obs.mean(axis=0), obs.var(axis=0), clip, seed)
            loss = fit_student(student, LabelledData.concatenate(parts), settings, rng, threads=threads)
            error, terminated = validation_error(student.act, eval_config, n_eval_episodes)
            labels = sum(len(p) for p in parts)
            _save_student(
                student,
                hp,
                out / f"student_{iteration}.zip",
                seed,
                {"iteration": iteration, "labels": labels, "settings": asdict(settings)},
            )
            row = {
                "iteration": str(iteration),
                "beta": f"{beta:.6f}",
                "labels": str(labels),
                "rollout_error": f"{rollout_error:.6f}",
                "fit_loss": f"{loss:.6f}",
                "validation_error": f"{error:.6f}",
                "validation_terminated": str(terminated),
                "wall_time_s": f"{time.perf_counter() - t_start:.2f}",
            }
            rows.append(row)
            _append_log_row(log_path, row)
            log(
                f"dagger iteration {iteration}: beta {beta:.3f}, {labels} labels, "
                f"rollout {rollout_error:.4f}, fit {loss:.5f}, validation {error:.4f} "
                f"({terminated} ended at the envelope)"
            )
        return DaggerResult(out, _keep_best(out, rows), rows)


def training_engine(config: dict[str, Any], episodes: int, seed: int, iteration: int) -> VibroBotEngine:
    """The engine of run ``seed``'s ``iteration``: its ``episodes`` reset with the seeds
    ``DAGGER_SEED + 100_000 seed + 1_000 iteration + j``."""
    engine = VibroBotEngine(episodes, config)
    base = DAGGER_SEED + 100_000 * seed + 1_000 * iteration
    for j in range(episodes):
        engine.reset_one(j, seed=base + j)
    return engine


def _open_run_folder(out: Path, record: dict[str, Any], overwrite: bool) -> list[dict[str, Any]]:
    """Check that ``out`` is empty or holds a run of the same settings (``record``), clear it
    if ``overwrite``, write the settings and return the log rows of the iterations done.

    The student's hyperparameters are compared by content (``student_hyperparams``), not by
    the path they were read from (``hyperparams``): the same file in another checkout or
    installation resumes, an edited one is refused.  A run recorded before the content was
    kept (no ``student_hyperparams``) is compared on the rest; one recorded before the
    teacher was (no ``teacher``) had the oracle."""
    settings_path = out / "dagger_settings.json"
    if folder_content(out) and not overwrite:
        if not settings_path.is_file():
            raise UserInputError(f"output folder {str(out)!r} is not empty and holds no DAgger run")
        recorded = json.loads(settings_path.read_text())
        recorded.setdefault("teacher", "oracle")  # recorded before other teachers: the oracle
        wanted = json.loads(json.dumps(record))
        keys = (set(recorded) | set(wanted)) - {"hyperparams"}
        if "student_hyperparams" not in recorded:
            keys.discard("student_hyperparams")
        differ = sorted(k for k in keys if recorded.get(k) != wanted.get(k))
        if differ:
            raise UserInputError(
                f"output folder {str(out)!r} holds a DAgger run with other settings "
                f"({settings_path}: {', '.join(differ)} differ); use another folder or overwrite"
            )
        record = {**wanted, "hyperparams": recorded.get("hyperparams", wanted["hyperparams"])}
    elif overwrite:
        for p in out.iterdir():
            if p.name.startswith(("labels_", "student_", "dagger_", "best_model", "final_model")):
                p.unlink()
    settings_path.write_text(json.dumps(record, indent=1))
    log_path = out / "dagger_log.csv"
    if not log_path.is_file():
        return []
    with open(log_path, newline="") as fh:
        return [dict(r) for r in csv.DictReader(fh)]


def _append_log_row(log_path: Path, row: dict[str, str]) -> None:
    new = not log_path.is_file()
    with open(log_path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=DAGGER_LOG_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)


def _keep_best(out: Path, rows: list[dict[str, Any]]) -> int:
    """Copy the best iteration's student (lowest validation error among the iterations with
    no envelope event, if any) to ``best_model.zip`` and the last to ``final_model.zip``;
    returns the best iteration."""
    clear = [r for r in rows if int(r["validation_terminated"]) == 0] or rows
    best_iteration = int(min(clear, key=lambda r: float(r["validation_error"]))["iteration"])
    for name, iteration in (
        ("best_model.zip", best_iteration),
        ("final_model.zip", int(rows[-1]["iteration"])),
    ):
        (out / name).write_bytes((out / f"student_{iteration}.zip").read_bytes())
    return best_iteration


def _load_student(hp: Hyperparams, path: Path, seed: int) -> Student:
    """The student saved at ``path`` (torch weights and its normalisation) to continue from."""
    meta = read_metadata(path)
    norm = normalization_from_metadata(meta, source=str(path))
    model, _ = load_model(path, device="cpu")
    student = _new_student(hp, norm.mean, norm.var, norm.clip_obs, seed)
    student.model.policy.load_state_dict(model.policy.state_dict())
    return student


#: Teachers by the name a DAgger file gives (``teacher:``); any other value is a trained
#: policy (:func:`policy_teacher`).
TEACHERS: dict[str, Callable[[VibroBotEngine], Any]] = {"oracle": oracle_teacher}


def policy_teacher(reference: str | Path, base: str | Path | None = None) -> Callable[[VibroBotEngine], Any]:
    """A trained, deployable policy as the teacher: ``reference`` is a model zip or a folder
    of them (an ensemble, :func:`agents.rl.ensemble.load_trained_policy`), relative to
    ``base`` (a DAgger file's folder) if it is there, else as given or a packaged name
    (``dagger_ensemble``).  It is loaded once; ``teacher(engine)`` checks that it reads the
    engine's observation (the student's: the same width and observation option) and returns
    it.  ``UserInputError`` names the reference it cannot load."""
    local = Path(base) / reference if base is not None else None
    source = local if local is not None and local.exists() else Path(reference)
    try:
        policy = load_trained_policy(source)
    except (FileNotFoundError, OSError) as err:
        raise UserInputError(
            f"teacher {str(reference)!r}: not a model zip, a folder of them or a packaged name ({err})"
        ) from None

    def teacher(engine: VibroBotEngine) -> Any:
        width = engine.obs_layout.size
        if width not in tuple(policy.obs_sizes):
            raise UserInputError(
                f"teacher {str(reference)!r} reads observations of width {tuple(policy.obs_sizes)}, "
                f"the student's env gives {width}"
            )
        # the observation options, validated (defaults filled in), compared but for the
        # privileged part, which a deployable teacher never reads
        wanted = make_config({"observation": (policy.env_overrides or {}).get("observation") or {}})
        wanted, given = dict(wanted["observation"]), dict(engine.config["observation"])
        keys = (set(wanted) | set(given)) - {"privileged"}
        differ = sorted(k for k in keys if wanted.get(k) != given.get(k))
        if differ:
            raise UserInputError(
                f"teacher {str(reference)!r} was trained with another observation option than the "
                f"student's env ({', '.join(differ)} differ: {[wanted.get(k) for k in differ]} against "
                f"{[given.get(k) for k in differ]})"
            )
        return policy

    return teacher


def teacher_of(name: str, base: str | Path | None = None) -> Callable[[VibroBotEngine], Any]:
    """The teacher a DAgger file names: one of :data:`TEACHERS`, else :func:`policy_teacher`."""
    return TEACHERS[name] if name in TEACHERS else policy_teacher(name, base)


@dataclass(frozen=True)
class DaggerFile:
    """A parsed DAgger file (``configs/dagger/``): the student's hyperparameters (an rl-zoo
    file: network, observation and env), the teacher's name and the schedule."""

    student: Hyperparams
    teacher: str
    settings: DaggerSettings
    source: str
    #: The teacher the file names, resolved once when the file is read (:func:`teacher_of`).
    make_teacher: Callable[[VibroBotEngine], Any] = field(compare=False, repr=False)


def load_dagger_file(path: str | Path, env_id: str = "vibrobot_env/VibroBot-v1") -> DaggerFile:
    """Read a DAgger file: a file path or the name of one shipped in ``configs/dagger/``
    (``vibrobot_memory``, ``vibrobot_history``, ``vibrobot_history_distil``, ...).  Its entry
    for ``env_id`` has ``student`` (an rl-zoo hyperparameter file, relative to the DAgger
    file's folder or a packaged PPO name), ``teacher`` (a name of :data:`TEACHERS`, or a
    trained policy: :func:`policy_teacher`, relative to the DAgger file's folder) and the
    fields of :class:`DaggerSettings`; an unknown key is an error naming it."""
    path = find_file(path, CONFIGS_PACKAGE, "dagger")
    data = read_yaml(path, "DAgger file")
    if not isinstance(data, dict) or not isinstance(data.get(env_id), dict):
        raise UserInputError(f"DAgger file {str(path)!r} has no entry {env_id!r}")
    entry = dict(data[env_id])
    fields = set(DaggerSettings.__dataclass_fields__)
    unknown = sorted(set(entry) - fields - {"student", "teacher"})
    if unknown:
        raise UserInputError(
            f"DAgger file {str(path)!r}: unknown key(s) {unknown}; "
            f"accepted: student, teacher, {sorted(fields)}"
        )
    if "student" not in entry:
        raise UserInputError(f"DAgger file {str(path)!r}: no 'student' (the rl-zoo file of the student)")
    teacher = str(entry.pop("teacher", "oracle"))
    try:
        make_teacher = teacher_of(teacher, Path(path).parent)
    except UserInputError as err:
        raise UserInputError(
            f"DAgger file {str(path)!r}: unknown teacher {teacher!r}; known: {sorted(TEACHERS)}, "
            f"or a trained policy: a model zip, a folder of them or a packaged name ({err})"
        ) from None
    student_ref = str(entry.pop("student"))
    local = Path(path).parent / student_ref
    student = load_hyperparams(local if local.is_file() else student_ref, env_id=env_id, algo="ppo")
    try:
        settings = DaggerSettings(**entry)
    except UserInputError as err:
        raise UserInputError(f"DAgger file {str(path)!r}: {err}") from None
    return DaggerFile(student, teacher, settings, str(path), make_teacher)
