"""Saved models (PPO, SAC, ...): SB3's zip plus vibrobot metadata, and the checks made when
loading one.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/model_files.py``.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import platform
import time
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.rl.algorithms import algorithm_class
from agents.rl.exported_actor import ExportedActor
from agents.rl.replay_buffer_files import load_replay_buffer, save_replay_buffer
from vibrobot_env.config import make_config
from vibrobot_env.envs.data_contract import N_PRIVILEGED, OBS_KEY, PRIVILEGED_KEY, observation_layout
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import json_safe
from vibrobot_env.registration import ENV_ID

__all__ = [
    "META_NAME",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "V_TOP_RTOL",
    "Normalization",
    "build_metadata",
    "check_compatible",
    "check_recorded_env_config",
    "checkpoint_files",
    "load_model",
    "load_replay_buffer",
    "normalization_from_metadata",
    "pickled_replay_buffer_path",
    "privileged_normalization_from_metadata",
    "read_metadata",
    "replay_buffer_path",
    "save_model",
    "save_replay_buffer",
    "trained_layout",
    "vecnormalize_from_metadata",
    "vecnormalize_path",
    "zip_path",
]

META_NAME = "vibrobot_meta.json"
MODEL_FORMAT = "vibrobot-sb3"
#: Formats this library reads: the current one, and the PPO-only format of earlier models
#: (identical but for its name).
READ_FORMATS = (MODEL_FORMAT, "vibrobot-ppo")
MODEL_FORMAT_VERSION = 1
#: Relative tolerance on v_top between the training env and the env a model is used on.
V_TOP_RTOL = 1e-3
#: A zip's end-of-central-directory record: its signature and size without the comment.
END_RECORD_SIGNATURE = b"PK\x05\x06"
END_RECORD_SIZE = 22


def vecnormalize_path(model_path: str | os.PathLike[str]) -> Path:
    """``<stem>_vecnormalize.pkl`` beside ``<stem>.zip``."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    return p.with_name(f"{stem}_vecnormalize.pkl")


