"""Small file helpers shared by ``vibrobot_env`` and ``agents``: merging, YAML, JSON, package data.

* :func:`deep_merge` -- nested overrides (``deepmerge``: mappings merge key by key, anything
  else, lists included, is replaced by the override).
* :func:`read_yaml` -- YAML from a path or a packaged resource, with errors naming the file.
* :func:`json_safe` -- a plain-JSON copy of a value (the one JSON converter of the project;
  NaN becomes ``null``).
* :func:`packaged_file` / :func:`find_file` -- data files shipped inside the packages, read
  with :mod:`importlib.resources`; the shipped configs (the top-level ``configs/`` folder) are
  the package :data:`CONFIGS_PACKAGE` (:func:`configs_root`, :func:`shipped_config`).
* :func:`create_temp_file` -- a new temporary file for an atomic write whose mode honours
  the umask (unlike :func:`tempfile.mkstemp`, which makes every file 0600).
* :func:`writable_folder` -- create an output folder and check that files can be written
  there, before a long computation.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import secrets
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from deepmerge import Merger

from vibrobot_env.errors import UserInputError

__all__ = [
    "CONFIGS_PACKAGE",
    "configs_root",
    "create_temp_file",
    "deep_merge",
    "find_file",
    "json_safe",
    "packaged_file",
    "packaged_names",
    "read_yaml",
    "recorded_config_path",
    "shipped_config",
    "shipped_configs",
    "writable_folder",
]

_MERGER = Merger([(dict, ["merge"])], ["override"], ["override"])


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """A new dict: ``override`` merged into ``base``.  Nested mappings are merged key by key;
    any other value (lists too) replaces the base's.  Neither argument is modified."""
    return _MERGER.merge(copy.deepcopy(dict(base)), copy.deepcopy(dict(override)))


