"""rl-baselines3-zoo hyperparameter files for the SB3 algorithms on VibroBot-v1.

Design notes and rationale: docs/agents_design.md, section ``agents/rl/hyperparams.py``.
"""

from __future__ import annotations

import inspect
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.rl.algorithms import ALGORITHMS, algorithm, algorithm_class
from vibrobot_env.config import make_config
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import CONFIGS_PACKAGE, find_file, read_yaml
from vibrobot_env.registration import ENV_ID

__all__ = [
    "UNSUPPORTED_ZOO_KEYS",
    "ZOO_KEYS",
    "Hyperparams",
    "algorithm_of_file",
    "env_config_of",
    "load_hyperparams",
    "packaged_folder",
    "parse_hyperparams",
    "parse_vec_env_wrappers",
    "policy_argument",
    "resolve_algorithm",
]

#: Keys of a zoo hyperparameter entry that are not constructor arguments of the algorithm.
ZOO_KEYS = ("n_envs", "n_timesteps", "policy", "normalize", "env_kwargs", "policy_kwargs", "vec_env_wrapper")
#: Zoo keys that exist but are not supported here (raise instead of being ignored).
UNSUPPORTED_ZOO_KEYS = ("env_wrapper", "frame_stack", "callback", "eval_env_kwargs")


def _eval_expr(text: str, what: str) -> Any:
    # deferred: torch (train extra) is optional
    import torch
    from torch import nn

    try:
        return eval(
            text,
            {"__builtins__": {}},
            {"dict": dict, "nn": nn, "th": torch, "True": True, "False": False, "None": None},
        )
    except Exception as err:
        raise UserInputError(f"hyperparameter {what} = {text!r} is not a valid expression: {err}") from None


def _schedule(value: Any, what: str) -> Any:
    if isinstance(value, str):
        if value.startswith("lin_"):
            try:
                start = float(value[4:])
            except ValueError:
                raise UserInputError(f"hyperparameter {what} = {value!r}: expected lin_<float>") from None

            def linear(progress_remaining: float) -> float:
                return progress_remaining * start

            linear.__name__ = f"linear_{start:g}"
            return linear
        try:
            return float(value)
        except ValueError:
            raise UserInputError(
                f"hyperparameter {what} = {value!r}: expected a number or lin_<float>"
            ) from None
    return value


def env_config_of(env_kwargs: Any) -> dict[str, Any]:
    """The env config that ``gym.make(ENV_ID, **env_kwargs)`` builds (as rl-zoo calls it):
    ``env_kwargs`` may only hold ``config`` (a mapping, a YAML path relative to the working
    directory, or a packaged config name; :func:`vibrobot_env.config.make_config`)."""
    kw = {} if env_kwargs is None else env_kwargs
    if not isinstance(kw, dict):
        raise UserInputError(f"hyperparameter env_kwargs must be a mapping, got {kw!r}")
    if "config_file" in kw:
        ref = kw["config_file"]
        fix = (
            f"config: {ref}"
            if not kw.get("config")
            else f"config: <the content of {ref}, merged with the config mapping>"
        )
        raise UserInputError(
            "hyperparameter env_kwargs.config_file is no longer read: rl-zoo passes env_kwargs "
            "to gym.make unchanged and the env has no config_file argument; the env's config "
            "takes a mapping, a YAML path or a packaged config name, so write env_kwargs: "
            f"{{{fix}}}"
        )
    unknown = sorted(set(kw) - {"config"})
    if unknown:
        raise UserInputError(
            f"hyperparameter env_kwargs may only hold 'config' (the env config), got {unknown}"
        )
    return make_config(kw.get("config"))


@dataclass
class Hyperparams:
    """A parsed zoo entry; ``algo_kwargs`` go to the constructor of ``algo``
    (:mod:`agents.rl.algorithms`)."""

    n_envs: int
    n_timesteps: int
    policy: str
    normalize: dict[str, Any] | None
    env_config: dict[str, Any]
    algo_kwargs: dict[str, Any]
    raw: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    algo: str = "ppo"
    #: ``vec_env_wrapper`` of the zoo: (class, keyword arguments), innermost first, applied
    #: to the training and evaluation envs inside VecNormalize.
    vec_env_wrappers: list[tuple[type, dict[str, Any]]] = field(default_factory=list)


