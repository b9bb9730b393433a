"""PPO (Stable-Baselines3) for VibroBot-v0: hyperparameters, training, saving and loading.

Hyperparameter files
--------------------
``configs/ppo/*.yaml`` use rl-baselines3-zoo's format: a top-level key per env id (here
``vibrobot_env/VibroBot-v0``) mapping to::

    n_envs: 16                  # copies of the SB3 adapter (agents.sb3_vec_env), no subprocesses
    n_timesteps: !!float 1e6
    policy: MlpPolicy
    normalize: "dict(norm_obs=True, norm_reward=False)"   # or true / false / a mapping
    policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
    learning_rate: lin_3e-4     # a float or lin_<float> (linear decay to 0), as in the zoo
    clip_range: 0.2             # idem
    env_kwargs:                 # optional: {config: {...env overrides}} and/or
      config_file: ../env/domain_randomized.yaml   # (relative to the YAML file)
    # every other key is a PPO constructor argument: n_steps, batch_size, gamma, gae_lambda,
    # n_epochs, ent_coef, vf_coef, max_grad_norm, target_kl, use_sde, ...

Unknown keys raise ``ValueError`` naming them.  ``policy_kwargs``/``normalize`` strings are
Python expressions evaluated with only ``dict``, ``nn`` (torch.nn) and ``th`` (torch) in
scope, as in the zoo.

Saved models
------------
:func:`save_model` writes ``<stem>.zip`` (SB3's format) and adds a member
``vibrobot_meta.json`` to the archive: format version, observation layout (names, version,
shape, bounds), action shape, ``v_top``, the env config, the VecNormalize statistics (also
saved beside the model as ``<stem>_vecnormalize.pkl`` when VecNormalize is used), the number
of timesteps, the seed and the library versions.  :func:`load_model` /
:class:`PPOPolicy` refuse (``ValueError`` saying why) a file that is not a zip / is damaged,
has no vibrobot metadata, or was trained on another observation layout or velocity
normalisation.

Training
--------
:func:`train` -- used by ``vibrobot train`` -- builds the SB3 adapter
(:func:`agents.sb3_vec_env.make_sb3_vec_env`, seeded ``seed + i``), optional VecNormalize,
an :class:`EvalCallback` on held-out seeds (:data:`agents.scenarios.EVAL_SEED`, the same
episodes at every evaluation; its reward is the tracking error alone, without the training
env's ``reward.control_change_weight``), a checkpoint callback (model + statistics + metadata),
TensorBoard logs and a progress bar.  ``resume=`` continues from a checkpoint up to
``n_timesteps``; a ``KeyboardInterrupt`` saves ``interrupted.zip`` (+ statistics) first.
Seeding is deterministic: ``set_random_seed(seed)``, ``PPO(seed=seed)``, env copy ``i``
seeded ``seed + i`` (a resumed run reseeds its envs with ``seed + num_timesteps``, so it is
reproducible from the checkpoint, though not bit-identical to an uninterrupted run).
"""

from __future__ import annotations

import contextlib
import csv
import inspect
import json
import math
import os
import pickle
import platform
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.policies import OBS_LAYOUT, OBS_LAYOUT_VERSION, OBS_SIZE, BasePolicy
from agents.scenarios import EVAL_SEED
from vibrobot_env.config import load_config, make_config
from vibrobot_env.registration import ENV_ID

__all__ = [
    "META_NAME",
    "MODEL_FORMAT_VERSION",
    "PPOPolicy",
    "TrainResult",
    "load_hyperparams",
    "load_model",
    "read_metadata",
    "save_model",
    "train",
]

META_NAME = "vibrobot_meta.json"
MODEL_FORMAT = "vibrobot-ppo"
MODEL_FORMAT_VERSION = 1
#: Relative tolerance on v_top between the training env and the env a model is used on.
V_TOP_RTOL = 1e-3

#: Keys of a zoo hyperparameter entry that are not PPO constructor arguments.
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "normalize_kwargs", "env_kwargs",
            "policy_kwargs")
#: Zoo keys that exist but are not supported here (raise instead of being ignored).
UNSUPPORTED_ZOO_KEYS = ("env_wrapper", "frame_stack", "callback", "vec_env_wrapper",
                        "eval_env_kwargs")