def read_yaml(path: str | os.PathLike[str] | Any, what: str = "file") -> Any:
    """The content of a YAML file (``path`` may also be an :mod:`importlib.resources`
    traversable); ``ValueError`` naming the file (as ``what 'path'``) if it cannot be read or
    is not valid YAML.  An empty file gives None."""
    source = path if hasattr(path, "read_text") else Path(path)
    try:
        text = source.read_text()
    except OSError as err:
        raise UserInputError(f"cannot read {what} {str(source)!r}: {err}") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:  # one line: where, and what the parser found
        mark = getattr(err, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        problem = getattr(err, "problem", None) or str(err).strip().splitlines()[0]
        raise UserInputError(f"{what} {str(source)!r} is not valid YAML{where}: {problem}") from None


def json_safe(value: Any) -> Any:
    """A copy of ``value`` that ``json.dumps(..., allow_nan=False)`` accepts: the one JSON
    converter of the project.

    Mapping keys become strings, dataclass instances dicts of their fields, tuples and numpy
    arrays lists, numpy scalars Python numbers.  NaN becomes ``null`` (JSON has no NaN; a NaN
    here means "no value", e.g. a curve before a run's first evaluation, and ``null`` is how
    JSON says that); the infinities become the strings ``"inf"`` and ``"-inf"`` (a value, not
    a gap: ``float()`` reads them back, e.g. the ``boost_on`` gain of
    agents/feedback_tuning.json).  ``None``, bools, ints, finite floats and strings stay;
    anything else becomes its ``repr``.
    """
    if isinstance(value, Mapping):
        return {str(k): json_safe(v) for k, v in value.items()}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: json_safe(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, list | tuple):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, str | bytes):  # numpy
        return json_safe(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else str(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return repr(value)


#: The package of the shipped configs: the top-level ``configs/`` folder (``env/``, ``ppo/``,
#: ``sac/``, ``sweep/``, ``benchmark/``), mapped to this package name in the wheel
#: (``pyproject.toml``).  Pass it as ``package`` to the functions below.
CONFIGS_PACKAGE = "vibrobot_configs"

_CHECKOUT = Path(__file__).resolve().parents[1]


def recorded_config_path(path: str | os.PathLike[str]) -> str:
    """How a run record names the config file it read: ``configs/<folder>/<file>`` for a
    shipped config (the same in every checkout and installation), else the path as given."""
    if not path:
        return str(path)
    resolved = Path(path).resolve()
    root = configs_root().resolve()
    if resolved.is_relative_to(root):
        return (Path("configs") / resolved.relative_to(root)).as_posix()
    return str(path)


def configs_root() -> Path:
    """The folder of the shipped configs: ``configs/`` of the source checkout that this module
    belongs to (recognised by its ``pyproject.toml``), else the installed package
    :data:`CONFIGS_PACKAGE` (the same files, mapped into the wheel)."""
    if (_CHECKOUT / "pyproject.toml").is_file() and (_CHECKOUT / "configs").is_dir():
        return _CHECKOUT / "configs"
    return Path(str(resources.files(CONFIGS_PACKAGE)))


def _package_root(package: str) -> Any:
    return configs_root() if package == CONFIGS_PACKAGE else resources.files(package)


def packaged_file(package: str, *parts: str) -> Path:
    """The path of a data file shipped inside ``package`` (``importlib.resources``; wheels are
    installed unzipped, so it is a real file)."""
    return Path(str(_package_root(package).joinpath(*parts)))


def packaged_names(package: str, folder: str, suffix: str = ".yaml") -> list[str]:
    """Names (without ``suffix``) of the files in ``package``'s data folder ``folder``."""
    root = _package_root(package).joinpath(folder)
    if not root.is_dir():
        return []
    return sorted(p.name[: -len(suffix)] for p in root.iterdir() if p.name.endswith(suffix))


def find_file(
    ref: str | os.PathLike[str],
    package: str,
    folder: str,
    base_dir: str | os.PathLike[str] | None = None,
    suffix: str = ".yaml",
) -> Path:
    """Resolve ``ref``: a file path (relative to ``base_dir``, default the working
    directory) if that file exists; else, if ``ref`` is a bare name (no folder), the file of
    that name shipped in ``package/folder`` (``"domain_randomized"`` or
    ``"domain_randomized.yaml"``) if there is one; else the path itself (so that reading it
    fails with the reader's error naming the file)."""
    path = Path(base_dir or ".") / ref
    if path.is_file():
        return path
    name = Path(ref)
    if len(name.parts) == 1:
        stem = name.name[: -len(suffix)] if name.name.endswith(suffix) else name.name
        packaged = packaged_file(package, folder, stem + suffix)
        if packaged.is_file():
            return packaged
    return path


def shipped_configs() -> dict[str, Path]:
    """Every shipped config by name, ``<folder>/<stem>`` (``env/domain_randomized``,
    ``ppo/vibrobot``, ``benchmark/full``, ...): its path."""
    root = configs_root()
    return {
        f"{folder.name}/{name}": folder / f"{name}.yaml"
        for folder in sorted(root.iterdir())
        if folder.is_dir() and not folder.name.startswith(("_", "."))
        for name in packaged_names(CONFIGS_PACKAGE, folder.name)
    }


def shipped_config(name: str) -> Path:
    """The path of the shipped config ``name`` (``ppo/vibrobot``; a ``.yaml`` suffix is
    allowed); :class:`UserInputError` naming it and listing the known names if there is none."""
    known = shipped_configs()
    key = name[: -len(".yaml")] if name.endswith(".yaml") else name
    if key not in known:
        raise UserInputError(f"no shipped config {name!r}; known: {', '.join(known)}")
    return known[key]


def create_temp_file(
    folder: str | os.PathLike[str], prefix: str = "", suffix: str = ".tmp"
) -> tuple[int, Path]:
    """Create a new, empty file ``folder/<prefix><random><suffix>`` for writing, exclusively
    (``O_EXCL``, like :func:`tempfile.mkstemp`), with mode ``0666`` less the process umask, as
    ``open()`` would create it: a file renamed into a shared folder (a cache, ``vibrobot map
    --out``) is then as readable as the user's other files, not ``0600``.  Returns
    ``(fd, path)``; the caller closes ``fd`` and renames or removes the file."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        path = Path(folder) / f"{prefix}{secrets.token_hex(6)}{suffix}"
        try:
            return os.open(path, flags, 0o666), path
        except FileExistsError:
            continue
    raise FileExistsError(f"no unused temporary file name in {str(folder)!r}")


def writable_folder(path: str | os.PathLike[str], what: str = "output folder") -> Path:
    """Create the folder ``path`` (with its parents) if needed and check that a file can be
    created in it; ``ValueError`` naming ``what`` and the reason otherwise.  Meant to run
    before a long computation, so that its results are not lost at the end."""
    folder = Path(path)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = create_temp_file(folder, prefix=".write_test.")
        os.close(fd)
        probe.unlink()
    except OSError as err:
        reason = err.strerror or str(err)
        raise UserInputError(
            f"{what} {str(folder)!r} is not usable: {reason}" + (f" ({err.filename})" if err.filename else "")
        ) from None
    return folder