def replay_buffer_path(model_path: str | os.PathLike[str]) -> Path:
    """``<stem>_replay_buffer.npz`` beside ``<stem>.zip`` (an off-policy checkpoint's buffer,
    :func:`save_replay_buffer`)."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".zip") else p.name
    return p.with_name(f"{stem}_replay_buffer.npz")


def pickled_replay_buffer_path(model_path: str | os.PathLike[str]) -> Path:
    """``<stem>_replay_buffer.pkl``: SB3's pickled buffer, which earlier versions wrote beside
    a checkpoint; never read (a pickle runs code when it is loaded)."""
    p = replay_buffer_path(model_path)
    return p.with_name(p.name[: -len(".npz")] + ".pkl")


def zip_path(path: str | os.PathLike[str]) -> Path:
    """``path`` with the ``.zip`` suffix SB3 adds when saving."""
    p = Path(path)
    return p if p.name.endswith(".zip") else p.with_name(p.name + ".zip")


def checkpoint_files(folder: str | os.PathLike[str]) -> list[Path]:
    """The ``ckpt_<steps>_steps.zip`` checkpoints of a training run in ``folder`` (as written
    by :class:`agents.rl.callbacks.MetaCheckpointCallback`), oldest first."""

    def steps(p: Path) -> int:
        try:
            return int(p.name.split("_")[1])
        except (IndexError, ValueError):
            return -1

    return sorted(Path(folder).glob("ckpt_*_steps.zip"), key=steps)


def build_metadata(
    model: Any,
    env_config: dict[str, Any],
    v_top: float,
    amplitude_scale: float,
    vecnorm: Any = None,
    seed: int | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The ``vibrobot_meta.json`` content for ``model`` (docs/agents_design.md)."""
    # deferred: stable-baselines3 (train extra), torch (train extra) are optional
    import stable_baselines3
    import torch

    obs = observation_layout(env_config)
    meta: dict[str, Any] = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "algorithm": type(model).__name__,
        "env_id": ENV_ID,
        "obs_layout": list(obs.components),
        "obs_layout_version": obs.version,
        "obs_shape": [obs.size],
        "obs_low": obs.low.astype(float).tolist(),
        "obs_high": obs.high.astype(float).tolist(),
        "action_shape": [2],
        "v_top": float(v_top),
        "amplitude_scale": float(amplitude_scale),
        "env_config": json_safe(env_config),
        "num_timesteps": int(getattr(model, "num_timesteps", 0)),
        "seed": seed,
        "normalize": None,
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
        },
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if vecnorm is not None:
        rms, ret = vecnorm.obs_rms, vecnorm.ret_rms
        # a Dict observation (the privileged option): the deployable key's statistics under
        # obs_*, as for a Box, and the privileged key's under privileged_*
        privileged = rms.get(PRIVILEGED_KEY) if isinstance(rms, dict) else None
        rms = rms[OBS_KEY] if isinstance(rms, dict) else rms
        meta["normalize"] = {
            "norm_obs": bool(vecnorm.norm_obs),
            "norm_reward": bool(vecnorm.norm_reward),
            "clip_obs": float(vecnorm.clip_obs),
            "epsilon": float(vecnorm.epsilon),
            "obs_mean": np.asarray(rms.mean, dtype=float).tolist(),
            "obs_var": np.asarray(rms.var, dtype=float).tolist(),
            "obs_count": float(rms.count),
            "clip_reward": float(vecnorm.clip_reward),
            "gamma": float(vecnorm.gamma),
            "ret_mean": float(np.asarray(ret.mean).reshape(-1)[0]),
            "ret_var": float(np.asarray(ret.var).reshape(-1)[0]),
            "ret_count": float(ret.count),
        }
        if privileged is not None:
            meta["normalize"]["privileged_mean"] = np.asarray(privileged.mean, dtype=float).tolist()
            meta["normalize"]["privileged_var"] = np.asarray(privileged.var, dtype=float).tolist()
            meta["normalize"]["privileged_count"] = float(privileged.count)
    if extra:
        meta.update(json_safe(extra))
    return meta


