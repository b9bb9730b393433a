"""The exact-map file format, version 1: a compressed ``.npz`` without pickles.

Arrays, rows ordered as :data:`~vibrobot_env.exact_map.identity.SIGNS` = (+1, -1)::

    phi0           (n,)         grid of phase shifts, increasing, from 0 to pi
    signs          (2,)         detuning sign of each row: [+1, -1]
    velocity       (2, n)       steady average velocity from rest
    amplitude      (2, n)       steady spring amplitude (half deflection, ``a`` of eq. 12)
    settle_time    (2, n)       1 % settling time from rest [dimensionless time]
    converge_time  (2, n)       time at which the convergence test passed (NaN: never)
    converged      (2, n) bool
    residual       (2, n)       final tolerance achieved
    tolerance      (2, n)       rtol |v| + atol
    unique         (2, n) bool  all alternative starts agree
    velocity_alt   (2, A, n)    steady velocity from each alternative start
    converged_alt  (2, A, n) bool
    stuck_fraction (2, n, 2)    fraction of the last chunk each body spent stuck
    switches_per_period (2, n)  stick/slip switches per excitation period, last chunk
    meta           ()           JSON string: format_version, params, settings, grid_sha256,
                                key, code_version, created, compute_seconds, alt_starts, ...

(the quantities are defined in :mod:`vibrobot_env.exact_map.measurement`).  Files are read
with ``allow_pickle=False`` and written atomically (temporary file, then rename), with
the mode ``open()`` gives (``0666`` less the umask).  This module
reads and writes the arrays; :class:`~vibrobot_env.exact_map.VelocityMap` maps them to its
fields (:meth:`~vibrobot_env.exact_map.VelocityMap.save`,
:func:`~vibrobot_env.exact_map.load_velocity_map`).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from vibrobot_env.exact_map.identity import FORMAT_VERSION, SIGNS
from vibrobot_env.files import create_temp_file

__all__ = ["FILE_ARRAYS", "invalid_map_file", "read_map_file", "write_map_file"]

#: The arrays every version-1 file holds.
FILE_ARRAYS = (
    "phi0",
    "signs",
    "velocity",
    "amplitude",
    "settle_time",
    "converge_time",
    "converged",
    "residual",
    "tolerance",
    "unique",
    "velocity_alt",
    "converged_alt",
    "stuck_fraction",
    "switches_per_period",
    "meta",
)


def invalid_map_file(source: Any, exc: BaseException) -> ValueError:
    """The ``ValueError`` reported for an unusable map file ``source``: the reason ``exc``
    (with its type name unless it is a ``ValueError``), after ``not a valid exact map file``."""
    reason = str(exc) if isinstance(exc, ValueError) else f"{type(exc).__name__}: {exc}"
    return ValueError(f"not a valid exact map file ({source!r}): {reason}")


def write_map_file(path: str | os.PathLike[str], arrays: dict[str, Any], meta: dict[str, Any]) -> None:
    """Write ``arrays`` (the :data:`FILE_ARRAYS` except ``signs`` and ``meta``) and ``meta``
    (JSON, keys sorted) to ``path`` atomically, creating its folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    contents = {
        **arrays,
        "signs": np.asarray(SIGNS, dtype=np.int64),
        "meta": np.array(json.dumps(meta, sort_keys=True)),
    }
    contents = {name: contents[name] for name in FILE_ARRAYS}
    # not tempfile.mkstemp: its 0600 would make a shared cache or map folder unreadable to
    # others; this file gets the mode open() gives (0666 less the umask)
    fd, tmp = create_temp_file(path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **contents)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def read_map_file(source: str | os.PathLike[str] | Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a version-1 file (a path or a binary file object): ``(arrays, meta)``.

    Checks that every array is there, that ``meta`` is a JSON object with this
    :data:`FORMAT_VERSION` and that the rows are :data:`SIGNS`.  Raises the ``ValueError`` of
    :func:`invalid_map_file` otherwise, or when the file cannot be read at all.
    """
    try:
        with np.load(source, allow_pickle=False) as z:
            missing = [k for k in FILE_ARRAYS if k not in z.files]
            if missing:
                raise ValueError(f"missing array(s) {missing}")
            arrays = {k: z[k] for k in FILE_ARRAYS}
        meta = json.loads(str(arrays.pop("meta")))
        if not isinstance(meta, dict):
            raise ValueError("meta is not a JSON object")
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"format version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
        if [int(s) for s in arrays["signs"]] != list(SIGNS):
            raise ValueError(f"signs {arrays['signs'].tolist()}, expected {list(SIGNS)}")
    except Exception as exc:  # also zip/IO/JSON errors of a damaged file
        raise invalid_map_file(source, exc) from exc
    return arrays, meta
