"""A signed-phase head for the student (issue 22, session 10): behaviour cloning of the
oracle with the action as one number ``u = sign (a0 + 1) / 2`` (so that averaging a brake at
phi0 = 0 and a reversal at phi0 = pi gives a half reversal, not an undecided sign), against
the two-component head ``(a0, direction)`` of the DAgger students.

    python docs/rl_study/probes/signed_head/signed_head_probe.py \\
        --out docs/rl_study/probes/signed_head/results.json

Both are 64-64 tanh networks fitted (40 epochs of Adam, two seeds) on the imitation probe's 64
oracle episodes (``scripts/imitation_probe.py``: the history student's inputs, without the
target age), then run alone and switched with the feedback controller (20 intervals,
bumpless, the amplitude guard) on the tuning scenarios.  Behaviour cloning only (no DAgger
iterations), so the errors are above the DAgger students'; the comparison is between heads.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[4]
sys.path.insert(0, str(ROOT / "scripts"))
import imitation_probe as ip  # noqa: E402
import switched_student as ss  # noqa: E402

from agents.controllers.base import BasePolicy  # noqa: E402
from agents.rl.hyperparams import load_hyperparams  # noqa: E402
from agents.rl.switched import SELECTED_AMPLITUDE_GUARD, SwitchedPolicy  # noqa: E402

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--out", required=True)
args = parser.parse_args()
obs, actions, width, _, _ = ip.collect()
width -= 1  # leave out the target age (the last deployable column)
x = obs[..., :width].reshape(-1, width)
y = actions.reshape(-1, 2)
hp = load_hyperparams("vibrobot_history")
OVR = {"observation": hp.env_config["observation"]}


def fit(x, y, epochs=40, seed=0):
    torch.manual_seed(seed)
    mu, sd = x.mean(0), x.std(0) + 1e-8
    xt = torch.tensor((x - mu) / sd, dtype=torch.float32)
    yt = torch.tensor(y, dtype=torch.float32)
    net = torch.nn.Sequential(
        torch.nn.Linear(x.shape[1], 64),
        torch.nn.Tanh(),
        torch.nn.Linear(64, 64),
        torch.nn.Tanh(),
        torch.nn.Linear(64, y.shape[1]),
    )
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    rng = np.random.default_rng(seed)
    for _ in range(epochs):
        order = torch.as_tensor(rng.permutation(len(xt)))
        for s in range(0, len(xt), 256):
            i = order[s : s + 256]
            loss = ((net(xt[i]) - yt[i]) ** 2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    return net, mu, sd


class Cloned(BasePolicy):
    def __init__(self, net, mu, sd, signed):
        self.net, self.mu, self.sd, self.signed = net, mu, sd, signed
        self.obs_sizes = (width,)

    @property
    def env_overrides(self):
        return OVR

    def _act(self, obs, state, deterministic):
        with torch.no_grad():
            out = (
                self.net(torch.tensor((obs - self.mu) / self.sd, dtype=torch.float32))
                .numpy()
                .astype(np.float64)
            )
        if self.signed:
            u = np.clip(out[:, 0], -1, 1)
            a = np.stack([2 * np.abs(u) - 1, np.where(u >= 0, 1.0, -1.0)], axis=1)
        else:
            a = np.stack([np.clip(out[:, 0], -1, 1), np.where(out[:, 1] >= 0, 1.0, -1.0)], axis=1)
        return a.astype(np.float32), None


torch.set_num_threads(1)
u = y[:, 1] * (np.clip(y[:, 0], -1, 1) + 1) / 2
res = {}
for seed in (0, 1):
    for name, target, signed in (("a0,d", y, False), ("signed", u[:, None], True)):
        net, mu, sd = fit(x, target, seed=seed)
        pol = Cloned(net, mu, sd, signed)
        alone = ss.tuning_error(SwitchedPolicy(pol, 1000))
        sw = ss.tuning_error(SwitchedPolicy(pol, 20, bumpless=True, amplitude_guard=SELECTED_AMPLITUDE_GUARD))
        res[f"{name} seed{seed}"] = (alone, sw)
        print(name, seed, "alone", round(alone, 4), "switched", round(sw, 4), flush=True)
Path(args.out).write_text(json.dumps(res, indent=1) + "\n")