def save_model(model: Any, path: str | os.PathLike[str], meta: dict[str, Any], vecnorm: Any = None) -> Path:
    """Save ``model`` to ``<stem>.zip`` with ``meta`` inside, and ``vecnorm``'s statistics to
    ``<stem>_vecnormalize.pkl``.  Writes go to temporary files first, then are renamed."""
    zpath = zip_path(path)
    zpath.parent.mkdir(parents=True, exist_ok=True)
    tmp = zpath.with_name(zpath.name + ".tmp.zip")
    model.save(tmp)
    with zipfile.ZipFile(tmp, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(META_NAME, json.dumps(meta, indent=1))
    try:  # the deterministic actor, reproducible on any machine (agents.rl.exported_actor)
        actor = ExportedActor.from_sb3(model)
    except ValueError:
        actor = None  # an architecture the format cannot express: SB3Policy runs torch
    if actor is not None:
        actor.add_to_zip(tmp)
    if vecnorm is not None:
        vpath = vecnormalize_path(zpath)
        vtmp = vpath.with_name(vpath.name + ".tmp")
        vecnorm.save(vtmp)
        os.replace(vtmp, vpath)
    os.replace(tmp, zpath)
    return zpath


def _ends_with_its_end_record(zpath: Path, zf: zipfile.ZipFile) -> bool:
    """Whether the zip's end-of-archive record (+ its comment) ends the file: a truncated
    model zip can still open, on a record of an archive nested inside it (SB3's policy.pth)."""
    tail_size = END_RECORD_SIZE + len(zf.comment)
    size = zpath.stat().st_size
    if size < tail_size:
        return False
    with open(zpath, "rb") as fh:
        fh.seek(size - tail_size)
        return fh.read(4) == END_RECORD_SIGNATURE


def read_metadata(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The vibrobot metadata of a saved model; ``ValueError`` if the file is missing, not a
    zip, damaged or truncated, not a vibrobot model, or records an env config the env's own
    validation (:func:`vibrobot_env.config.make_config`) refuses."""
    zpath = Path(path)
    if not zpath.exists() and zip_path(zpath).exists():
        zpath = zip_path(zpath)
    if not zpath.is_file():
        raise UserInputError(f"model file {str(zpath)!r} does not exist")
    damaged = f"model file {str(zpath)!r} is damaged or truncated (or not a model zip)"
    try:
        with zipfile.ZipFile(zpath) as zf:
            if not _ends_with_its_end_record(zpath, zf):
                raise UserInputError(f"{damaged}: the zip's end record is not at the end of the file")
            bad = zf.testzip()
            if bad is not None:
                raise UserInputError(f"{damaged}: member {bad!r} fails its CRC check")
            names = zf.namelist()
            if META_NAME not in names:
                raise UserInputError(
                    f"model file {str(zpath)!r} has no {META_NAME}: it was not "
                    "saved by vibrobot (agents.rl.model_files.save_model)"
                )
            meta = json.loads(zf.read(META_NAME).decode("utf-8"))
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as err:
        raise UserInputError(f"{damaged}: {err}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise UserInputError(f"model file {str(zpath)!r}: unreadable {META_NAME}: {err}") from None
    except ValueError as err:
        if "model file" in str(err):
            raise
        raise UserInputError(f"{damaged}: {err}") from None
    if not isinstance(meta, dict) or meta.get("format") not in READ_FORMATS:
        raise UserInputError(f"model file {str(zpath)!r} is not a {MODEL_FORMAT} model")
    check_recorded_env_config(meta, f"model file {str(zpath)!r}")
    return meta


def check_recorded_env_config(meta: dict[str, Any], source: str) -> None:
    """``ValueError`` naming ``source`` and the key if the metadata's ``env_config`` is not a
    config the env accepts (:func:`vibrobot_env.config.make_config`, which refuses unknown
    keys and invalid values); a model that records none passes."""

    recorded = meta.get("env_config")
    if recorded is None:
        return
    if not isinstance(recorded, dict):
        raise UserInputError(f"{source}: {META_NAME} key 'env_config' must be a mapping, got {recorded!r}")
    try:
        make_config(recorded)
    except (ValueError, TypeError) as err:
        raise UserInputError(
            f"{source}: {META_NAME} key 'env_config' is not a valid env config: {err}"
        ) from None


def trained_layout(meta: dict[str, Any], source: str = "model") -> Any:
    """The observation layout (:func:`vibrobot_env.envs.data_contract.observation_layout`) of the env
    config a model was trained on (layout version 1 for a model that records no config)."""
    try:
        return observation_layout(meta.get("env_config") or None)
    except ValueError as err:
        raise UserInputError(f"{source}: its recorded env config is not valid here: {err}") from None


def check_compatible(meta: dict[str, Any], v_top: float | None = None, source: str = "model") -> Any:
    """Raise ``ValueError`` if ``meta`` records another observation layout than the one this
    library's env gives for the model's training config (:func:`trained_layout`), or, given
    ``v_top``, another velocity normalisation; returns that layout."""
    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise UserInputError(
            f"{source}: model format version {meta.get('format_version')!r}, this "
            f"library reads version {MODEL_FORMAT_VERSION}"
        )
    check_recorded_env_config(meta, source)
    problems = []
    obs = trained_layout(meta, source)
    if meta.get("obs_layout_version") != obs.version:
        problems.append(f"observation layout version {meta.get('obs_layout_version')!r} != {obs.version}")
    recorded = tuple(meta.get("obs_layout", []))
    if recorded != obs.components:
        problems.append(f"observation components {meta.get('obs_layout')!r} != {list(obs.components)}")
    if list(meta.get("obs_shape", [])) != [obs.size]:
        problems.append(f"observation shape {meta.get('obs_shape')!r} != [{obs.size}]")
    for key, ref in (("obs_low", obs.low), ("obs_high", obs.high)):
        got = meta.get(key)
        if got is None or len(got) != ref.size or not np.allclose(got, ref):
            problems.append(f"observation bounds {key} {got!r} != {ref.tolist()}")
    if list(meta.get("action_shape", [])) != [2]:
        problems.append(f"action shape {meta.get('action_shape')!r} != [2]")
    if problems:
        raise UserInputError(f"{source} was trained on another observation layout: " + "; ".join(problems))
    if v_top is not None:
        trained = float(meta.get("v_top", math.nan))
        if not (abs(trained - v_top) <= V_TOP_RTOL * abs(v_top)):
            raise UserInputError(
                f"{source} was trained with velocity normalisation v_top = {trained:.6g}, but "
                f"this env uses v_top = {v_top:.6g}: the observations would be scaled "
                "differently (was the model trained before vibrobot_env/exact_map.py existed, or "
                "for another plant?); retrain it"
            )
    return obs


def load_model(
    path: str | os.PathLike[str],
    env: Any = None,
    device: str = "cpu",
    v_top: float | None = None,
    **kwargs: Any,
):
    """Load a model saved by :func:`save_model` (its class from the metadata's
    ``algorithm``) after checking its metadata; returns ``(model, meta)``."""

    zpath = Path(path)
    if not zpath.exists() and zip_path(zpath).exists():
        zpath = zip_path(zpath)
    meta = read_metadata(zpath)
    size = check_compatible(meta, v_top, source=f"model file {str(zpath)!r}").size
    try:
        model = algorithm_class(meta.get("algorithm", "PPO")).load(zpath, env=env, device=device, **kwargs)
    except (ValueError, KeyError, RuntimeError, zipfile.BadZipFile, pickle.UnpicklingError, EOFError) as err:
        raise UserInputError(f"model file {str(zpath)!r} is corrupt or incompatible: {err}") from None
    space = model.observation_space
    space = space.spaces.get(OBS_KEY, space) if hasattr(space, "spaces") else space  # the privileged Dict
    if tuple(space.shape or ()) != (size,):
        raise UserInputError(
            f"model file {str(zpath)!r} expects observations of shape {space.shape}, not ({size},)"
        )
    return model, meta


@dataclass
class Normalization:
    """The observation normalisation of a model: ``clip((obs - mean) / sqrt(var + epsilon),
    -clip_obs, clip_obs)``, as SB3's VecNormalize applies it."""

    mean: np.ndarray
    var: np.ndarray
    clip_obs: float
    epsilon: float

    def apply(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)


def _stats(
    norm: dict[str, Any], key: str, shape: tuple[int, ...], source: str, nonneg: bool = False
) -> np.ndarray:
    try:
        value = np.asarray(norm[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise UserInputError(
            f"{source}: normalization statistics {key!r} are missing or not numbers"
        ) from None
    if value.shape != shape or not np.all(np.isfinite(value)) or (nonneg and np.any(value < 0)):
        raise UserInputError(
            f"{source}: normalization statistics {key!r} must be "
            f"{'non-negative ' if nonneg else ''}finite numbers of shape {shape}, "
            f"got {norm[key]!r}"
        )
    return value


def normalization_from_metadata(meta: dict[str, Any], source: str = "model") -> Normalization | None:
    """The observation normalisation recorded in ``meta`` (None when the model was trained
    without observation normalisation); ``ValueError`` if the record is malformed.  Reads the
    JSON metadata only, never the ``*_vecnormalize.pkl`` beside the model."""
    norm = meta.get("normalize")
    if norm is None:
        return None
    if not isinstance(norm, dict):
        raise UserInputError(f"{source}: metadata 'normalize' must be a mapping or null, got {norm!r}")
    if not norm.get("norm_obs", False):
        return None
    size = trained_layout(meta, source).size
    mean = _stats(norm, "obs_mean", (size,), source)
    var = _stats(norm, "obs_var", (size,), source, nonneg=True)
    clip = _stats(norm, "clip_obs", (), source, nonneg=True)
    eps = _stats(norm, "epsilon", (), source, nonneg=True)
    return Normalization(mean, var, float(clip), float(eps))


def privileged_normalization_from_metadata(
    meta: dict[str, Any], source: str = "model"
) -> Normalization | None:
    """The normalisation of the privileged key of a model trained on the privileged Dict
    observation (metadata ``normalize.privileged_mean`` / ``privileged_var``); None when the
    model records none (a Box observation, or no observation normalisation)."""
    norm = meta.get("normalize")
    if not isinstance(norm, dict) or not norm.get("norm_obs", False) or "privileged_mean" not in norm:
        return None
    mean = _stats(norm, "privileged_mean", (N_PRIVILEGED,), source)
    var = _stats(norm, "privileged_var", (N_PRIVILEGED,), source, nonneg=True)
    clip = _stats(norm, "clip_obs", (), source, nonneg=True)
    eps = _stats(norm, "epsilon", (), source, nonneg=True)
    return Normalization(mean, var, float(clip), float(eps))


def vecnormalize_from_metadata(meta: dict[str, Any], venv: Any, source: str = "model") -> Any:
    """A VecNormalize around ``venv`` with the statistics recorded in ``meta['normalize']``
    (to resume training; no pickle is read).  Checkpoints written before the reward statistics
    were recorded resume with fresh reward statistics (a warning says so)."""
    import warnings

    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.vec_env import VecNormalize

    norm = meta.get("normalize")
    if not isinstance(norm, dict):
        raise UserInputError(f"{source} was trained without VecNormalize")
    kw = {k: norm[k] for k in ("clip_obs", "clip_reward", "gamma", "epsilon") if k in norm}
    vn = VecNormalize(
        venv,
        training=True,
        norm_obs=bool(norm.get("norm_obs", True)),
        norm_reward=bool(norm.get("norm_reward", True)),
        **{k: float(v) for k, v in kw.items()},
    )
    size = trained_layout(meta, source).size
    obs_rms = vn.obs_rms[OBS_KEY] if isinstance(vn.obs_rms, dict) else vn.obs_rms
    obs_rms.mean = _stats(norm, "obs_mean", (size,), source)
    obs_rms.var = _stats(norm, "obs_var", (size,), source, nonneg=True)
    obs_rms.count = float(_stats(norm, "obs_count", (), source, nonneg=True))
    if isinstance(vn.obs_rms, dict) and PRIVILEGED_KEY in vn.obs_rms:
        if "privileged_mean" not in norm:
            raise UserInputError(f"{source} records no normalisation of the privileged observation")
        priv = vn.obs_rms[PRIVILEGED_KEY]
        priv.mean = _stats(norm, "privileged_mean", (N_PRIVILEGED,), source)
        priv.var = _stats(norm, "privileged_var", (N_PRIVILEGED,), source, nonneg=True)
        priv.count = float(_stats(norm, "privileged_count", (), source, nonneg=True))
    if "ret_mean" in norm:
        vn.ret_rms.mean = _stats(norm, "ret_mean", (), source)
        vn.ret_rms.var = _stats(norm, "ret_var", (), source, nonneg=True)
        vn.ret_rms.count = float(_stats(norm, "ret_count", (), source, nonneg=True))
    elif vn.norm_reward:
        warnings.warn(
            f"{source} has no reward-normalisation statistics in its metadata "
            "(saved by an older version): they restart from scratch",
            stacklevel=2,
        )
    return vn
