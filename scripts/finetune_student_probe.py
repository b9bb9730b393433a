"""Probe (issue 22): PPO fine-tuning of a DAgger student, measured on the validation episodes.

    python scripts/finetune_student_probe.py STUDENT.zip TIMESTEPS LOG_STD LEARNING_RATE \\
        CRITIC_WARMUP CONTROL_CHANGE_WEIGHT [SEED]

The student (an ordinary PPO zip written by ``agents.rl.dagger.distil``, with its observation
statistics, here ``configs/dagger/vibrobot_history.yaml``'s) is copied into a PPO of its
hyperparameter file on 16 envs of its training env (the control-change penalty set to
CONTROL_CHANGE_WEIGHT), with the observation statistics frozen, its exploration noise set to
``exp(LOG_STD)``, a constant LEARNING_RATE and, first, CRITIC_WARMUP steps that train the
critic alone (the student has none).  Every 50 000 steps it prints the deterministic
student's validation error (16 and 32 of the evaluation callback's episodes, the logged
DAgger validation's measure).  Logs of the two committed runs: docs/rl_study/probes/finetune_*.log.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def main(argv: list[str]) -> None:
    # deferred only to keep --help fast; torch and stable-baselines3 are the train extra
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.dagger import Student, load_dagger_file, validation_error
    from agents.rl.model_files import load_model, normalization_from_metadata, read_metadata
    from agents.rl.sb3_vec_env import make_sb3_vec_env
    from vibrobot_env.files import deep_merge

    src, total, log_std, lr, warm, weight = (
        argv[0],
        int(argv[1]),
        float(argv[2]),
        float(argv[3]),
        int(argv[4]),
        float(argv[5]),
    )
    seed = int(argv[6]) if len(argv) > 6 else 0
    hp = load_dagger_file("vibrobot_history").student
    cfg = deep_merge(hp.env_config, {"reward": {"control_change_weight": weight}})
    eval_cfg = deep_merge(hp.env_config, {"reward": {"control_change_weight": 0.0}})
    norm = normalization_from_metadata(read_metadata(src), source=src)
    student_model, _ = load_model(src, device="cpu")
    venv = VecNormalize(
        make_sb3_vec_env(16, cfg, seed=1000 + seed),
        training=False,
        norm_obs=True,
        norm_reward=False,
        clip_obs=norm.clip_obs,
    )
    venv.obs_rms.mean, venv.obs_rms.var = norm.mean.copy(), norm.var.copy()
    model = PPO(hp.policy, venv, seed=seed, device="cpu", **{**hp.algo_kwargs, "learning_rate": lr})
    model.policy.load_state_dict(student_model.policy.state_dict())
    with torch.no_grad():
        model.policy.log_std.fill_(log_std)

    def validation(n: int) -> float:
        return validation_error(Student(model, norm.mean, norm.var, norm.clip_obs).act, eval_cfg, n)[0]

    print(f"start: validation {validation(16):.4f} (16), {validation(32):.4f} (32)", flush=True)
    policy = model.policy
    actor = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters(), policy.log_std]
    if warm:
        for p in actor:
            p.requires_grad_(False)
        model.learn(warm, reset_num_timesteps=False)
        for p in actor:
            p.requires_grad_(True)
    done, t0 = 0, time.time()
    while done < total:
        model.learn(50_000, reset_num_timesteps=False)
        done += 50_000
        print(
            f"{done} steps, {time.time() - t0:.0f} s: validation {validation(16):.4f} (16), "
            f"{validation(32):.4f} (32), log_std {np.round(policy.log_std.detach().numpy(), 3)}",
            flush=True,
        )


if __name__ == "__main__":
    main(sys.argv[1:])