# ============================================================================ hyperparameters
def _eval_expr(text: str, what: str) -> Any:
    import torch
    from torch import nn

    try:
        return eval(text, {"__builtins__": {}}, {"dict": dict, "nn": nn, "th": torch,
                                                 "True": True, "False": False, "None": None})
    except Exception as err:
        raise ValueError(f"hyperparameter {what} = {text!r} is not a valid expression: {err}") \
            from None


def _schedule(value: Any, what: str) -> Any:
    if isinstance(value, str):
        if value.startswith("lin_"):
            try:
                start = float(value[4:])
            except ValueError:
                raise ValueError(f"hyperparameter {what} = {value!r}: expected lin_<float>") \
                    from None

            def linear(progress_remaining: float) -> float:
                return progress_remaining * start

            linear.__name__ = f"linear_{start:g}"
            return linear
        try:
            return float(value)
        except ValueError:
            raise ValueError(f"hyperparameter {what} = {value!r}: expected a number or "
                             "lin_<float>") from None
    return value


@dataclass
class Hyperparams:
    """A parsed zoo entry; ``ppo_kwargs`` go to the PPO constructor."""

    n_envs: int
    n_timesteps: int
    policy: str
    normalize: dict[str, Any] | None
    env_config: dict[str, Any]
    ppo_kwargs: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = ""


def load_hyperparams(path: str | os.PathLike[str], env_id: str = ENV_ID,
                     env_config: dict[str, Any] | None = None) -> Hyperparams:
    """Read a zoo-style YAML file and parse the entry for ``env_id``.

    ``env_config`` (already-merged overrides, e.g. from ``--env-config``) replaces the file's
    ``env_kwargs``.
    """
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise ValueError(f"cannot read hyperparameter file {str(path)!r}: {err}") from None
    except yaml.YAMLError as err:
        raise ValueError(f"hyperparameter file {str(path)!r} is not valid YAML: {err}") from None
    if not isinstance(data, dict) or env_id not in data:
        keys = list(data) if isinstance(data, dict) else []
        raise ValueError(f"hyperparameter file {str(path)!r} has no entry {env_id!r} "
                         f"(found {keys})")
    return parse_hyperparams(data[env_id], base_dir=path.parent, env_config=env_config,
                             source=str(path))


def parse_hyperparams(entry: dict[str, Any], base_dir: str | os.PathLike[str] = ".",
                      env_config: dict[str, Any] | None = None, source: str = "") -> Hyperparams:
    """Parse one zoo entry (see the module docstring)."""
    from stable_baselines3 import PPO

    if not isinstance(entry, dict):
        raise ValueError(f"hyperparameter entry must be a mapping, got {entry!r}")
    bad = [k for k in entry if k in UNSUPPORTED_ZOO_KEYS]
    if bad:
        raise ValueError(f"hyperparameter key(s) {bad} are not supported by vibrobot train")
    allowed = set(inspect.signature(PPO.__init__).parameters) - {"self", "env", "policy",
                                                                  "tensorboard_log", "verbose",
                                                                  "device", "seed",
                                                                  "_init_setup_model"}
    unknown = [k for k in entry if k not in ZOO_KEYS and k not in allowed]
    if unknown:
        raise ValueError(f"unknown hyperparameter key(s) {unknown}; PPO accepts "
                         f"{sorted(allowed)} plus the zoo keys {list(ZOO_KEYS)}")
    try:
        n_envs = int(entry.get("n_envs", 1))
        n_timesteps = int(float(entry.get("n_timesteps", 1e6)))
    except (TypeError, ValueError):
        raise ValueError("hyperparameters n_envs and n_timesteps must be numbers") from None
    if n_envs < 1 or n_timesteps < 1:
        raise ValueError(f"n_envs and n_timesteps must be >= 1, got {n_envs}, {n_timesteps}")
    norm = entry.get("normalize", False)
    if isinstance(norm, str):
        norm = _eval_expr(norm, "normalize")
    if norm is True:
        norm = {}
    elif norm is False or norm is None:
        norm = None
    elif not isinstance(norm, dict):
        raise ValueError(f"hyperparameter normalize must be a bool or a mapping, got {norm!r}")
    if norm is not None:
        norm = {"norm_obs": True, "norm_reward": True, **norm,
                **(entry.get("normalize_kwargs") or {})}
    if env_config is None:
        kw = entry.get("env_kwargs") or {}
        if not isinstance(kw, dict) or set(kw) - {"config", "config_file"}:
            raise ValueError("hyperparameter env_kwargs may only hold 'config' and 'config_file'"
                             f", got {kw!r}")
        cfg: dict[str, Any] = {}
        if kw.get("config_file"):
            cfg = load_config(Path(base_dir) / kw["config_file"])
        if kw.get("config"):
            cfg = _deep_merge(cfg, kw["config"])
        env_config = make_config(cfg)
    else:
        env_config = make_config(env_config)
    ppo_kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    for key in ("learning_rate", "clip_range", "clip_range_vf"):
        if key in ppo_kwargs:
            ppo_kwargs[key] = _schedule(ppo_kwargs[key], key)
    for key in ("batch_size", "n_steps", "n_epochs"):
        if key in ppo_kwargs:
            ppo_kwargs[key] = int(ppo_kwargs[key])
    pk = entry.get("policy_kwargs")
    if isinstance(pk, str):
        pk = _eval_expr(pk, "policy_kwargs")
    if pk is not None:
        if not isinstance(pk, dict):
            raise ValueError(f"hyperparameter policy_kwargs must be a mapping, got {pk!r}")
        ppo_kwargs["policy_kwargs"] = pk
    return Hyperparams(n_envs=n_envs, n_timesteps=n_timesteps,
                       policy=str(entry.get("policy", "MlpPolicy")), normalize=norm,
                       env_config=env_config, ppo_kwargs=ppo_kwargs, raw=dict(entry),
                       source=source)


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) \
            else v
    return out


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


