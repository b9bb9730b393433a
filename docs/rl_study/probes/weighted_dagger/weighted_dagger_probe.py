"""Probe (issue 22, session 9): DAgger with a transient-weighted least-squares fit.

    PYTHONPATH=. python docs/rl_study/probes/weighted_dagger/weighted_dagger_probe.py SEED W

``configs/dagger/vibrobot_history.yaml``'s run of seed ``SEED`` into
``runs/weighted_dagger_W<W>_seed<SEED>``, with the squared action error of every label weighted
by ``1 + W min(|e|, 1)`` (normalised to mean 1), ``e`` the observed tracking error, so that the
transients, where the suite's error accrues, count more.  It replaces the module's fit for this
process only: a probe, not a library option.  The logs of seeds 0 and 1 with ``W = 3`` are
beside this file (docs/rl_study.md, "Levers tried in session 9").
"""

import sys

import numpy as np

import agents.rl.dagger as dagger
from vibrobot_env.envs.data_contract import OBS_TRACKING_ERROR


def weighted_fit(torch, student, data, settings, rng, weight):
    """agents.rl.dagger's least-squares fit with the per-label weights."""
    policy = student.model.policy
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    optimiser = torch.optim.Adam(params, lr=settings.learning_rate)
    x = torch.as_tensor(student.normalize(data.obs))
    y = torch.as_tensor(np.clip(data.actions, -1.0, 1.0), dtype=torch.float32)
    w = 1.0 + weight * np.minimum(np.abs(data.obs[:, OBS_TRACKING_ERROR].astype(np.float64)), 1.0)
    w = torch.as_tensor(w / w.mean(), dtype=torch.float32)
    n = len(data)
    loss_value = float("nan")
    policy.train()
    for _ in range(settings.epochs):
        order = torch.as_tensor(rng.permutation(n))
        total = 0.0
        for start in range(0, n, settings.batch_size):
            idx = order[start : start + settings.batch_size]
            features = policy.extract_features(x[idx], policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
            loss = torch.mean(w[idx, None] * (mean - y[idx]) ** 2)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        loss_value = total / n
    policy.eval()
    student.actor = None
    return loss_value


def main() -> None:
    seed, weight = int(sys.argv[1]), float(sys.argv[2])
    dagger._fit = lambda torch, student, data, settings, rng: weighted_fit(  # the probe's patch
        torch, student, data, settings, rng, weight
    )
    spec = dagger.load_dagger_file("vibrobot_history")
    out = f"runs/weighted_dagger_W{weight:g}_seed{seed}"
    dagger.distil(spec.student, out, spec.settings, teacher=dagger.TEACHERS[spec.teacher], seed=seed)


if __name__ == "__main__":
    main()
