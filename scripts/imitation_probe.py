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

   Two more rows add the env's target age (``observation.target_age``: the intervals since the
   target last changed, deployable) to the first two sets (session 10).

   The mean squared error on the other 16 episodes says how much of the teacher's action each
   adds.  If the error stays where it is with everything, the teacher's labels are not a
   function of the state: the plan search's ties and its memory (a re-plan happens only at a
   target change) make them so, and no student input can remove that.
3. A deterministic teacher (session 10): the oracle with its random refinement off
   (``refine_passes`` and ``transient_samples`` 0: the structured plans, the warm start and its
   local variants only) on the same episodes; its own error and its labels' predictability
   from the first feature set.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from agents.controllers.mpc_common import MPCSettings
from agents.controllers.mpc_oracle import MPCOracle
from agents.rl.dagger import DAGGER_SEED, collect_labels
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
#: The deterministic teacher's settings (step 3).
STRUCTURED = {"refine_passes": 0, "transient_samples": 0}


def collect(settings: dict | None = None) -> tuple[np.ndarray, np.ndarray, int, float, float]:
    """The oracle (with ``settings`` for its :class:`MPCSettings`) alone on the probe's
    episodes: rows ``(steps, episodes, k)`` (the deployable observation with the target age
    last, then the privileged part), its actions, the deployable width, its mean error and
    the labelling time [s]."""
    hp = load_hyperparams("vibrobot_history")
    extra = {"privileged": {"enabled": True}, "target_age": {"enabled": True}}
    config = deep_merge(hp.env_config, {"observation": extra})
    engine = VibroBotEngine(EPISODES, config)
    for j in range(EPISODES):
        engine.reset_one(j, seed=DAGGER_SEED + 100_000 * PROBE_SEED + j)
    teacher = MPCOracle.from_engine(engine, settings=MPCSettings(**(settings or {})))
    t0 = time.perf_counter()
    data, error = collect_labels(engine, teacher, None, 1.0, np.random.default_rng(0))
    seconds = time.perf_counter() - t0
    width = data.obs.shape[1] - len(PRIVILEGED_COMPONENTS)
    steps = len(data) // EPISODES
    if steps * EPISODES != len(data):
        raise RuntimeError("an episode ended at the envelope: the rows are not (steps, episodes)")
    return (
        data.obs.astype(np.float64).reshape(steps, EPISODES, -1),
        np.clip(data.actions, -1, 1).reshape(steps, EPISODES, 2),
        width,
        error,
        seconds,
    )


def features(obs: np.ndarray, width: int, upto: int, target_age: bool = False) -> np.ndarray:
    """Feature set ``upto`` of :data:`FEATURE_SETS` (``width``: the deployable width, the
    target age its last column), with or without the target age."""
    index = {c.name: width + i for i, c in enumerate(PRIVILEGED_COMPONENTS)}
    parts = [obs[..., : width if target_age else width - 1]]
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
    obs, actions, width, teacher_error, label_time = collect()
    rows = []
    runs = [(upto, label, False, ([64, 64], [256, 256])) for upto, (label, _) in enumerate(FEATURE_SETS)]
    runs += [(upto, FEATURE_SETS[upto][0] + " + target age", True, ([64, 64],)) for upto in (0, 1)]
    for upto, label, target_age, archs in runs:
        x = features(obs, width, upto, target_age)
        (tx, vx), (ty, vy) = split_episodes(x), split_episodes(actions)
        for arch in archs:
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
    teachers = [{"teacher": "oracle", "error": teacher_error, "label_time_s": label_time}]
    s_obs, s_actions, s_width, s_error, s_time = collect(STRUCTURED)
    (tx, vx), (ty, vy) = split_episodes(features(s_obs, s_width, 0)), split_episodes(s_actions)
    train, test = fit(tx, ty, vx, vy, [64, 64])
    teachers.append(
        {
            "teacher": "oracle, refinement off",
            "settings": STRUCTURED,
            "error": s_error,
            "label_time_s": s_time,
            "train_mse": train,
            "test_mse": test,
        }
    )
    for t in teachers:
        print(
            f"teacher {t['teacher']}: error {t['error']:.4f}, labelling {t['label_time_s']:.0f} s", flush=True
        )
    print(f"refinement off, {FEATURE_SETS[0][0]}: train {train:.4f}, test {test:.4f}", flush=True)
    result = {
        "episodes": EPISODES,
        "train_episodes": TRAIN_EPISODES,
        "rows": rows,
        "teachers": teachers,
        "wall_time_s": time.perf_counter() - t0,
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
