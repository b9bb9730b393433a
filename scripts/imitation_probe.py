"""How well can the oracle's actions be predicted, and from what?  (issue 22, session 9)

    python scripts/imitation_probe.py --out docs/rl_study/probes/imitation.json

1. The MPC oracle (the DAgger teacher) runs alone on 64 training episodes of the history
   student's env (``configs/ppo/vibrobot_history.yaml``: randomised plant, noise, error
   integral, the last 4 observations and actions) with the env's privileged option on, so
   that every labelled row holds the deployable observation *and* the 14 privileged
   components (:data:`~vibrobot_env.envs.data_contract.PRIVILEGED_COMPONENTS`).
2. Networks (tanh, 64-64 and 256-256, 40 epochs of Adam on the mean squared action error)
   are fitted on 48 episodes for four feature sets, each adding to the one before:

   * the deployable observation with its history (what the DAgger student sees);
   * the spring's deflection and its rate, the rotor angle and the rotor phase difference
     (sin and cos): the spring mode's phase, which a deflection sensor and the encoders give;
   * the body velocities and contact modes (the rest of the mechanical state);
   * the true plant parameters and the nominal map's feedforward (everything the oracle knows).

   The mean squared error on the other 16 episodes says how much of the teacher's action each
   adds.  If the error stays where it is with everything, the teacher's labels are not a
   function of the state: the plan search's ties and its memory (a re-plan happens only at a
   target change) make them so, and no student input can remove that.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.rl.dagger import DAGGER_SEED, collect_labels, oracle_teacher
from agents.rl.hyperparams import load_hyperparams
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.data_contract import PRIVILEGED_COMPONENTS
from vibrobot_env.files import deep_merge

EPISODES, TRAIN_EPISODES = 64, 48
#: The run seed of the probe's episodes (DAgger's seed formula; no committed run uses 7).
PROBE_SEED = 7
FEATURE_SETS = (
    ("observation + history", ()),
    (
        "+ deflection, its rate, rotor angle, phase difference",
        ("deflection", "deflection_rate", "rotor_phase", "phase_difference"),
    ),
    ("+ body velocities, contact modes", ("velocity_1", "velocity_2", "contact_mode_1", "contact_mode_2")),
    (
        "+ plant parameters, feedforward (all)",
        tuple(c.name for c in PRIVILEGED_COMPONENTS[:4]) + tuple(c.name for c in PRIVILEGED_COMPONENTS[12:]),
    ),
)
ANGLES = ("rotor_phase", "phase_difference")


def collect() -> tuple[np.ndarray, np.ndarray, int]:
    hp = load_hyperparams("vibrobot_history")
    config = deep_merge(hp.env_config, {"observation": {"privileged": {"enabled": True}}})
    engine = VibroBotEngine(EPISODES, config)
    for j in range(EPISODES):
        engine.reset_one(j, seed=DAGGER_SEED + 100_000 * PROBE_SEED + j)
    data, _ = collect_labels(engine, oracle_teacher(engine), None, 1.0, np.random.default_rng(0))
    width = data.obs.shape[1] - len(PRIVILEGED_COMPONENTS)
    steps = len(data) // EPISODES
    if steps * EPISODES != len(data):
        raise RuntimeError("an episode ended at the envelope: the rows are not (steps, episodes)")
    return (
        data.obs.astype(np.float64).reshape(steps, EPISODES, -1),
        np.clip(data.actions, -1, 1).reshape(steps, EPISODES, 2),
        width,
    )


def features(obs: np.ndarray, width: int, upto: int) -> np.ndarray:
    index = {c.name: width + i for i, c in enumerate(PRIVILEGED_COMPONENTS)}
    parts = [obs[..., :width]]
    for _, names in FEATURE_SETS[1 : upto + 1]:
        for name in names:
            x = obs[..., index[name]]
            parts += [np.sin(x)[..., None], np.cos(x)[..., None]] if name in ANGLES else [x[..., None]]
    return np.concatenate(parts, axis=-1)


def split_episodes(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(steps, episodes, k)`` -> the first TRAIN_EPISODES episodes' rows and the rest's."""
    return a[:, :TRAIN_EPISODES].reshape(-1, a.shape[-1]), a[:, TRAIN_EPISODES:].reshape(-1, a.shape[-1])


def fit(train_x, train_y, test_x, test_y, arch: list[int], epochs: int = 40) -> tuple[float, float]:
    # deferred: torch (train extra) is optional
    import torch

    earlier = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        torch.manual_seed(0)
        mu, sd = train_x.mean(0), train_x.std(0) + 1e-8
        xt = torch.tensor((train_x - mu) / sd, dtype=torch.float32)
        yt = torch.tensor(train_y, dtype=torch.float32)
        xv = torch.tensor((test_x - mu) / sd, dtype=torch.float32)
        yv = torch.tensor(test_y, dtype=torch.float32)
        layers, width = [], xt.shape[1]
        for h in arch:
            layers += [torch.nn.Linear(width, h), torch.nn.Tanh()]
            width = h
        net = torch.nn.Sequential(*layers, torch.nn.Linear(width, 2))
        optimiser = torch.optim.Adam(net.parameters(), 1e-3)
        rng = np.random.default_rng(0)
        for _ in range(epochs):
            order = torch.as_tensor(rng.permutation(len(xt)))
            for start in range(0, len(xt), 256):
                idx = order[start : start + 256]
                loss = ((net(xt[idx]) - yt[idx]) ** 2).mean()
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
        with torch.no_grad():
            return float(((net(xt) - yt) ** 2).mean()), float(((net(xv) - yv) ** 2).mean())
    finally:
        torch.set_num_threads(earlier)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="JSON file for the results")
    args = parser.parse_args()
    t0 = time.perf_counter()
    obs, actions, width = collect()
    rows = []
    for upto, (label, _) in enumerate(FEATURE_SETS):
        x = features(obs, width, upto)
        (tx, vx), (ty, vy) = split_episodes(x), split_episodes(actions)
        for arch in ([64, 64], [256, 256]):
            train, test = fit(tx, ty, vx, vy, arch)
            rows.append(
                {
                    "features": label,
                    "inputs": int(x.shape[-1]),
                    "network": arch,
                    "train_mse": train,
                    "test_mse": test,
                }
            )
            print(
                f"| {label} | {x.shape[-1]} | {'-'.join(map(str, arch))} | {train:.4f} | {test:.4f} |",
                flush=True,
            )
    result = {
        "episodes": EPISODES,
        "train_episodes": TRAIN_EPISODES,
        "rows": rows,
        "wall_time_s": time.perf_counter() - t0,
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
