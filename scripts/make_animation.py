"""Animated GIF of the robot going through a full-speed reversal under the feedback controller,
made from the env's ``rgb_array`` frames (bodies, spring, rotors and the velocity strip chart).

    python scripts/make_animation.py --out docs/figures/reversal.gif     # ~10 s, needs Pillow (plot extra)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import vibrobot_env
from agents.controllers import FeedbackController


def frames(steps: int, reverse_at: int, width: int, height: int) -> list[np.ndarray]:
    env = gym.make(
        vibrobot_env.ENV_ID,
        render_mode="rgb_array",
        max_episode_steps=steps,
        config={"render": {"width": width, "height": height, "history": steps}},
    )
    v_top = env.unwrapped.engine.scales.velocity
    schedule = [(0, 0.9 * v_top), (reverse_at, -0.7 * v_top)]  # forwards, then reverse
    obs, _ = env.reset(seed=0, options={"target_schedule": schedule})
    policy = FeedbackController.from_env(env)
    state, start = None, True
    out = [env.render()]
    for _ in range(steps):
        action, state = policy.predict(obs, state=state, episode_start=start)
        start = False
        obs, _, terminated, truncated, _ = env.step(action)
        out.append(env.render())
        if terminated or truncated:
            break
    env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures/reversal.gif"))
    ap.add_argument("--steps", type=int, default=90)
    ap.add_argument("--reverse-at", type=int, default=40)
    ap.add_argument("--size", type=int, nargs=2, default=(480, 320), metavar=("W", "H"))
    args = ap.parse_args()
    from PIL import Image

    images = [
        Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT)
        for f in frames(args.steps, args.reverse_at, *args.size)
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(args.out, save_all=True, append_images=images[1:], duration=100, loop=0, optimize=True)
    print(f"wrote {args.out} ({len(images)} frames, {args.out.stat().st_size / 1024:.0f} kB)")


if __name__ == "__main__":
    main()