def parse_vec_env_wrappers(value: Any) -> list[tuple[type, dict[str, Any]]]:
    """rl-zoo's ``vec_env_wrapper``: a dotted class name, ``{name: kwargs}`` or a list of
    those, each an SB3 ``VecEnvWrapper`` subclass (imported, as the zoo does: a hyperparameter
    file is code).  ``ValueError`` names the entry that is not."""
    if value is None or value == []:
        return []
    import importlib

    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.vec_env import VecEnvWrapper

    items = value if isinstance(value, list) else [value]
    out = []
    for item in items:
        if isinstance(item, dict) and len(item) == 1:
            name, kwargs = next(iter(item.items()))
            kwargs = {} if kwargs is None else kwargs
        else:
            name, kwargs = item, {}
        if not isinstance(name, str) or "." not in name or not isinstance(kwargs, dict):
            raise UserInputError(
                f"hyperparameter vec_env_wrapper entry {item!r}: expected 'module.Class' or "
                "{'module.Class': {keyword: value}}"
            )
        module, _, attr = name.rpartition(".")
        try:
            cls = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise UserInputError(
                f"hyperparameter vec_env_wrapper {name!r} cannot be imported: {err}"
            ) from None
        if not (isinstance(cls, type) and issubclass(cls, VecEnvWrapper)):
            raise UserInputError(f"hyperparameter vec_env_wrapper {name!r} is not an SB3 VecEnvWrapper class")
        out.append((cls, dict(kwargs)))
    return out


def policy_argument(policy: str) -> Any:
    """What the algorithm's constructor takes for the entry's ``policy``: an SB3 alias
    (``MlpPolicy``, ``MultiInputPolicy``) as it is, or a dotted class path (e.g.
    ``agents.rl.asymmetric.AsymmetricActorCriticPolicy``) imported (a hyperparameter file is
    code, as for ``vec_env_wrapper``); ``UserInputError`` naming a path that is not an SB3
    policy class."""
    if "." not in policy:
        return policy
    import importlib

    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.policies import BasePolicy

    module, _, attr = policy.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as err:
        raise UserInputError(f"hyperparameter policy {policy!r} cannot be imported: {err}") from None
    if not (isinstance(cls, type) and issubclass(cls, BasePolicy)):
        raise UserInputError(f"hyperparameter policy {policy!r} is not an SB3 policy class")
    return cls


def algorithm_of_file(path: str | os.PathLike[str]) -> str:
    """The algorithm a hyperparameter file is for when none is named: its folder's name if
    that is an algorithm's (``configs/sac/x.yaml`` -> ``sac``), else ``ppo``."""
    folder = Path(path).parent.name.lower()
    return folder if folder in ALGORITHMS else "ppo"


def packaged_folder(algo: str | None) -> str:
    """The folder of the shipped configs (``configs/``) where a packaged file name is looked
    up: ``<algo>`` (PPO's when no algorithm is named)."""
    return algorithm("ppo" if algo is None else algo).name


def resolve_algorithm(algo: str | None, path: str | os.PathLike[str]) -> str:
    """The algorithm of the file at ``path``: ``algo`` (checked) if named, else
    :func:`algorithm_of_file`."""
    return algorithm(algorithm_of_file(path) if algo is None else algo).name


def load_hyperparams(
    path: str | os.PathLike[str],
    env_id: str = ENV_ID,
    env_config: dict[str, Any] | None = None,
    algo: str | None = None,
) -> Hyperparams:
    """Read a zoo-style YAML file and parse the entry for ``env_id``.  ``path`` is a file
    path or the name of a file shipped in ``configs/<algo>/`` (for PPO ``vibrobot``,
    ``vibrobot_memory``, ``vibrobot_residual``, ``vibrobot_large``, ``vibrobot_memory_large``,
    ``vibrobot_no_penalty``, ``vibrobot_history``, ``vibrobot_asymmetric``,
    ``vibrobot_privileged``; for SAC and for recurrent PPO, ``ppo_lstm``, ``vibrobot``).

    ``algo`` names the algorithm (default: :func:`algorithm_of_file`, PPO for a name).
    ``env_config`` (already-merged overrides, e.g. from ``--env-config``) replaces the file's
    ``env_kwargs``.
    """
    path = find_file(path, CONFIGS_PACKAGE, packaged_folder(algo))
    data = read_yaml(path, "hyperparameter file")
    if not isinstance(data, dict) or env_id not in data:
        keys = list(data) if isinstance(data, dict) else []
        raise UserInputError(f"hyperparameter file {str(path)!r} has no entry {env_id!r} (found {keys})")
    chosen = resolve_algorithm(algo, path)
    return parse_hyperparams(data[env_id], env_config=env_config, source=str(path), algo=chosen)


