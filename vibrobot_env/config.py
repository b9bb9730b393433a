"""Configuration of the VibroBot environment: one :func:`default_config` plus validated overrides.

Overrides are nested dicts merged into the defaults (HighwayEnv style)::

    gym.make("vibrobot_env/VibroBot-v0", config={"periods_per_step": 2, "target": {"kind": "constant"}})

or YAML files loaded with :func:`load_config` (a path, or the name of a config shipped in
``vibrobot_env/configs/``: ``default``, ``domain_randomized``, ``one_period``; see
:func:`packaged_config_names`).  Unknown keys, wrong types and out-of-range values raise
``ValueError`` naming the full key, e.g. ``config key 'target.kind'``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from vibrobot_env.files import deep_merge, find_file, packaged_names, read_yaml
from vibrobot_env.params import VibroParams

TARGET_KINDS = ("constant", "steps", "schedule")


def default_config() -> dict[str, Any]:
    """The default configuration (a fresh copy each call).

    Keys
    ----
    plant: dimensionless parameters ``eps, alpha, beta, delta`` (default: the prototype, eq. 36),
        or ``{"physical": {"M", "m", "l", "omega", "k", "g", "delta"}}`` in SI units (eq. 5).
    periods_per_step: excitation periods ``2 pi / nu`` per control interval (int >= 1).
    phase_slew: largest speed offset of rotor 2 while it changes the phase shift
        [dimensionless rad per time unit]; speeding up is further limited by eq. (9).
    max_episode_steps: control intervals per episode before truncation.
    target: ``kind`` (constant | steps | schedule), ``range`` ([v_lo, v_hi] or null = the
        reachable range of the exact steady-state map, shrunk by ``range_margin``),
        ``n_changes`` and ``min_hold`` (steps) for the piecewise-constant kind, and
        ``reversal_probability`` (chance that a change flips the direction).
    reward: ``control_change_weight`` >= 0 on |change of action| per step.
    observation_noise: Gaussian std of the measured ``velocity`` and ``amplitude``, in the
        normalised units of the observation.
    domain_randomization: per-episode uniform ranges ``[lo, hi]`` (or null) for eps, alpha,
        beta, delta.
    render: ``width``, ``height`` [px] and ``history`` (steps shown in the strip chart).
    """
    proto = VibroParams.prototype()
    return {
        "plant": {"eps": proto.eps, "alpha": proto.alpha, "beta": proto.beta, "delta": proto.delta},
        "periods_per_step": 5,
        "phase_slew": 0.1,
        "max_episode_steps": 200,
        "target": {
            "kind": "steps",
            "range": None,
            "range_margin": 0.95,
            "n_changes": 3,
            "min_hold": 25,
            "reversal_probability": 0.5,
        },
        "reward": {"control_change_weight": 0.0},
        "observation_noise": {"velocity": 0.0, "amplitude": 0.0},
        "domain_randomization": {"eps": None, "alpha": None, "beta": None, "delta": None},
        "render": {"width": 600, "height": 400, "history": 200},
    }


_PHYSICAL_KEYS = {"M", "m", "l", "omega", "k", "g", "delta"}


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _check_override(base: dict, override: Any, prefix: str) -> None:
    """Raise ``ValueError`` naming the full key if ``override`` has a key that ``base`` lacks,
    or a scalar where ``base`` has a mapping (``plant.physical`` is the one optional key)."""
    if not isinstance(override, dict):
        raise ValueError(f"config key '{prefix or '<root>'}' must be a mapping, got {override!r}")
    for key, value in override.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if prefix == "plant" and key == "physical":
            if not isinstance(value, dict):
                raise ValueError(f"config key 'plant.physical' must be a mapping, got {value!r}")
            unknown = set(value) - _PHYSICAL_KEYS
            if unknown:
                raise ValueError(
                    f"unknown config key(s) {sorted('plant.physical.' + k for k in unknown)}; "
                    f"known: {sorted(_PHYSICAL_KEYS)}"
                )
            continue
        if key not in base:
            raise ValueError(f"unknown config key '{full}'; known at this level: {sorted(base)}")
        if isinstance(base[key], dict):
            _check_override(base[key], value, full)


def _require_number(cfg: dict, key: str, full: str, *, lo=None, hi=None, integer=False,
                    lo_open=False) -> None:
    value = cfg[key]
    if integer:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"config key '{full}' must be an integer, got {value!r}")
    elif not _is_number(value):
        raise ValueError(f"config key '{full}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"config key '{full}' must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ValueError(f"config key '{full}' = {value!r} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and value > hi:
        raise ValueError(f"config key '{full}' = {value!r} must be <= {hi}")


def _require_range(value: Any, full: str, *, positive: bool = False) -> None:
    if value is None:
        return
    if (not isinstance(value, list | tuple) or len(value) != 2
            or not all(_is_number(v) and math.isfinite(v) for v in value)):
        raise ValueError(f"config key '{full}' must be null or [lo, hi] of finite numbers, "
                         f"got {value!r}")
    if value[0] > value[1]:
        raise ValueError(f"config key '{full}' = {list(value)!r} must have lo <= hi")
    if positive and value[0] <= 0.0:
        raise ValueError(f"config key '{full}' = {list(value)!r} must be positive")


def plant_params(config: dict[str, Any]) -> VibroParams:
    """The nominal :class:`VibroParams` of a (validated) config."""
    plant = config["plant"]
    try:
        if "physical" in plant:
            return VibroParams.from_physical(**plant["physical"])
        return VibroParams(plant["eps"], plant["alpha"], plant["beta"], plant["delta"])
    except (TypeError, ValueError) as err:
        raise ValueError(f"config key 'plant': {err}") from None


def make_config(overrides: dict[str, Any] | str | os.PathLike[str] | None = None
                ) -> dict[str, Any]:
    """Merge ``overrides`` into :func:`default_config` and validate the result.

    ``overrides`` is a mapping, or a YAML env config given by its path or packaged name
    (:func:`load_overrides`), e.g. ``"domain_randomized"``, so that tools that pass env
    arguments as strings (rl-baselines3-zoo's ``env_kwargs``) can name a config file.
    """
    if isinstance(overrides, str | os.PathLike):
        overrides = load_overrides(overrides)
    elif overrides is not None and not isinstance(overrides, dict):
        raise ValueError("config must be a mapping, a YAML file path or a packaged config name, "
                         f"got {type(overrides).__name__} {overrides!r}")
    cfg = default_config()
    if overrides:
        _check_override(cfg, overrides, "")
        cfg = deep_merge(cfg, overrides)
    validate_config(cfg)
    return cfg


def validate_config(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the first offending key of a merged config."""
    plant_params(cfg)
    _require_number(cfg, "periods_per_step", "periods_per_step", lo=1, integer=True)
    _require_number(cfg, "phase_slew", "phase_slew", lo=0.0, lo_open=True, hi=1.0)
    _require_number(cfg, "max_episode_steps", "max_episode_steps", lo=1, integer=True)
    tgt = cfg["target"]
    if tgt["kind"] not in TARGET_KINDS:
        raise ValueError(f"config key 'target.kind' = {tgt['kind']!r} must be one of {TARGET_KINDS}")
    _require_range(tgt["range"], "target.range")
    _require_number(tgt, "range_margin", "target.range_margin", lo=0.0, lo_open=True, hi=1.0)
    _require_number(tgt, "n_changes", "target.n_changes", lo=0, integer=True)
    _require_number(tgt, "min_hold", "target.min_hold", lo=1, integer=True)
    _require_number(tgt, "reversal_probability", "target.reversal_probability", lo=0.0, hi=1.0)
    _require_number(cfg["reward"], "control_change_weight", "reward.control_change_weight",
                    lo=0.0)
    for key in ("velocity", "amplitude"):
        _require_number(cfg["observation_noise"], key, f"observation_noise.{key}", lo=0.0)
    for key, value in cfg["domain_randomization"].items():
        _require_range(value, f"domain_randomization.{key}", positive=True)
    for key in ("width", "height", "history"):
        _require_number(cfg["render"], key, f"render.{key}", lo=16 if key != "history" else 2,
                        integer=True)


def packaged_config_names() -> list[str]:
    """Names of the env configs shipped in ``vibrobot_env/configs/``."""
    return packaged_names("vibrobot_env", "configs")


def config_file(ref: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None
                ) -> Path:
    """The env config file ``ref`` names: a path (relative to ``base_dir``, default the
    working directory) or the name of a packaged config (``"domain_randomized"``)."""
    return find_file(ref, "vibrobot_env", "configs", base_dir)


def load_config(path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None
                ) -> dict[str, Any]:
    """Load a YAML env config (a mapping of overrides, optionally under a top-level ``env:``):
    a file path (relative to ``base_dir``) or a packaged name (:func:`config_file`)."""
    return make_config(load_overrides(path, base_dir))


def load_overrides(path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None
                   ) -> dict[str, Any]:
    """The overrides of a YAML env config (validated, but not merged into the defaults)."""
    path = config_file(path, base_dir)
    data = read_yaml(path, "config file") or {}
    if not isinstance(data, dict):
        raise ValueError(f"config file {str(path)!r} must hold a mapping, got {type(data).__name__}")
    if "env" in data:
        data = data["env"] or {}
    try:
        make_config(data)
    except ValueError as err:
        raise ValueError(f"config file {str(path)!r}: {err}") from None
    return data