# ============================================================================ save / load
def vecnormalize_path(model_path: str | os.PathLike[str]) -> Path:
    """``<stem>_vecnormalize.pkl`` beside ``<stem>.zip``."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    return p.with_name(f"{stem}_vecnormalize.pkl")


def _zip_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    return p if p.name.endswith(".zip") else p.with_name(p.name + ".zip")


def build_metadata(model: Any, env_config: dict[str, Any], v_top: float, amplitude_scale: float,
                   vecnorm: Any = None, seed: int | None = None,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``vibrobot_meta.json`` content for ``model`` (see the module docstring)."""
    import stable_baselines3
    import torch

    from vibrobot_env.envs import layout

    meta: dict[str, Any] = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "algorithm": "PPO",
        "env_id": ENV_ID,
        "obs_layout": list(OBS_LAYOUT),
        "obs_layout_version": OBS_LAYOUT_VERSION,
        "obs_shape": [OBS_SIZE],
        "obs_low": layout.OBS_LOW.astype(float).tolist(),
        "obs_high": layout.OBS_HIGH.astype(float).tolist(),
        "action_shape": [2],
        "v_top": float(v_top),
        "amplitude_scale": float(amplitude_scale),
        "env_config": _jsonable(env_config),
        "num_timesteps": int(getattr(model, "num_timesteps", 0)),
        "seed": seed,
        "normalize": None,
        "versions": {"stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "numpy": np.__version__,
                     "python": platform.python_version()},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if vecnorm is not None:
        rms = vecnorm.obs_rms
        meta["normalize"] = {"norm_obs": bool(vecnorm.norm_obs),
                             "norm_reward": bool(vecnorm.norm_reward),
                             "clip_obs": float(vecnorm.clip_obs), "epsilon": float(vecnorm.epsilon),
                             "obs_mean": np.asarray(rms.mean, dtype=float).tolist(),
                             "obs_var": np.asarray(rms.var, dtype=float).tolist(),
                             "obs_count": float(rms.count)}
    if extra:
        meta.update(_jsonable(extra))
    return meta


