"""Write ``v0_golden.npz``: VibroBot-v0 trajectories of the first build, the reference that
``tests/test_env_v1.py::test_v0_reproduces_the_first_build_bit_for_bit`` compares against.

It uses only the public API both builds share, so it runs on the first build's code::

    git worktree add /tmp/vibrobot-v0 19b3592          # the first build (issue 9 starts here)
    PYTHONPATH=/tmp/vibrobot-v0 python tests/data/make_v0_golden.py tests/data/v0_golden.npz
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

import vibrobot_env  # noqa: F401  (registers the envs)

CONFIGS = (
    {},
    {"periods_per_step": 1},
    {"phase_slew": 0.05, "observation_noise": {"velocity": 0.01}},
    {"domain_randomization": {"eps": [0.045, 0.06], "beta": [4.0, 4.8]}},
)
STEPS = 150


def trajectories() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(1)
    out = {}
    for c, cfg in enumerate(CONFIGS):
        env = gym.make("vibrobot_env/VibroBot-v0", config=cfg)
        obs, _ = env.reset(seed=3 + c)
        rows = [np.concatenate([obs.astype(np.float64), np.zeros(5)])]
        for k in range(STEPS):
            action = rng.uniform(-1, 1, 2).astype(np.float32)
            if k % 7:
                action[0] = 0.3  # hold the phase command often
            obs, reward, _, truncated, info = env.step(action)
            rows.append(
                np.concatenate(
                    [
                        obs.astype(np.float64),
                        [reward, info["X"], info["time"], info["amplitude"], info["mean_velocity"]],
                    ]
                )
            )
            if truncated:
                obs, _ = env.reset()
        out[f"config{c}"] = np.array(rows)
    return out


if __name__ == "__main__":
    np.savez_compressed(sys.argv[1], **trajectories())
