"""Configuration of the VibroBot environment: one :func:`default_config` plus validated overrides.

Overrides are nested dicts merged into the defaults (HighwayEnv style)::

    gym.make("vibrobot_env/VibroBot-v0", config={"periods_per_step": 2, "target": {"kind": "constant"}})

or YAML files loaded with :func:`load_config` (a path, or the name of a config shipped in
``configs/env/``: ``default``, ``domain_randomized``, ``one_period``; see
:func:`packaged_config_names`).  Unknown keys, wrong types and out-of-range values raise
``ValueError`` naming the full key, e.g. ``config key 'target.kind'``.
"""

from __future__ import annotations

import math
import numbers
import os
from pathlib import Path
from typing import Any

from vibrobot_env.errors import UserInputError
from vibrobot_env.files import CONFIGS_PACKAGE, deep_merge, find_file, packaged_names, read_yaml
from vibrobot_env.params import VibroParams

TARGET_KINDS = ("constant", "steps", "schedule")
#: Env versions: 0 is the first build (no envelope), 1 has the physical envelope.
ENV_VERSIONS = (0, 1)
#: The prototype's spring, eq. (36) and docs/physical_envelope.md: rest length and the end of
#: its linear range in extension, in metres (25 rotor arms l = 0.03 m each).
PROTOTYPE_REST_LENGTH_M = 0.75
PROTOTYPE_MAX_STRETCH_M = 0.75
#: Upper bounds that keep a config from asking for absurd allocations (targets are stored per
#: step, and a step integrates this many periods in one call).
MAX_EPISODE_STEPS = 100_000
MAX_PERIODS_PER_STEP = 1_000
#: Defaults of the error-integral observation (config key ``observation.error_integral``):
#: off; when enabled, ``I_k = clip(I_{k-1} + gain * e_k, -limit, limit)`` per control step,
#: ``e_k`` the observed ``tracking_error`` (see the env docstring).
ERROR_INTEGRAL_DEFAULTS = {"enabled": False, "gain": 0.1, "limit": 1.0}
#: Defaults of the observation history (``observation.history``): off; when enabled, the
#: last ``length`` observations and actions are appended (:mod:`vibrobot_env.envs.options`).
HISTORY_DEFAULTS = {"enabled": False, "length": 4}
MAX_HISTORY_LENGTH = 64
#: Defaults of the privileged observation (``observation.privileged``): off.
PRIVILEGED_DEFAULTS = {"enabled": False}
#: Defaults of the target-age observation (``observation.target_age``): off; when enabled, the
#: intervals the shown target has stayed the same, capped at ``limit``
#: (:mod:`vibrobot_env.envs.options`).
TARGET_AGE_DEFAULTS = {"enabled": False, "limit": 32}
MAX_TARGET_AGE_LIMIT = 10_000
#: Action modes (``action.mode``): ``controls`` (phase command and direction, the default)
#: or ``velocity`` (a velocity command the nominal exact map turns into controls).
ACTION_MODES = ("controls", "velocity")
#: Keys a config may set that the defaults leave out (so that a config without them, and
#: the model files and run settings that record it, stay what they were): their defaults.
OPTIONAL_KEYS = {
    "observation.history": HISTORY_DEFAULTS,
    "observation.privileged": PRIVILEGED_DEFAULTS,
    "observation.target_age": TARGET_AGE_DEFAULTS,
    "action": {"mode": "controls"},
}