def save_model(model: Any, path: str | os.PathLike[str], meta: dict[str, Any],
               vecnorm: Any = None) -> Path:
    """Save ``model`` to ``<stem>.zip`` with ``meta`` inside, and ``vecnorm``'s statistics to
    ``<stem>_vecnormalize.pkl``.  Writes go to temporary files first, then are renamed."""
    zpath = _zip_path(path)
    zpath.parent.mkdir(parents=True, exist_ok=True)
    tmp = zpath.with_name(zpath.name + ".tmp.zip")
    model.save(tmp)
    with zipfile.ZipFile(tmp, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(META_NAME, json.dumps(meta, indent=1))
    if vecnorm is not None:
        vpath = vecnormalize_path(zpath)
        vtmp = vpath.with_name(vpath.name + ".tmp")
        vecnorm.save(vtmp)
        os.replace(vtmp, vpath)
    os.replace(tmp, zpath)
    return zpath


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The vibrobot metadata of a saved model; ``ValueError`` if the file is missing, not a
    zip, damaged, or not a vibrobot PPO model."""
    zpath = Path(path)
    if not zpath.exists() and _zip_path(zpath).exists():
        zpath = _zip_path(zpath)
    if not zpath.is_file():
        raise ValueError(f"model file {str(zpath)!r} does not exist")
    try:
        with zipfile.ZipFile(zpath) as zf:
            bad = zf.testzip()
            if bad is not None:
                raise ValueError(f"member {bad!r} fails its CRC check")
            names = zf.namelist()
            if META_NAME not in names:
                raise ValueError(f"model file {str(zpath)!r} has no {META_NAME}: it was not "
                                 "saved by vibrobot (agents.ppo.save_model)")
            meta = json.loads(zf.read(META_NAME).decode("utf-8"))
    except (zipfile.BadZipFile, EOFError, OSError, zlib_error()) as err:
        raise ValueError(f"model file {str(zpath)!r} is corrupt or not a model zip: {err}") \
            from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model file {str(zpath)!r}: unreadable {META_NAME}: {err}") from None
    except ValueError as err:
        if "model file" in str(err):
            raise
        raise ValueError(f"model file {str(zpath)!r} is corrupt: {err}") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ValueError(f"model file {str(zpath)!r} is not a {MODEL_FORMAT} model")
    return meta


def zlib_error() -> type[Exception]:
    import zlib

    return zlib.error


def check_compatible(meta: dict[str, Any], v_top: float | None = None, source: str = "model"
                     ) -> None:
    """Raise ``ValueError`` if ``meta`` describes another observation layout (or, given
    ``v_top``, another velocity normalisation) than this library's env."""
    from vibrobot_env.envs import layout

    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise ValueError(f"{source}: model format version {meta.get('format_version')!r}, this "
                         f"library reads version {MODEL_FORMAT_VERSION}")
    problems = []
    if meta.get("obs_layout_version") != OBS_LAYOUT_VERSION:
        problems.append(f"observation layout version {meta.get('obs_layout_version')!r} != "
                        f"{OBS_LAYOUT_VERSION}")
    if list(meta.get("obs_layout", [])) != list(OBS_LAYOUT):
        problems.append(f"observation components {meta.get('obs_layout')!r} != {list(OBS_LAYOUT)}")
    if list(meta.get("obs_shape", [])) != [OBS_SIZE]:
        problems.append(f"observation shape {meta.get('obs_shape')!r} != [{OBS_SIZE}]")
    for key, ref in (("obs_low", layout.OBS_LOW), ("obs_high", layout.OBS_HIGH)):
        got = meta.get(key)
        if got is None or len(got) != ref.size or not np.allclose(got, ref):
            problems.append(f"observation bounds {key} {got!r} != {ref.tolist()}")
    if list(meta.get("action_shape", [])) != [2]:
        problems.append(f"action shape {meta.get('action_shape')!r} != [2]")
    if problems:
        raise ValueError(f"{source} was trained on another observation layout: "
                         + "; ".join(problems))
    if v_top is not None:
        trained = float(meta.get("v_top", math.nan))
        if not (abs(trained - v_top) <= V_TOP_RTOL * abs(v_top)):
            raise ValueError(
                f"{source} was trained with velocity normalisation v_top = {trained:.6g}, but "
                f"this env uses v_top = {v_top:.6g}: the observations would be scaled "
                "differently (was the model trained before vibrobot_env/exact_map.py existed, or "
                "for another plant?); retrain it")


def load_model(path: str | os.PathLike[str], env: Any = None, device: str = "cpu",
               v_top: float | None = None, **kwargs: Any):
    """Load a PPO model saved by :func:`save_model` after checking its metadata; returns
    ``(model, meta)``."""
    from stable_baselines3 import PPO

    zpath = Path(path)
    if not zpath.exists() and _zip_path(zpath).exists():
        zpath = _zip_path(zpath)
    meta = read_metadata(zpath)
    check_compatible(meta, v_top, source=f"model file {str(zpath)!r}")
    try:
        model = PPO.load(zpath, env=env, device=device, **kwargs)
    except (ValueError, KeyError, RuntimeError, zipfile.BadZipFile, pickle.UnpicklingError,
            EOFError) as err:
        raise ValueError(f"model file {str(zpath)!r} is corrupt or incompatible: {err}") from None
    if tuple(model.observation_space.shape) != (OBS_SIZE,):
        raise ValueError(f"model file {str(zpath)!r} expects observations of shape "
                         f"{model.observation_space.shape}, not ({OBS_SIZE},)")
    return model, meta


def _load_vecnormalize(path: Path, venv: Any) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    try:
        return VecNormalize.load(str(path), venv)
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, KeyError) as err:
        raise ValueError(f"normalization statistics {str(path)!r} are corrupt: {err}") from None