def check_keys(entry: Any, cls: type) -> None:
    """``UserInputError`` for an entry that is not a mapping or has a key that neither the zoo
    nor ``cls`` (the SB3 algorithm) takes, naming the key and what is accepted."""
    if not isinstance(entry, dict):
        raise UserInputError(f"hyperparameter entry must be a mapping, got {entry!r}")
    bad = [k for k in entry if k in UNSUPPORTED_ZOO_KEYS]
    if bad:
        raise UserInputError(f"hyperparameter key(s) {bad} are not supported by vibrobot train")
    if "normalize_kwargs" in entry:
        raise UserInputError(
            "hyperparameter key 'normalize_kwargs' is not an rl-zoo key (the zoo "
            f"would pass it to {cls.__name__}); give the VecNormalize arguments in normalize, "
            'e.g. normalize: "dict(norm_obs=True, norm_reward=False)"'
        )
    allowed = set(inspect.signature(cls.__init__).parameters) - {
        "self",
        "env",
        "policy",
        "tensorboard_log",
        "verbose",
        "device",
        "seed",
        "_init_setup_model",
    }
    unknown = [k for k in entry if k not in ZOO_KEYS and k not in allowed]
    if unknown:
        raise UserInputError(
            f"unknown hyperparameter key(s) {unknown}; {cls.__name__} accepts "
            f"{sorted(allowed)} plus the zoo keys {list(ZOO_KEYS)}"
        )


def normalize_kwargs(norm: Any) -> dict[str, Any] | None:
    """The zoo's ``normalize`` (bool, mapping or its Python expression) as VecNormalize's
    keyword arguments, or None for no normalisation."""
    if isinstance(norm, str):
        norm = _eval_expr(norm, "normalize")
    if norm is True:
        norm = {}
    elif norm is False or norm is None:
        norm = None
    elif not isinstance(norm, dict):
        raise UserInputError(f"hyperparameter normalize must be a bool or a mapping, got {norm!r}")
    if norm is not None:
        norm = {"norm_obs": True, "norm_reward": True, **norm}
    return norm


def algorithm_kwargs(entry: dict[str, Any], spec: Any) -> dict[str, Any]:
    """The entry's keyword arguments of the algorithm: schedules and integers parsed, a
    ``train_freq`` list as a tuple, ``policy_kwargs`` evaluated."""
    algo_kwargs = {k: v for k, v in entry.items() if k not in ZOO_KEYS}
    for key in spec.schedules:
        if key in algo_kwargs:
            algo_kwargs[key] = _schedule(algo_kwargs[key], key)
    for key in spec.integers:
        if key in algo_kwargs:
            try:
                algo_kwargs[key] = int(float(algo_kwargs[key]))
            except (TypeError, ValueError):
                raise UserInputError(
                    f"hyperparameter {key} must be a number, got {algo_kwargs[key]!r}"
                ) from None
    if isinstance(algo_kwargs.get("train_freq"), list):  # zoo: [n, "step"] (YAML has no tuples)
        algo_kwargs["train_freq"] = tuple(algo_kwargs["train_freq"])
    pk = entry.get("policy_kwargs")
    if isinstance(pk, str):
        pk = _eval_expr(pk, "policy_kwargs")
    if pk is not None:
        if not isinstance(pk, dict):
            raise UserInputError(f"hyperparameter policy_kwargs must be a mapping, got {pk!r}")
        algo_kwargs["policy_kwargs"] = pk
    return algo_kwargs


def parse_hyperparams(
    entry: dict[str, Any],
    base_dir: str | os.PathLike[str] = ".",
    env_config: dict[str, Any] | None = None,
    source: str = "",
    algo: str = "ppo",
) -> Hyperparams:
    """Parse one zoo entry for the algorithm ``algo`` (docs/agents_design.md).
    ``base_dir`` is unused: paths in ``env_kwargs.config`` are relative to the working
    directory, as in ``gym.make`` and rl-zoo (the argument is kept for callers that pass it)."""
    spec = algorithm(algo)
    cls = algorithm_class(spec.name)
    check_keys(entry, cls)
    try:
        n_envs = int(entry.get("n_envs", 1))
        n_timesteps = int(float(entry.get("n_timesteps", 1e6)))
    except (TypeError, ValueError):
        raise UserInputError("hyperparameters n_envs and n_timesteps must be numbers") from None
    if n_envs < 1 or n_timesteps < 1:
        raise UserInputError(f"n_envs and n_timesteps must be >= 1, got {n_envs}, {n_timesteps}")
    norm = normalize_kwargs(entry.get("normalize", False))
    if env_config is None:
        env_config = env_config_of(entry.get("env_kwargs"))
    else:
        env_config = make_config(env_config)
    algo_kwargs = algorithm_kwargs(entry, spec)
    policy_argument(str(entry.get("policy", "MlpPolicy")))  # a class path must import
    return Hyperparams(
        n_envs=n_envs,
        n_timesteps=n_timesteps,
        policy=str(entry.get("policy", "MlpPolicy")),
        normalize=norm,
        env_config=env_config,
        algo_kwargs=algo_kwargs,
        raw=dict(entry),
        source=source,
        algo=spec.name,
        vec_env_wrappers=parse_vec_env_wrappers(entry.get("vec_env_wrapper")),
    )