def default_config(version: int = 1) -> dict[str, Any]:
    """The default configuration of env version ``version`` (a fresh copy each call).

    Keys
    ----
    version: the env version the config belongs to (0: VibroBot-v0, 1: VibroBot-v1).
    plant: dimensionless parameters ``eps, alpha, beta, delta`` (default: the prototype, eq. 36),
        or ``{"physical": {"M", "m", "l", "omega", "k", "g", "delta"}}`` in SI units (eq. 5),
        with, in v1, optionally the spring's ``rest_length`` and ``max_stretch`` [m].
    envelope (v1): the spring envelope in units of the rotor arm l: the bodies collide when the
        deflection ``x2 - x1`` reaches ``-rest_length`` and the spring leaves its linear range
        when it reaches ``+max_stretch`` (default 25 l = 0.75 m each; null: no limit).
    periods_per_step: excitation periods ``2 pi / nu`` per control interval (int in
        [1, MAX_PERIODS_PER_STEP]).
    phase_slew: largest speed offset of rotor 2 while it changes the phase shift
        [dimensionless rad per time unit]; speeding up is further limited by eq. (9).
    max_episode_steps: control intervals per episode of the batch engine, the native vector
        env and the SB3 adapter (in v1 the single env's episode length is the ``TimeLimit`` of
        ``gym.make``); int in [1, MAX_EPISODE_STEPS].
    target: ``kind`` (constant | steps | schedule), ``range`` ([v_lo, v_hi] or null = the
        reachable range of the exact steady-state map, shrunk by ``range_margin``),
        ``reversal_probability`` (chance that a change flips the direction) and the holds of
        the piecewise-constant kind: v0 ``n_changes`` and ``min_hold`` (steps) spread over
        the episode; v1 ``min_hold`` and ``max_hold``: each hold lasts a uniform whole number
        of steps in [min_hold, max_hold], for as long as the episode lasts.
    reward: ``control_change_weight`` >= 0 on |change of action| per step; v1 also
        ``terminal_penalty`` > 0 (see the env docstring).
    observation_noise: Gaussian std of the measured ``velocity`` and ``amplitude``, in the
        normalised units of the observation.
    observation: ``error_integral``: ``enabled`` (bool, default false) appends the component
        ``error_integral`` to the observation (layout version 2,
        :func:`vibrobot_env.envs.data_contract.observation_layout`), ``I_k = clip(I_{k-1} + gain e_k,
        -limit, limit)`` with ``e_k`` the observed ``tracking_error`` and ``I = 0`` at reset;
        ``gain`` > 0 (default 0.1) and ``limit`` > 0 (default 1.0).  It changes nothing else.
        Optional keys, absent from the defaults (a config without them stays what it was):
        ``history``: ``enabled`` (default false) appends the last ``length`` (int in [1, 64],
        default 4) observations and actions; ``privileged``: ``enabled`` (default false)
        makes the observation a Dict with the key ``privileged`` (true plant parameters and
        state: not deployable); ``target_age``: ``enabled`` (default false) appends how many
        intervals the shown target has stayed the same, capped at ``limit`` (int in [1,
        10000], default 32).  All three are in :mod:`vibrobot_env.envs.options`.
    action (optional key): ``mode``: ``controls`` (default: phase command and direction) or ``velocity`` (one
        velocity command / v_top, turned into controls by the nominal exact map).
    domain_randomization: per-episode uniform ranges ``[lo, hi]`` (or null) for eps, alpha,
        beta, delta.
    render: ``width``, ``height`` [px] and ``history`` (steps shown in the strip chart).
    """
    if version not in ENV_VERSIONS:
        raise UserInputError(f"env version must be one of {ENV_VERSIONS}, got {version!r}")
    proto = VibroParams.prototype()
    cfg: dict[str, Any] = {
        "version": version,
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
        "observation": {"error_integral": dict(ERROR_INTEGRAL_DEFAULTS)},
        "domain_randomization": {"eps": None, "alpha": None, "beta": None, "delta": None},
        "render": {"width": 600, "height": 400, "history": 200},
    }
    if version >= 1:
        arm = 0.03  # the prototype's l [m]
        cfg["envelope"] = {
            "rest_length": PROTOTYPE_REST_LENGTH_M / arm,
            "max_stretch": PROTOTYPE_MAX_STRETCH_M / arm,
        }
        del cfg["target"]["n_changes"]
        cfg["target"]["max_hold"] = 75
        cfg["reward"]["terminal_penalty"] = 1.0
    return cfg