class PPOPolicy(BasePolicy):
    """A saved PPO model behind the common ``predict`` interface, with its VecNormalize
    observation statistics applied (from ``<stem>_vecnormalize.pkl`` when it exists, else
    from the copy in the model's metadata).

    ``PPOPolicy.load(path, v_top=env.engine.scales.velocity)`` also checks the velocity
    normalisation.  Observations may be single (8,) or batched (N, 8).
    """

    name = "ppo"

    def __init__(self, model: Any, meta: dict[str, Any], obs_mean: np.ndarray | None = None,
                 obs_var: np.ndarray | None = None, clip_obs: float = 10.0,
                 epsilon: float = 1e-8, path: str = ""):
        self.model = model
        self.meta = meta
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.path = path

    @classmethod
    def load(cls, path: str | os.PathLike[str], v_top: float | None = None,
             device: str = "cpu") -> PPOPolicy:
        model, meta = load_model(path, device=device, v_top=v_top)
        zpath = _zip_path(path) if not Path(path).exists() else Path(path)
        norm = meta.get("normalize")
        mean = var = None
        clip, eps = 10.0, 1e-8
        if norm is not None and norm.get("norm_obs", False):
            vpath = vecnormalize_path(zpath)
            if vpath.exists():
                from agents.sb3_vec_env import VibroBotSB3VecEnv

                vn = _load_vecnormalize(vpath, VibroBotSB3VecEnv(1, meta.get("env_config")
                                                                 if _config_ok(meta) else None))
                mean, var = vn.obs_rms.mean, vn.obs_rms.var
                clip, eps = vn.clip_obs, vn.epsilon
            else:
                mean, var = np.asarray(norm["obs_mean"]), np.asarray(norm["obs_var"])
                clip, eps = norm["clip_obs"], norm["epsilon"]
            if np.shape(mean) != (OBS_SIZE,):
                raise ValueError(f"normalization statistics of {str(zpath)!r} have shape "
                                 f"{np.shape(mean)}, not ({OBS_SIZE},)")
        return cls(model, meta, mean, var, clip, eps, path=str(zpath))

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        return np.clip((obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon),
                       -self.clip_obs, self.clip_obs)

    def _act(self, obs, state, deterministic):
        x = self.normalize(obs).astype(np.float32)
        actions, _ = self.model.predict(x, deterministic=deterministic)
        return np.clip(actions, -1.0, 1.0), None

    def __repr__(self) -> str:
        return f"PPOPolicy({self.path!r}, timesteps={self.meta.get('num_timesteps')})"


def _config_ok(meta: dict[str, Any]) -> bool:
    try:
        make_config(meta.get("env_config"))
    except (ValueError, TypeError):
        return False
    return True


