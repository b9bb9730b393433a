"""RLlib's PPO on VibroBot-v1 (an example; runs in the separate ``.venv-rllib``).

Ray's ``rllib`` extra pins ``gymnasium==1.2.2``, so RLlib lives in its own environment, built by
``make rllib-venv`` (gymnasium 1.2.2, ``ray[rllib]``, torch 2.13.0 and this package)::

    make rllib-venv
    .venv-rllib/bin/python scripts/rllib_ppo.py --iterations 20 --out runs/rllib
    .venv-rllib/bin/python scripts/rllib_ppo.py --iterations 1 --tiny      # a quick check

The env is handed to RLlib through ``tune.register_env`` with the package's own Gymnasium
registration: ``gym.make("vibrobot_env/VibroBot-v1", config=env_config)``, so RLlib's
``env_config`` is VibroBot's config mapping (:mod:`vibrobot_env.config`, e.g.
``{"target": {"kind": "constant"}}``).  RLlib's new API stack (RLModule / Learner /
EnvRunner) is used, on CPU.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Any

#: The name the env is registered under with Ray Tune (any string works).
RLLIB_ENV_NAME = "VibroBot-v1"


def env_creator(env_config: Any):
    """RLlib env creator: the package's registered env, ``env_config`` as its config; its
    ``max_episode_steps``, if given, is the episode length of gym.make (VibroBot-v1's single
    env takes the episode length from its TimeLimit)."""
    import gymnasium as gym

    import vibrobot_env  # noqa: F401 - registers vibrobot_env/VibroBot-v1

    config = dict(env_config or {})
    steps = config.pop("max_episode_steps", None)
    return gym.make("vibrobot_env/VibroBot-v1", config=config, max_episode_steps=steps)


def register() -> str:
    """Register VibroBot-v1 with Ray Tune (idempotent); returns the name."""
    from ray.tune import register_env

    register_env(RLLIB_ENV_NAME, env_creator)
    return RLLIB_ENV_NAME


def build_config(
    env_config: dict[str, Any] | None = None, *, tiny: bool = False, num_env_runners: int = 0, seed: int = 0
) -> Any:
    """A ``PPOConfig`` for VibroBot-v1.  ``tiny``: a 64-step iteration with a small network,
    for tests; otherwise settings in the spirit of ``configs/ppo/vibrobot.yaml``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    name = register()
    if tiny:
        env_config = {
            "max_episode_steps": 16,
            "target": {"min_hold": 4, "max_hold": 8},
            **(env_config or {}),
        }
        batch, minibatch, epochs, hidden = 64, 32, 1, [16, 16]
    else:
        batch, minibatch, epochs, hidden = 4096, 256, 10, [64, 64]
    return (
        PPOConfig()
        .environment(name, env_config=env_config or {})
        .framework("torch")
        .env_runners(
            num_env_runners=num_env_runners,
            num_envs_per_env_runner=1,
            rollout_fragment_length="auto",
            num_cpus_per_env_runner=1,
        )
        .learners(num_learners=0)
        .training(
            train_batch_size_per_learner=batch,
            minibatch_size=minibatch,
            num_epochs=epochs,
            gamma=0.95,
            lambda_=0.95,
            lr=3e-4,
            clip_param=0.2,
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=hidden, fcnet_activation="tanh"))
        .debugging(seed=seed)
    )


def _scalar(results: dict[str, Any], *path: str) -> float:
    value: Any = results
    for key in path:
        if not isinstance(value, dict) or key not in value:
            return math.nan
        value = value[key]
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def train(
    iterations: int = 1,
    env_config: dict[str, Any] | None = None,
    *,
    tiny: bool = False,
    num_env_runners: int = 0,
    seed: int = 0,
    out: str | None = None,
    num_cpus: int = 2,
) -> list[dict[str, float]]:
    """Build the algorithm, run ``iterations`` training iterations, optionally save a
    checkpoint to ``out``; returns one summary row per iteration."""
    import ray

    if not ray.is_initialized():
        ray.init(num_cpus=num_cpus, include_dashboard=False, object_store_memory=256 * 2**20)
    algo = build_config(env_config, tiny=tiny, num_env_runners=num_env_runners, seed=seed).build_algo()
    rows = []
    try:
        for i in range(iterations):
            t0 = time.perf_counter()
            res = algo.train()
            rows.append(
                {
                    "iteration": i + 1,
                    "env_steps": _scalar(res, "env_runners", "num_env_steps_sampled_lifetime"),
                    "episode_return_mean": _scalar(res, "env_runners", "episode_return_mean"),
                    "policy_loss": _scalar(res, "learners", "default_policy", "policy_loss"),
                    "wall_s": round(time.perf_counter() - t0, 2),
                }
            )
            print(json.dumps(rows[-1]))
        if out:
            path = Path(out).resolve()
            algo.save_to_path(str(path))
            print(f"saved checkpoint to {path}")
    finally:
        algo.stop()
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--tiny", action="store_true", help="tiny settings (a quick check)")
    parser.add_argument(
        "--env-runners", type=int, default=0, help="remote EnvRunner actors (0: sample in the driver)"
    )
    parser.add_argument(
        "--env-config",
        default=None,
        help='JSON env config overrides, e.g. \'{"target": {"kind": "constant"}}\'',
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray instance")
    parser.add_argument("--out", default=None, help="save the final checkpoint here")
    args = parser.parse_args(argv)
    env_config = json.loads(args.env_config) if args.env_config else None
    train(
        args.iterations,
        env_config,
        tiny=args.tiny,
        num_env_runners=args.env_runners,
        seed=args.seed,
        out=args.out,
        num_cpus=args.num_cpus,
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
