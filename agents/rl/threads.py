"""Numba's thread pool next to torch's: start it first, so torch keeps its thread count."""

from __future__ import annotations

import numpy as np

__all__ = ["numba_threads", "start_numba_threads"]


def numba_threads() -> int:
    """Numba's current number of threads."""
    import numba

    return int(numba.get_num_threads())


def start_numba_threads() -> None:
    """Run one parallel env step on a throw-away core.  Numba's OpenMP thread pool starts on
    the first parallel call and resets torch's intra-op thread count to the number of cores;
    starting it before ``torch.set_num_threads`` keeps the requested count."""
    from vibrobot_env.envs.core import VibroBotCore

    core = VibroBotCore(1, None)
    core.reset_one(0, seed=0, options={"target_schedule": 0.0})
    core.step_all(np.zeros((1, 2)))