# ============================================================================ callbacks
def _callbacks():
    """Callback classes (defined lazily: SB3 is imported only when training)."""
    from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

    class SeededEvalCallback(EvalCallback):
        """EvalCallback that reseeds the eval env before every evaluation (the same held-out
        episodes each time) and logs ``eval_log.csv``: timesteps, wall time, mean reward and
        the mean absolute tracking error normalised by v_top (``-reward / length``)."""

        def __init__(self, *args: Any, eval_seed: int = EVAL_SEED, csv_path: str | None = None,
                     t_start: float | None = None, **kwargs: Any):
            super().__init__(*args, **kwargs)
            self.eval_seed = eval_seed
            self.csv_path = csv_path
            self.t_start = time.perf_counter() if t_start is None else t_start

        def _on_step(self) -> bool:
            due = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
            if due:
                self.eval_env.seed(self.eval_seed)
            ok = super()._on_step()
            if due and self.csv_path and self.evaluations_results:
                rewards = np.asarray(self.evaluations_results[-1], dtype=float)
                lengths = np.asarray(self.evaluations_length[-1], dtype=float)
                new = not Path(self.csv_path).exists()
                with open(self.csv_path, "a", newline="") as fh:
                    w = csv.writer(fh)
                    if new:
                        w.writerow(["timesteps", "wall_time_s", "mean_reward", "std_reward",
                                    "mean_abs_error"])
                    w.writerow([self.num_timesteps, f"{time.perf_counter() - self.t_start:.2f}",
                                f"{rewards.mean():.6f}", f"{rewards.std():.6f}",
                                f"{float(np.mean(-rewards / lengths)):.6f}"])
            return ok

    class SaveBestCallback(BaseCallback):
        """Called by EvalCallback on a new best evaluation: save ``best_model`` (+ statistics
        and metadata)."""

        def __init__(self, save: Any, path: str):
            super().__init__()
            self.save, self.path = save, path

        def _on_step(self) -> bool:
            self.save(Path(self.path) / "best_model")
            return True

    class MetaCheckpointCallback(CheckpointCallback):
        """SB3's CheckpointCallback (``<prefix>_<steps>_steps.zip`` every ``save_freq`` calls),
        saving through :func:`save_model`: metadata inside the zip and the VecNormalize
        statistics as ``<prefix>_<steps>_steps_vecnormalize.pkl``."""

        def __init__(self, save: Any, save_freq: int, save_path: str, name_prefix: str = "ckpt"):
            super().__init__(save_freq, save_path, name_prefix)
            self.save = save

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                self.save(Path(self._checkpoint_path(extension="zip")))
            return True

    class RaiseAfter(BaseCallback):
        """Raise ``KeyboardInterrupt`` after ``n_steps`` timesteps (to test Ctrl-C handling)."""

        def __init__(self, n_steps: int):
            super().__init__()
            self.n_steps = n_steps

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.n_steps:
                raise KeyboardInterrupt(f"simulated Ctrl-C after {self.num_timesteps} steps")
            return True

    return SeededEvalCallback, SaveBestCallback, MetaCheckpointCallback, RaiseAfter


def interrupt_after(n_steps: int) -> Any:
    """A callback raising ``KeyboardInterrupt`` once ``n_steps`` timesteps are done."""
    return _callbacks()[3](n_steps)


# ============================================================================ training
@dataclass
class TrainResult:
    """What :func:`train` did: final model path, whether it was interrupted, timings."""

    model_path: Path
    out_dir: Path
    interrupted: bool
    num_timesteps: int
    wall_time: float
    info: dict[str, Any]


def _reference_levels(env_config: dict[str, Any], n: int) -> dict[str, float]:
    """Mean absolute tracking error of the model-based controllers on the eval episodes."""
    from agents.evaluation import Episode, rollout, tracking_metrics
    from agents.policies import AveragedModelController, ExactMapController, FeedbackController
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, env_config)
    episodes = [Episode(None, EVAL_SEED + i) for i in range(n)]
    out = {}
    for cls in (AveragedModelController, ExactMapController, FeedbackController):
        pol = cls.from_env(core)
        ro = rollout(pol, episodes, env_config)
        out[pol.name] = float(tracking_metrics(ro)["mean_abs_error"].mean())
    return out


