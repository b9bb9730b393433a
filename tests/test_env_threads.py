"""Stepping the env changes no global threading state of the process (torch, OpenMP, numba).

Numba's OpenMP threading layer, once launched by a ``parallel=True`` kernel, resets the
process-wide OpenMP thread count, which torch shares: a user's own PPO then ran 5x slower.
Runs in a fresh interpreter, so that nothing imported by other tests has started a pool.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, os
    import numpy as np
    import torch
    torch.set_num_threads(1)
    import gymnasium as gym
    import vibrobot_env
    from numba.np.ufunc import parallel as numba_parallel
    from agents.rl.sb3_vec_env import VibroBotSB3VecEnv

    before = {"torch": torch.get_num_threads(), "numba_pool": numba_parallel._is_initialized}
    for n in (1, 4, 64):
        venv = gym.make_vec("vibrobot_env/VibroBot-v0", num_envs=n,
                            vectorization_mode="vector_entry_point")
        venv.reset(seed=0)
        for _ in range(3):
            venv.step(np.zeros((n, 2), dtype=np.float32))
        venv.close()
        sb3 = VibroBotSB3VecEnv(n)
        sb3.reset()
        for _ in range(3):
            sb3.step(np.zeros((n, 2), dtype=np.float32))
        sb3.close()
    env = gym.make("vibrobot_env/VibroBot-v0")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))
    after = {"torch": torch.get_num_threads(), "numba_pool": numba_parallel._is_initialized}
    print(json.dumps({"before": before, "after": after}))
    """
)


def test_stepping_changes_no_thread_settings():
    pytest.importorskip("torch")
    pytest.importorskip("stable_baselines3")
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=300, check=True
    )
    import json

    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["before"]["torch"] == 1
    assert result["after"] == result["before"], result
