"""An off-policy model's replay buffer as a ``.npz`` file, written and read without pickle."""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from vibrobot_env.errors import UserInputError

__all__ = ["REPLAY_BUFFER_ARRAYS", "REPLAY_BUFFER_FORMAT", "load_replay_buffer", "save_replay_buffer"]

#: The arrays of SB3's ``ReplayBuffer`` that :func:`save_replay_buffer` stores
#: (``next_observations`` is None with ``optimize_memory_usage``).
REPLAY_BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")
#: The ``format`` recorded in a replay buffer file's scalars.
REPLAY_BUFFER_FORMAT = "vibrobot-replay-buffer"


def save_replay_buffer(model: Any, path: str | os.PathLike[str]) -> Path:
    """Write the off-policy ``model``'s replay buffer to ``path`` (``*.npz``) without pickle:
    its arrays (:data:`REPLAY_BUFFER_ARRAYS`) as arrays, its scalars (``pos``, ``full``, the
    sizes) as JSON in the 0-d string array ``scalars``.  Written to a temporary file first,
    then renamed."""
    # deferred: stable-baselines3 (train extra) is optional
    from stable_baselines3.common.buffers import ReplayBuffer

    rb = model.replay_buffer
    if type(rb) is not ReplayBuffer:
        raise UserInputError(f"cannot save a {type(rb).__name__} without pickle (only SB3's ReplayBuffer)")
    arrays = {name: getattr(rb, name) for name in REPLAY_BUFFER_ARRAYS if getattr(rb, name) is not None}
    scalars = {
        "format": REPLAY_BUFFER_FORMAT,
        "format_version": 1,
        "pos": int(rb.pos),
        "full": bool(rb.full),
        "buffer_size": int(rb.buffer_size),
        "n_envs": int(rb.n_envs),
        "optimize_memory_usage": bool(rb.optimize_memory_usage),
    }
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(final.name + ".tmp.npz")
    with open(tmp, "wb") as fh:
        np.savez(fh, scalars=np.array(json.dumps(scalars)), **arrays)
    os.replace(tmp, final)
    return final


def load_replay_buffer(model: Any, path: str | os.PathLike[str]) -> None:
    """Fill the off-policy ``model``'s replay buffer from a file of :func:`save_replay_buffer`
    (``np.load(allow_pickle=False)``: nothing is unpickled).  ``ValueError`` naming the file
    if it is damaged, truncated, not such a file, or does not fit the model's buffer (another
    size, shape or dtype); the model's buffer is unchanged then."""
    path = Path(path)
    where = f"replay buffer {str(path)!r}"
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = {name: z[name] for name in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as err:
        raise UserInputError(f"{where} is damaged, truncated or not a replay buffer file: {err}") from None
    try:
        scalars = json.loads(str(stored.pop("scalars")[()]))
    except (KeyError, IndexError, json.JSONDecodeError) as err:
        raise UserInputError(f"{where} has no readable 'scalars' record: {err}") from None
    if not isinstance(scalars, dict) or scalars.get("format") != REPLAY_BUFFER_FORMAT:
        raise UserInputError(f"{where} is not a {REPLAY_BUFFER_FORMAT} file")
    rb = model.replay_buffer
    problems = []
    for key in ("buffer_size", "n_envs", "optimize_memory_usage"):
        if scalars.get(key) != getattr(rb, key):
            problems.append(f"{key} {scalars.get(key)!r} != the model's {getattr(rb, key)!r}")
    pos, full = scalars.get("pos"), scalars.get("full")
    if type(pos) is not int or not 0 <= pos < rb.buffer_size or type(full) is not bool:
        problems.append(f"pos {pos!r} / full {full!r} are not a position in the buffer and a bool")
    expected = {name: getattr(rb, name) for name in REPLAY_BUFFER_ARRAYS if getattr(rb, name) is not None}
    if set(stored) != set(expected):
        problems.append(f"arrays {sorted(stored)} != {sorted(expected)}")
    for name in sorted(set(stored) & set(expected)):
        got, ref = stored[name], expected[name]
        if got.shape != ref.shape or got.dtype != ref.dtype:
            problems.append(f"{name}: {got.dtype}{list(got.shape)} != {ref.dtype}{list(ref.shape)}")
    if problems:
        raise UserInputError(f"{where} does not fit the model's replay buffer: " + "; ".join(problems))
    for name, value in stored.items():
        setattr(rb, name, np.array(value, copy=True))
    rb.pos, rb.full = pos, full
