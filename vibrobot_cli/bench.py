"""``vibrobot bench``: speed of the env and of the exact core (shared machines: compare ratios).

Prints, in one run: the single env's steps/s through ``gym.make`` at one excitation period
per step against CartPole-v1's (same loop, same wrappers, interleaved rounds, the median
ratio), with one repeated action and with a random action every step; the default interval
and Pendulum-v1; the cost of a reset (both envs) and the mean episode length under random
actions (how often the loop resets); the native vector env against ``SyncVectorEnv`` for
N = 1 ... 256, idle and with one core kept busy by another process; and the exact core's
periods/s on one thread.
The comparison with the scipy reference lives in
``scripts/bench_dynamics.py`` (it needs the test suite's reference solver).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

from vibrobot_env import UserInputError, VibroParams, advance, rest_state


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="measure env and core speed")
    p.add_argument("--seconds", type=float, default=1.0, help="time per measurement")
    p.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="interleaved rounds per comparison (the median ratio is reported)",
    )
    p.add_argument(
        "--no-load",
        action="store_true",
        help="skip the vector/sync comparison under load (a busy process on one core)",
    )
    p.set_defaults(func=run)


def steps_per_second(env, seconds: float, same_action: bool = True) -> float:
    """Steps/s through ``env`` in the loop ``step; reset when the episode ends``.

    ``same_action``: one action sampled (seeded) and repeated every step, the loop of the
    first build's README; otherwise a fresh seeded random action every step.
    """
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1 if same_action else 4096)]
    for k in range(200):  # warm-up (numba dispatch, caches)
        _, _, term, trunc, _ = env.step(actions[k % len(actions)])
        if term or trunc:
            env.reset()
    n = 0
    t0 = time.perf_counter()
    while True:
        for k in range(n, n + 512):
            _, _, term, trunc, _ = env.step(actions[k % len(actions)])
            if term or trunc:
                env.reset()
        n += 512
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            return n / elapsed


def reset_cost(env, resets: int = 2000) -> float:
    """Microseconds per ``env.reset()`` (no seed: the episode generator goes on), best of 3."""
    env.reset(seed=0)
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(resets):
            env.reset()
        best = min(best, (time.perf_counter() - t0) / resets)
    return best * 1e6


def mean_episode_length(env, steps: int = 20_000) -> float:
    """Mean episode length with a fresh seeded random action every step (the random loop of
    :func:`steps_per_second`), over ``steps`` steps."""
    env.reset(seed=0)
    env.action_space.seed(0)
    episodes = 0
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            episodes += 1
            env.reset()
    return steps / max(episodes, 1)


def vector_steps_per_second(venv, n_envs: int, seconds: float) -> float:
    """Env-steps/s (copies x steps) of a vector env with one fixed action for all copies."""
    venv.reset(seed=0)
    actions = np.tile(np.array([0.5, 1.0], dtype=np.float32), (n_envs, 1))
    for _ in range(3):
        venv.step(actions)
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        venv.step(actions)
        n += 1
    return n * n_envs / (time.perf_counter() - t0)


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[len(ordered) // 2]


def compare(make_a, make_b, measure, rounds: int) -> tuple[float, float, float]:
    """Interleaved rounds of ``measure(a)`` and ``measure(b)``: medians and the median ratio."""
    a_env, b_env = make_a(), make_b()
    ra, rb = [], []
    for _ in range(rounds):
        ra.append(measure(a_env))
        rb.append(measure(b_env))
    return _median(ra), _median(rb), _median([x / y for x, y in zip(ra, rb, strict=True)])


def vector_table(sec: float, rounds: int) -> list[tuple[int, float, float, float]]:
    rows = []
    for n in (1, 4, 16, 64, 256):

        def native(n=n):
            return gym.make_vec(
                "vibrobot_env/VibroBot-v1", num_envs=n, vectorization_mode="vector_entry_point"
            )

        def sync(n=n):
            return gym.make_vec("vibrobot_env/VibroBot-v1", num_envs=n, vectorization_mode="sync")

        a, b, ratio = compare(native, sync, lambda v, n=n: vector_steps_per_second(v, n, sec), rounds)
        rows.append((n, a, b, ratio))
    return rows


def run(args: argparse.Namespace) -> int:
    sec = float(args.seconds)
    if not sec > 0:
        raise UserInputError(f"--seconds must be > 0, got {args.seconds!r}")
    if args.rounds < 1:
        raise UserInputError(f"--rounds must be >= 1, got {args.rounds!r}")
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"gymnasium {gym.__version__}, load average {os.getloadavg()[0]:.1f}"
    )
    print(
        "single env through gym.make, 1 excitation period per step, against CartPole-v1 "
        f"(same wrappers and loop, {args.rounds} interleaved rounds, medians):"
    )
    for same, label in ((True, "same action every step"), (False, "random action every step")):
        v, c, ratio = compare(
            lambda: gym.make("vibrobot_env/VibroBot-v1", config={"periods_per_step": 1}),
            lambda: gym.make("CartPole-v1"),
            lambda env, same=same: steps_per_second(env, sec, same),
            args.rounds,
        )
        print(
            f"  {label:26s} VibroBot-v1 {v:9,.0f} steps/s   CartPole-v1 {c:9,.0f} steps/s   ratio {ratio:.2f}"
        )
    default = steps_per_second(gym.make("vibrobot_env/VibroBot-v1"), sec)
    pend = steps_per_second(gym.make("Pendulum-v1"), sec)
    print(
        f"  VibroBot-v1 default interval (5 periods/step): {default:,.0f} steps/s; "
        f"Pendulum-v1 {pend:,.0f} steps/s"
    )
    vibro_reset = reset_cost(gym.make("vibrobot_env/VibroBot-v1", config={"periods_per_step": 1}))
    cart_reset = reset_cost(gym.make("CartPole-v1"))
    length = mean_episode_length(gym.make("vibrobot_env/VibroBot-v1", config={"periods_per_step": 1}))
    print(
        f"  reset: VibroBot-v1 {vibro_reset:.1f} us, CartPole-v1 {cart_reset:.1f} us; with random "
        f"actions a VibroBot-v1 episode lasts {length:.0f} steps on average"
    )
    passes = [("idle", None)] if args.no_load else [("idle", None), ("one core busy", True)]
    for label, load in passes:
        burner = None
        if load:
            burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        try:
            print(f"native vector env against SyncVectorEnv ({label}; env-steps/s, medians):")
            for n, a, b, ratio in vector_table(sec, args.rounds):
                print(f"  N = {n:4d}   native {a:10,.0f}   sync {b:10,.0f}   ratio {ratio:5.2f}")
        finally:
            if burner is not None:
                burner.kill()
                burner.wait()
    params = VibroParams.prototype()
    nu = params.rotor_speed(+1)
    period = 2 * np.pi / nu
    steady = advance(params, rest_state(params, np.pi, 1), [nu, nu], 300 * period).state
    t0 = time.perf_counter()
    n_p = 50_000
    advance(params, steady, [nu, nu], n_p * period)
    print(f"exact core, 1 thread: {n_p / (time.perf_counter() - t0):,.0f} periods/s")
    return 0
