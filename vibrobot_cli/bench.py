"""``vibrobot bench``: speed of the env and of the exact core (shared machines: compare ratios).

Prints, in one run: env steps/s through ``gym.make`` at the default interval and at one
excitation period per step, CartPole-v1's and Pendulum-v1's steps/s beside them (same
loop, same wrappers), the native vector env at N = 64 and 1024 in env-periods/s, and the
exact core's periods/s on one thread.  The comparison with the scipy reference lives in
``scripts/bench_dynamics.py`` (it needs the test suite's reference solver).
"""

from __future__ import annotations

import argparse
import os
import platform
import time


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure env and core speed")
    p.add_argument("--seconds", type=float, default=2.0, help="time per measurement")
    p.set_defaults(func=run)


def steps_per_second(env, seconds: float) -> float:
    env.reset(seed=0)
    action = env.action_space.sample()
    for _ in range(200):  # warm-up (numba dispatch, caches)
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()
    n = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(500):
            _, _, term, trunc, _ = env.step(action)
            if term or trunc:
                env.reset()
        n += 500
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return n / elapsed


def vector_periods_per_second(n_envs: int, seconds: float) -> float:
    import gymnasium as gym
    import numpy as np

    venv = gym.make_vec("vibrobot_env/VibroBot-v1", num_envs=n_envs,
                        vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    actions = np.tile(np.array([0.5, 1.0], dtype=np.float32), (n_envs, 1))
    venv.step(actions)
    periods = venv.unwrapped.config["periods_per_step"]
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(actions)
        n += 1
    return n * n_envs * periods / (time.perf_counter() - t0)


def run(args: argparse.Namespace) -> int:
    import gymnasium as gym
    import numpy as np

    import vibrobot_env  # noqa: F401  (registers the env)
    from vibrobot_env import VibroParams, advance, rest_state

    sec = float(args.seconds)
    if not sec > 0:
        raise ValueError(f"--seconds must be > 0, got {args.seconds!r}")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
          f"gymnasium {gym.__version__}")
    rows = []
    default = steps_per_second(gym.make("vibrobot_env/VibroBot-v1"), sec)
    one = steps_per_second(gym.make("vibrobot_env/VibroBot-v1", config={"periods_per_step": 1}), sec)
    cart = steps_per_second(gym.make("CartPole-v1"), sec)
    pend = steps_per_second(gym.make("Pendulum-v1"), sec)
    rows += [("VibroBot-v1, default (5 periods/step)", default, "steps/s"),
             ("VibroBot-v1, 1 period/step", one, "steps/s"),
             ("CartPole-v1", cart, "steps/s"),
             ("Pendulum-v1", pend, "steps/s")]
    for n in (64, 1024):
        rows.append((f"vector env N={n}", vector_periods_per_second(n, sec), "env-periods/s"))
    params = VibroParams.prototype()
    nu = params.rotor_speed(+1)
    period = 2 * np.pi / nu
    steady = advance(params, rest_state(params, np.pi, 1), [nu, nu], 300 * period).state
    t0 = time.perf_counter()
    n_p = 50_000
    advance(params, steady, [nu, nu], n_p * period)
    rows.append(("exact core, 1 thread", n_p / (time.perf_counter() - t0), "periods/s"))
    for name, value, unit in rows:
        print(f"{name:40s} {value:12,.0f} {unit}")
    print(f"ratio VibroBot-v1 (1 period/step) / CartPole-v1: {one / cart:.2f}")
    return 0