def plot_learning_curve(csv_path: str | os.PathLike[str], png_path: str | os.PathLike[str],
                        references: dict[str, float] | None = None, title: str = "") -> Path | None:
    """Eval-log learning curve: tracking error vs timesteps (and wall time); None if matplotlib
    is missing or the log is empty."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    rows = list(csv.DictReader(open(csv_path)))
    if not rows:
        return None
    steps = np.array([float(r["timesteps"]) for r in rows])
    wall = np.array([float(r["wall_time_s"]) for r in rows])
    mae = np.array([float(r["mean_abs_error"]) for r in rows])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, mae, "o-", ms=3, label="PPO (deterministic, held-out eval seeds)")
    refs = dict(references or {})
    if "averaged" in refs:
        refs["0.6 x averaged (target)"] = 0.6 * refs["averaged"]
    for (name, level), style in zip(refs.items(), ("--", ":", "-.", (0, (5, 1, 1, 1))),
                                    strict=False):
        ax.axhline(level, ls=style, color="gray" if "target" not in name else "red", lw=1,
                   label=f"{name}: {level:.3f}")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("mean |v - v_target| / v_top")
    ax.set_yscale("log")
    if steps.size >= 2 and wall[-1] > wall[0]:
        top = ax.secondary_xaxis("top", functions=(
            lambda s: np.interp(s, steps, wall / 60.0),
            lambda m: np.interp(m, wall / 60.0, steps)))
        top.set_xlabel("wall time [min]")
    ax.set_title(title or "PPO learning curve")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(png_path, dpi=120)
    plt.close(fig)
    return Path(png_path)


def _numba_threads() -> int:
    import numba

    return int(numba.get_num_threads())


def _start_numba_threads() -> None:
    """Run one parallel env step on a throw-away core.  Numba's OpenMP thread pool starts on
    the first parallel call and resets torch's intra-op thread count to the number of cores;
    starting it before ``torch.set_num_threads`` keeps the requested count."""
    from vibrobot_env.envs import VibroBotEngine

    core = VibroBotEngine(1, None)
    core.reset_one(0, seed=0, options={"target_schedule": 0.0})
    core.step_all(np.zeros((1, 2)))


def train(hyperparams: Hyperparams, out_dir: str | os.PathLike[str], seed: int = 0,
          n_timesteps: int | None = None, resume: str | os.PathLike[str] | None = None,
          eval_freq: int = 20_000, n_eval_episodes: int = 32, checkpoint_freq: int = 100_000,
          progress_bar: bool = True, tensorboard: bool = True, threads: int = 1,
          device: str = "cpu", verbose: int = 0, extra_callbacks: list[Any] | None = None,
          references: bool = True, command: str = "") -> TrainResult:
    """Train (or resume) PPO on the SB3 adapter; see the module docstring.

    ``eval_freq`` and ``checkpoint_freq`` are in timesteps (0 disables).  Writes into
    ``out_dir``: ``final_model.zip`` (or ``interrupted.zip``), ``best_model.zip``,
    ``checkpoints/``, ``eval/evaluations.npz``, ``eval_log.csv``, ``tb/``,
    ``learning_curve.png`` and ``train_info.json``; each model with its
    ``*_vecnormalize.pkl`` when VecNormalize is used.
    """
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.sb3_vec_env import make_sb3_vec_env

    t_start = time.perf_counter()
    _start_numba_threads()
    torch.set_num_threads(max(1, int(threads)))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    hp = hyperparams
    total = int(hp.n_timesteps if n_timesteps is None else n_timesteps)
    env_config = hp.env_config
    set_random_seed(seed)

    start_steps = 0
    resume_meta = None
    if resume is not None:
        resume_meta = read_metadata(resume)
        check_compatible(resume_meta, source=f"checkpoint {str(resume)!r}")
        start_steps = int(resume_meta.get("num_timesteps", 0))
    venv = make_sb3_vec_env(hp.n_envs, env_config, seed=seed + start_steps)
    core = venv.venv.engine
    v_top, a_scale = float(core.scales.velocity), float(core.scales.amplitude)
    # the evaluation measures the tracking error alone (no control-change penalty)
    eval_config = _deep_merge(env_config, {"reward": {"control_change_weight": 0.0}})
    eval_env = make_sb3_vec_env(n_eval_episodes, eval_config, seed=EVAL_SEED)
    vecnorm = None
    if hp.normalize is not None:
        if resume is not None:
            vpath = vecnormalize_path(_zip_path(resume))
            if not vpath.exists():
                raise ValueError(f"checkpoint {str(resume)!r} was trained with VecNormalize but "
                                 f"its statistics {str(vpath)!r} are missing")
            vecnorm = _load_vecnormalize(vpath, venv)
            vecnorm.training = True
        else:
            vecnorm = VecNormalize(venv, gamma=hp.ppo_kwargs.get("gamma", 0.99), **hp.normalize)
        eval_env = VecNormalize(eval_env, training=False, norm_obs=vecnorm.norm_obs,
                                norm_reward=False, clip_obs=vecnorm.clip_obs)
        train_env = vecnorm
    else:
        train_env = venv
    tb = str(out / "tb") if tensorboard else None
    if resume is not None:
        model, _ = load_model(resume, env=train_env, device=device, v_top=v_top,
                              tensorboard_log=tb)
    else:
        model = PPO(hp.policy, train_env, seed=seed, device=device, verbose=verbose,
                    tensorboard_log=tb, **hp.ppo_kwargs)

    extra = {"hyperparams_file": hp.source, "hyperparams": hp.raw, "command": command}

    def save(path: Path) -> Path:
        meta = build_metadata(model, env_config, v_top, a_scale, vecnorm, seed, extra)
        return save_model(model, path, meta, vecnorm)

    SeededEvalCallback, SaveBestCallback, MetaCheckpointCallback, _ = _callbacks()
    callbacks: list[Any] = []
    n = hp.n_envs
    if eval_freq > 0:
        callbacks.append(SeededEvalCallback(
            eval_env, n_eval_episodes=n_eval_episodes, eval_freq=max(1, eval_freq // n),
            log_path=str(out / "eval"), deterministic=True, verbose=0,
            callback_on_new_best=SaveBestCallback(save, str(out)),
            csv_path=str(out / "eval_log.csv"), t_start=t_start, warn=False))
    if checkpoint_freq > 0:
        callbacks.append(MetaCheckpointCallback(save, max(1, checkpoint_freq // n),
                                                str(out / "checkpoints")))
    callbacks += list(extra_callbacks or [])
    remaining = max(0, total - start_steps)
    interrupted = False
    t_learn = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(callbacks),
                        progress_bar=progress_bar, reset_num_timesteps=resume is None,
                        tb_log_name="PPO")
    except KeyboardInterrupt:
        interrupted = True
    learn_time = time.perf_counter() - t_learn
    final = save(out / ("interrupted" if interrupted else "final_model"))
    wall = time.perf_counter() - t_start
    info: dict[str, Any] = {
        "command": command, "seed": seed, "hyperparams_file": hp.source,
        "hyperparams": _jsonable(hp.raw), "n_timesteps": total,
        "num_timesteps": int(model.num_timesteps), "resumed_from": str(resume) if resume else None,
        "resumed_at": start_steps, "interrupted": interrupted, "model": final.name,
        "learn_wall_time_s": round(learn_time, 2), "total_wall_time_s": round(wall, 2),
        "torch_threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
        "numba_threads": _numba_threads(),
        "v_top": v_top, "env_config": _jsonable(env_config),
    }
    csv_path = out / "eval_log.csv"
    if csv_path.exists():
        rows = list(csv.DictReader(open(csv_path)))
        if rows:
            best = min(rows, key=lambda r: float(r["mean_abs_error"]))
            info["eval"] = {"last": rows[-1], "best": best, "n_eval_episodes": n_eval_episodes,
                            "eval_seed": EVAL_SEED}
        if references and not interrupted:
            with contextlib.suppress(Exception):
                info["reference_levels"] = _reference_levels(eval_config, n_eval_episodes)
        png = plot_learning_curve(csv_path, out / "learning_curve.png",
                                  info.get("reference_levels"))
        if png is not None:
            info["learning_curve"] = png.name
    (out / "train_info.json").write_text(json.dumps(info, indent=1))
    venv.close()
    return TrainResult(final, out, interrupted, int(model.num_timesteps), wall, info)