_PHYSICAL_KEYS = {"M", "m", "l", "omega", "k", "g", "delta"}
_SPRING_KEYS = {"rest_length", "max_stretch"}
_DIMENSIONLESS_PLANT_KEYS = {"eps", "alpha", "beta", "delta"}


def is_real_number(value: Any) -> bool:
    """A real number of any numeric type (Python or numpy); not a bool, not a string."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def _check_override(base: dict, override: Any, prefix: str, version: int) -> None:
    """Raise ``ValueError`` naming the full key if ``override`` has a key that ``base`` lacks,
    or a scalar where ``base`` has a mapping (``plant.physical`` is the one optional key)."""
    if not isinstance(override, dict):
        raise UserInputError(f"config key '{prefix or '<root>'}' must be a mapping, got {override!r}")
    for key, value in override.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if prefix == "plant" and key == "physical":
            if not isinstance(value, dict):
                raise UserInputError(f"config key 'plant.physical' must be a mapping, got {value!r}")
            known = _PHYSICAL_KEYS | (_SPRING_KEYS if version >= 1 else set())
            unknown = set(value) - known
            if unknown:
                raise UserInputError(
                    f"unknown config key(s) {sorted('plant.physical.' + k for k in unknown)}; "
                    f"known: {sorted(known)}"
                )
            mixed = sorted(set(override) & _DIMENSIONLESS_PLANT_KEYS)
            if mixed:
                raise UserInputError(
                    f"config key 'plant.physical' cannot be combined with explicit "
                    f"{', '.join('plant.' + k for k in mixed)}: give the plant either in SI "
                    "units or dimensionless, not both"
                )
            continue
        if key not in base and full in OPTIONAL_KEYS:
            _check_override(OPTIONAL_KEYS[full], value, full, version)
            continue
        if key not in base:
            known = sorted(
                {*base, *(k.rpartition(".")[2] for k in OPTIONAL_KEYS if k.rpartition(".")[0] == prefix)}
            )
            raise UserInputError(f"unknown config key '{full}'; known at this level: {known}")
        if isinstance(base[key], dict):
            _check_override(base[key], value, full, version)


def _require_number(
    cfg: dict, key: str, full: str, *, lo=None, hi=None, integer=False, lo_open=False
) -> None:
    value = cfg[key]
    if integer:
        if not (is_real_number(value) and isinstance(value, numbers.Integral)):
            raise UserInputError(f"config key '{full}' must be an integer, got {value!r}")
    elif not is_real_number(value):
        raise UserInputError(f"config key '{full}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise UserInputError(f"config key '{full}' must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise UserInputError(f"config key '{full}' = {value!r} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and value > hi:
        raise UserInputError(f"config key '{full}' = {value!r} must be <= {hi}")


def _require_range(value: Any, full: str, *, positive: bool = False) -> None:
    if value is None:
        return
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(is_real_number(v) and math.isfinite(v) for v in value)
    ):
        raise UserInputError(f"config key '{full}' must be null or [lo, hi] of finite numbers, got {value!r}")
    if value[0] > value[1]:
        raise UserInputError(f"config key '{full}' = {list(value)!r} must have lo <= hi")
    if positive and value[0] <= 0.0:
        raise UserInputError(f"config key '{full}' = {list(value)!r} must be positive")


def plant_params(config: dict[str, Any]) -> VibroParams:
    """The nominal :class:`VibroParams` of a (validated) config."""
    plant = config["plant"]
    try:
        if "physical" in plant:
            physical = {k: v for k, v in plant["physical"].items() if k in _PHYSICAL_KEYS}
            for key, value in physical.items():
                if not is_real_number(value):
                    raise UserInputError(f"{key} must be a number, got {value!r}")
            return VibroParams.from_physical(**physical)
        for key in ("eps", "alpha", "beta", "delta"):
            if not is_real_number(plant[key]):
                raise UserInputError(f"{key} must be a number, got {plant[key]!r}")
        return VibroParams(plant["eps"], plant["alpha"], plant["beta"], plant["delta"])
    except (TypeError, ValueError) as err:
        raise UserInputError(f"config key 'plant': {err}") from None


def make_config(
    overrides: dict[str, Any] | str | os.PathLike[str] | None = None, version: int | None = None
) -> dict[str, Any]:
    """Merge ``overrides`` into :func:`default_config` and validate the result.

    ``overrides`` is a mapping, or a YAML env config given by its path or packaged name
    (:func:`load_overrides`), e.g. ``"domain_randomized"``, so that tools that pass env
    arguments as strings (rl-baselines3-zoo's ``env_kwargs``) can name a config file.
    The env version is ``version`` if given (an env passes its own), else the overrides'
    ``version`` key, else 1; the two must agree.  A ``plant.physical`` plant is resolved:
    ``plant.eps ... delta`` (and, in v1, the envelope from the spring's lengths in metres)
    show the values the env uses.
    """
    overrides = as_overrides(overrides, version)
    asked = overrides.get("version")
    if asked is not None and version is not None and asked != version:
        raise UserInputError(
            f"config key 'version' = {asked!r} does not match the env's version "
            f"{version} (VibroBot-v{version})"
        )
    env_version = version if version is not None else (1 if asked is None else asked)
    if env_version not in ENV_VERSIONS:
        raise UserInputError(f"config key 'version' = {env_version!r} must be one of {ENV_VERSIONS}")
    cfg = default_config(env_version)
    if overrides:
        _check_override(cfg, overrides, "", env_version)
        cfg = deep_merge(cfg, overrides)
    _resolve_physical(cfg, overrides)
    for full, defaults in OPTIONAL_KEYS.items():  # an optional key that is set shows all its values
        parent, _, key = full.rpartition(".")
        node = cfg[parent] if parent else cfg
        if isinstance(node.get(key), dict):
            node[key] = {**defaults, **node[key]}
    validate_config(cfg)
    return cfg


def as_overrides(
    config: dict[str, Any] | str | os.PathLike[str] | None, version: int | None = None
) -> dict[str, Any]:
    """The overrides a ``config`` argument stands for: the mapping itself, or the overrides of
    the YAML file or packaged config it names (:func:`load_overrides`); None is no overrides."""
    if isinstance(config, str | os.PathLike):
        return load_overrides(config, version=version)
    if config is not None and not isinstance(config, dict):
        raise UserInputError(
            "config must be a mapping, a YAML file path or a packaged config name, "
            f"got {type(config).__name__} {config!r}"
        )
    return config or {}


def _resolve_physical(cfg: dict[str, Any], overrides: dict[str, Any]) -> None:
    """Write the dimensionless values a ``plant.physical`` plant stands for into the config."""
    physical = cfg["plant"].get("physical")
    if physical is None:
        return
    prm = plant_params(cfg)
    cfg["plant"].update(eps=prm.eps, alpha=prm.alpha, beta=prm.beta, delta=prm.delta)
    spring = {k: physical[k] for k in _SPRING_KEYS if k in physical}
    if not spring:
        return
    explicit = sorted(set(overrides.get("envelope", {})) & set(spring))
    if explicit:
        raise UserInputError(
            f"config key 'plant.physical.{explicit[0]}' [m] cannot be combined with "
            f"'envelope.{explicit[0]}' [units of l]: give the spring in one of them"
        )
    arm = physical.get("l")
    if not is_real_number(arm) or arm <= 0:
        raise UserInputError(
            "config key 'plant.physical.l' is needed to convert the spring's "
            f"lengths to units of l, got {arm!r}"
        )
    for key, metres in spring.items():
        if metres is not None:
            if not is_real_number(metres) or not math.isfinite(metres) or metres <= 0:
                raise UserInputError(
                    f"config key 'plant.physical.{key}' must be a positive number "
                    f"of metres or null, got {metres!r}"
                )
            metres = float(metres) / float(arm)
        cfg["envelope"][key] = metres


def validate_config(cfg: dict[str, Any]) -> None:
    """Raise ``ValueError`` naming the first offending key of a merged config."""
    plant_params(cfg)
    _require_number(cfg, "periods_per_step", "periods_per_step", lo=1, integer=True, hi=MAX_PERIODS_PER_STEP)
    _require_number(cfg, "phase_slew", "phase_slew", lo=0.0, lo_open=True, hi=1.0)
    _require_number(cfg, "max_episode_steps", "max_episode_steps", lo=1, integer=True, hi=MAX_EPISODE_STEPS)
    tgt = cfg["target"]
    if tgt["kind"] not in TARGET_KINDS:
        raise UserInputError(f"config key 'target.kind' = {tgt['kind']!r} must be one of {TARGET_KINDS}")
    _require_range(tgt["range"], "target.range")
    _require_number(tgt, "range_margin", "target.range_margin", lo=0.0, lo_open=True, hi=1.0)
    if "n_changes" in tgt:
        _require_number(tgt, "n_changes", "target.n_changes", lo=0, integer=True)
    _require_number(tgt, "min_hold", "target.min_hold", lo=1, integer=True)
    if "max_hold" in tgt:
        _require_number(tgt, "max_hold", "target.max_hold", lo=tgt["min_hold"], integer=True)
    _require_number(tgt, "reversal_probability", "target.reversal_probability", lo=0.0, hi=1.0)
    _require_number(cfg["reward"], "control_change_weight", "reward.control_change_weight", lo=0.0)
    if "terminal_penalty" in cfg["reward"]:
        _require_number(cfg["reward"], "terminal_penalty", "reward.terminal_penalty", lo=0.0, lo_open=True)
    for key, value in cfg.get("envelope", {}).items():
        if value is not None:
            _require_number(cfg["envelope"], key, f"envelope.{key}", lo=0.0, lo_open=True)
    for key in ("velocity", "amplitude"):
        _require_number(cfg["observation_noise"], key, f"observation_noise.{key}", lo=0.0)
    _check_error_integral(cfg["observation"]["error_integral"])
    for name in ("history", "privileged", "target_age", "action"):
        config_option(cfg, name)  # the optional keys, if set (completed with their defaults)
    for key, value in cfg["domain_randomization"].items():
        _require_range(value, f"domain_randomization.{key}", positive=True)
    for key in ("width", "height", "history"):
        _require_number(cfg["render"], key, f"render.{key}", lo=16 if key != "history" else 2, integer=True)


def _check_enabled(option: dict[str, Any], prefix: str) -> None:
    enabled = option["enabled"]
    if not isinstance(enabled, bool):
        raise UserInputError(f"config key '{prefix}.enabled' must be true or false, got {enabled!r}")


def _check_action_mode(mode: Any) -> None:
    if not isinstance(mode, str) or mode not in ACTION_MODES:
        raise UserInputError(f"config key 'action.mode' = {mode!r} must be one of {ACTION_MODES}")


def _check_history(option: dict[str, Any]) -> None:
    _check_enabled(option, "observation.history")
    _require_number(option, "length", "observation.history.length", lo=1, hi=MAX_HISTORY_LENGTH, integer=True)


def _check_target_age(option: dict[str, Any]) -> None:
    _check_enabled(option, "observation.target_age")
    _require_number(
        option, "limit", "observation.target_age.limit", lo=1, hi=MAX_TARGET_AGE_LIMIT, integer=True
    )


def _check_error_integral(option: dict[str, Any]) -> None:
    """Validate a (complete) ``observation.error_integral`` mapping."""
    prefix = "observation.error_integral"
    _check_enabled(option, prefix)
    _require_number(option, "gain", f"{prefix}.gain", lo=0.0, lo_open=True)
    _require_number(option, "limit", f"{prefix}.limit", lo=0.0, lo_open=True)


def error_integral_option(
    config: dict[str, Any] | str | os.PathLike[str] | bool | None = None,
) -> dict[str, float] | None:
    """The error-integral observation a config asks for: ``{"gain": g, "limit": L}`` (floats),
    or None when it is off.

    ``config`` is an env config (merged, or a mapping of overrides, a YAML path or a packaged
    name, as :func:`make_config` takes) or a bool (on with the defaults / off).  Only
    ``observation.error_integral`` is read, completed with :data:`ERROR_INTEGRAL_DEFAULTS`
    and validated (``ValueError`` naming the key and the value).
    """
    if isinstance(config, bool):
        option = config_option({"observation": {"error_integral": {"enabled": config}}}, "error_integral")
    else:
        option = config_option(config, "error_integral")
    if not option["enabled"]:
        return None
    return {"gain": float(option["gain"]), "limit": float(option["limit"])}


#: The options :func:`config_option` reads: ``(path, defaults, validator)``.
_OPTIONS: dict[str, tuple[tuple[str, ...], dict[str, Any], Any]] = {
    "error_integral": (("observation", "error_integral"), ERROR_INTEGRAL_DEFAULTS, _check_error_integral),
    "history": (("observation", "history"), HISTORY_DEFAULTS, _check_history),
    "privileged": (
        ("observation", "privileged"),
        PRIVILEGED_DEFAULTS,
        lambda option: _check_enabled(option, "observation.privileged"),
    ),
    "target_age": (("observation", "target_age"), TARGET_AGE_DEFAULTS, _check_target_age),
    "action": (("action",), {"mode": "controls"}, lambda option: _check_action_mode(option["mode"])),
}


def config_option(config: dict[str, Any] | str | os.PathLike[str] | None, name: str) -> dict[str, Any]:
    """One option of an env config, completed with its defaults and validated: ``name`` is
    ``error_integral``, ``history``, ``privileged``, ``target_age`` (under ``observation``) or
    ``action``.
    ``config`` is a merged config or what :func:`make_config` takes; only that option is read."""
    path, defaults, check = _OPTIONS[name]
    node: Any = as_overrides(config)
    for depth, key in enumerate(path):
        node = node.get(key, {})
        if not isinstance(node, dict):
            raise UserInputError(
                f"config key '{'.'.join(path[: depth + 1])}' must be a mapping, got {node!r}"
            )
    _check_override(defaults, node, ".".join(path), 1)
    option = {**defaults, **node}
    check(option)
    return option


def packaged_config_names() -> list[str]:
    """Names of the env configs shipped in ``configs/env/``."""
    return packaged_names(CONFIGS_PACKAGE, "env")


def config_file(ref: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None) -> Path:
    """The env config file ``ref`` names: a path (relative to ``base_dir``, default the
    working directory) or the name of a packaged config (``"domain_randomized"``)."""
    return find_file(ref, CONFIGS_PACKAGE, "env", base_dir)


def load_config(
    path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None, version: int | None = None
) -> dict[str, Any]:
    """Load a YAML env config (a mapping of overrides, optionally under a top-level ``env:``):
    a file path (relative to ``base_dir``) or a packaged name (:func:`config_file`)."""
    return make_config(load_overrides(path, base_dir, version), version)


def load_overrides(
    path: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None, version: int | None = None
) -> dict[str, Any]:
    """The overrides of a YAML env config (validated for env ``version``, not merged into the
    defaults)."""
    path = config_file(path, base_dir)
    data = read_yaml(path, "config file") or {}
    if not isinstance(data, dict):
        raise UserInputError(f"config file {str(path)!r} must hold a mapping, got {type(data).__name__}")
    if "env" in data:
        data = data["env"] or {}
    try:
        make_config(data, version)
    except ValueError as err:
        raise UserInputError(f"config file {str(path)!r}: {err}") from None
    return data
