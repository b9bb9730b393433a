"""VibroBot-v0 (the first build, kept bit for bit): registration, spaces, checkers, determinism,
physics consistency, bad input.  VibroBot-v1's own contract is in test_env_v1.py."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import vibrobot_env
from vibrobot_env import VibroParams, simulate
from vibrobot_env.config import load_config, make_config
from vibrobot_env.envs.vector import VibroBotVectorEnv
from vibrobot_env.envs.vibrobot import VibroBotEnv, action_to_controls, controls_to_action

ENV_ID = "vibrobot_env/VibroBot-v0"


def rollout(env, actions, seed, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    rewards, infos = [], []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append(obs)
        rewards.append(r)
        infos.append(info)
    return np.array(out), np.array(rewards), infos


def random_actions(n, seed=123):
    return np.random.default_rng(seed).uniform(-1, 1, (n, 2)).astype(np.float32)


# ----------------------------------------------------------------------------- registration
def test_make_without_prior_import():
    code = (
        "import gymnasium as gym, sys\n"
        "env = gym.make('vibrobot_env:vibrobot_env/VibroBot-v0')\n"
        "env.reset(seed=0); env.step(env.action_space.sample())\n"
        "assert 'torch' not in sys.modules and 'stable_baselines3' not in sys.modules\n"
        "print('ok')\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_register_twice_is_harmless():
    vibrobot_env.register_envs()
    vibrobot_env.register_envs()
    assert ENV_ID in gym.registry
    assert isinstance(gym.make(ENV_ID).unwrapped, VibroBotEnv)


def test_make_vec_returns_native_vector_env():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv, VibroBotVectorEnv)
    obs, info = venv.reset(seed=0)
    assert obs.shape == (3, 8)
    assert info["target"].shape == (3,)


# ----------------------------------------------------------------------------- spaces, checkers
def test_spaces_and_types():
    env = gym.make(ENV_ID)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (8,)
    assert env.observation_space.contains(obs)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert type(r) is float and type(term) is bool and type(trunc) is bool
    assert env.observation_space.contains(obs)
    for key in (
        "time",
        "X",
        "mean_velocity",
        "target",
        "phase_shift",
        "detuning_sign",
        "stuck_fraction",
        "amplitude",
    ):
        assert key in info


@pytest.mark.parametrize("env_id", [ENV_ID, vibrobot_env.ENV_ID])
def test_gymnasium_env_checker_passes_without_warnings(env_id):
    env = gym.make(env_id).unwrapped  # making v0 warns that it is out of date, as it should
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env)


@pytest.mark.parametrize("version", [0, 1])
def test_sb3_env_checker_passes_without_warnings(version):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_checker.check_env(VibroBotEnv(version=version), warn=True)


# ----------------------------------------------------------------------------- determinism
def test_seeding_is_deterministic():
    acts = random_actions(30)
    o1, r1, _ = rollout(gym.make(ENV_ID), acts, seed=7)
    o2, r2, _ = rollout(gym.make(ENV_ID), acts, seed=7)
    o3, _, _ = rollout(gym.make(ENV_ID), acts, seed=8)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    assert not np.array_equal(o1[:, 1], o3[:, 1])  # another seed draws other targets


def test_single_vector_and_sb3_adapter_agree_exactly():
    cfg = {
        "version": 0,
        "max_episode_steps": 12,
        "domain_randomization": {"eps": [0.045, 0.06]},
        "observation_noise": {"velocity": 0.01},
    }
    n, seed, steps = 3, 11, 30
    acts = random_actions(steps * n, seed=5).reshape(steps, n, 2)
    # reference: single envs, reset by hand after truncation (no seed: the rng continues)
    singles = []
    for i in range(n):
        env = VibroBotEnv(version=0, config=cfg)
        obs, _ = env.reset(seed=seed + i)
        seq = [obs]
        for k in range(steps):
            obs, r, _, trunc, _ = env.step(acts[k, i])
            seq.append((obs, r))
            if trunc:
                obs, _ = env.reset()
                seq.append(obs)
        singles.append(seq)
    # native vector env, NEXT_STEP autoreset: the step after truncation is a reset step
    # (the reset step consumes no action from the copy's own sequence)
    venv = VibroBotVectorEnv(n, config=cfg, version=0)
    obs, _ = venv.reset(seed=seed)
    vec = [[obs[i]] for i in range(n)]
    prev_trunc = np.zeros(n, dtype=bool)
    used = np.zeros(n, dtype=int)
    for _ in range(steps + 3):
        batch = np.zeros((n, 2), dtype=np.float32)  # ignored for resetting copies
        for i in range(n):
            if not prev_trunc[i] and used[i] < steps:
                batch[i] = acts[used[i], i]
        obs, r, _, trunc, _ = venv.step(batch)
        for i in range(n):
            if prev_trunc[i]:
                vec[i].append(obs[i])
            elif used[i] < steps:
                vec[i].append((obs[i], r[i]))
                used[i] += 1
        prev_trunc = trunc
    # SB3 adapter (same-step reset)
    from agents.rl.sb3_vec_env import VibroBotSB3VecEnv

    sb3 = VibroBotSB3VecEnv(n, config=cfg)
    sb3.seed(seed)
    obs = sb3.reset()
    sbs = [[obs[i]] for i in range(n)]
    for k in range(steps):
        obs, r, done, infos = sb3.step(acts[k])
        for i in range(n):
            if done[i]:
                sbs[i].append((infos[i]["terminal_observation"], r[i]))
                sbs[i].append(obs[i])
            else:
                sbs[i].append((obs[i], r[i]))

    def flat(seq, reward_type=float):
        out = []
        for item in seq:
            if isinstance(item, tuple):
                out.extend([*item[0].tolist(), float(reward_type(item[1]))])
            else:
                out.extend(item.tolist())
        return out

    for i in range(n):
        ref = flat(singles[i])
        got_vec = flat(vec[i])
        got_sb3 = flat(sbs[i])
        assert got_vec[: len(ref)] == ref
        ref32 = flat(singles[i], np.float32)  # SB3 VecEnvs return float32 rewards
        assert got_sb3 == ref32[: len(got_sb3)]


# ----------------------------------------------------------------------------- physics
def test_reward_matches_direct_simulation():
    """Constant controls from a state already at phi0 = pi: the env's interval mean velocities
    and rewards equal those of one long `simulate` of the same controls."""
    params = VibroParams.prototype()
    env = VibroBotEnv(version=0, config={"max_episode_steps": 20})
    target = 1.0
    obs, _ = env.reset(seed=0, options={"state": [0, 0, 0, 0, 0.0, math.pi], "target_schedule": target})
    n = 15
    rewards, vels = [], []
    for _ in range(n):
        obs, r, _, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
        rewards.append(r)
        vels.append(info["mean_velocity"])
    period = params.excitation_period(+1)
    steps = env.config["periods_per_step"]
    t = np.arange(n + 1) * steps * period
    traj = simulate(params, math.pi, +1, t)
    v_ref = np.diff(traj.X) / np.diff(t)
    np.testing.assert_allclose(vels, v_ref, rtol=1e-9, atol=1e-9)
    v_top = env.engine.scales.velocity
    np.testing.assert_allclose(rewards, -np.abs(v_ref - target) / v_top, rtol=1e-9, atol=1e-9)
    assert obs[0] == pytest.approx(v_ref[-1] / v_top, rel=1e-6)


def test_phase_continuity_and_bounded_slew():
    env = VibroBotEnv(version=0, config={"phase_slew": 0.05, "max_episode_steps": 50})
    env.reset(seed=0)
    params = env.params
    nu = params.rotor_speed(+1)
    duration = env.config["periods_per_step"] * 2 * math.pi / nu
    st_before = env.engine.states[0].copy()
    env.step(np.array([0.0, 1.0], dtype=np.float32))  # command phi0 = pi/2 from 0
    st_after = env.engine.states[0]
    # rotor 1 keeps its nominal speed: its angle advances by exactly nu * T (mod 2 pi)
    d1 = (st_after[4] - st_before[4] - nu * duration) % (2 * math.pi)
    assert min(d1, 2 * math.pi - d1) < 1e-9
    # the phase shift moved towards pi/2 by at most slew * T
    moved = (st_after[5] - st_after[4]) % (2 * math.pi)
    moved = min(moved, 2 * math.pi - moved)
    assert moved <= 0.05 * duration + 1e-9
    assert moved == pytest.approx(min(math.pi / 2, 0.05 * duration), abs=1e-9)
    # speed-up is capped by the no-lift-off condition (9); every rotor speed satisfies it
    up_cap = 0.98 * (params.max_rotor_speed - nu)
    assert params.alpha * (nu + up_cap) ** 2 <= 1.0


def test_sign_flip_reverses_motion():
    env = VibroBotEnv(version=0, config={"max_episode_steps": 40})
    env.reset(seed=0, options={"state": [0, 0, 0, 0, 0, math.pi]})
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert info["mean_velocity"] > 1.0
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([1.0, -1.0], dtype=np.float32))
    assert info["mean_velocity"] < -1.0 and info["detuning_sign"] == -1


def test_truncation_after_max_episode_steps():
    env = gym.make(ENV_ID, config={"max_episode_steps": 4})
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[3] for _ in range(4)]
    assert flags == [False, False, False, True]


def test_target_kinds_and_user_schedule():
    env = VibroBotEnv(
        version=0,
        config={"target": {"kind": "steps", "n_changes": 3, "min_hold": 10}, "max_episode_steps": 100},
    )
    env.reset(seed=2)
    tg = env.engine.targets[0]
    changes = np.flatnonzero(np.diff(tg) != 0)
    assert 1 <= changes.size <= 3 and np.diff(np.r_[0, changes + 1, 100]).min() >= 10
    lo, hi = env.engine.target_range
    assert lo < 0 < hi and tg.min() >= lo and tg.max() <= hi
    env.reset(options={"target_schedule": [(0, 1.0), (30, -1.5)]})
    assert env.engine.targets[0, 29] == 1.0 and env.engine.targets[0, 30] == -1.5
    env2 = VibroBotEnv(version=0, config={"target": {"kind": "schedule"}})
    with pytest.raises(ValueError, match="target_schedule"):
        env2.reset(seed=0)
    const = VibroBotEnv(version=0, config={"target": {"kind": "constant"}})
    const.reset(seed=1)
    assert np.ptp(const.engine.targets[0]) == 0.0


def test_domain_randomization_changes_plant_per_episode():
    env = VibroBotEnv(version=0, config={"domain_randomization": {"eps": [0.04, 0.06], "beta": [4, 5]}})
    env.reset(seed=0)
    p1 = env.engine.episode_params[0]
    env.reset()
    p2 = env.engine.episode_params[0]
    assert p1 != p2 and 0.04 <= p1.eps <= 0.06 and 4 <= p2.beta <= 5


# ----------------------------------------------------------------------------- actions
def test_action_helpers_round_trip():
    for phase in (0.0, 0.3, math.pi / 2, math.pi):
        for sign in (1, -1):
            a = controls_to_action(phase, sign)
            p, s = action_to_controls(a)
            assert p == pytest.approx(phase, abs=1e-6) and s == sign
    assert action_to_controls([5.0, 0.0]) == (math.pi, 1)
    with pytest.raises(ValueError, match="phase_shift"):
        controls_to_action(4.0, 1)


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [0.0, -np.inf]])
def test_non_finite_action_raises(bad):
    env = VibroBotEnv(version=0)
    env.reset(seed=0)
    state = env.engine.states[0].copy()
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array(bad))
    np.testing.assert_array_equal(env.engine.states[0], state)  # nothing lost


@pytest.mark.parametrize("bad", [[0.0], [0.0, 0.0, 0.0], [[0.0, 0.0]]])
def test_wrong_action_shape_raises(bad):
    env = VibroBotEnv(version=0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array(bad))


def test_out_of_range_action_is_clipped():
    o1, r1, _ = rollout(VibroBotEnv(version=0), [np.array([7.0, 3.0])] * 3, seed=0)
    o2, r2, _ = rollout(VibroBotEnv(version=0), [np.array([1.0, 0.5])] * 3, seed=0)
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    ("override", "message"),
    [
        ({"periods_per_stpe": 3}, "periods_per_stpe"),
        ({"target": {"kindd": "x"}}, "target.kindd"),
        ({"periods_per_step": 2.5}, "periods_per_step"),
        ({"periods_per_step": 0}, "periods_per_step"),
        ({"target": {"kind": "sine"}}, "target.kind"),
        ({"target": {"range": [2, 1]}}, "target.range"),
        ({"reward": {"control_change_weight": -1}}, "reward.control_change_weight"),
        ({"plant": {"alpha": 0.6}}, "plant"),
        ({"phase_slew": "fast"}, "phase_slew"),
        ({"domain_randomization": {"alpha": [0.3, 0.9]}}, "domain_randomization"),
    ],
)
def test_bad_config_names_the_key(override, message):
    with pytest.raises(ValueError, match=message):
        VibroBotEnv(version=0, config=override)


def test_yaml_configs_load(tmp_path):
    for name in ("default_v0", "domain_randomized", "one_period"):
        cfg = load_config(f"configs/env/{name}.yaml", version=0)
        VibroBotEnv(version=0, config=cfg)
    assert load_config("configs/env/default.yaml") == make_config()
    assert load_config("configs/env/default_v0.yaml") == make_config(version=0)
    bad = tmp_path / "bad.yaml"
    bad.write_text("env:\n  target: {kind: constant, hold: 3}\n")
    with pytest.raises(ValueError, match="target.hold"):
        load_config(bad)
    with pytest.raises(ValueError, match="cannot read"):
        load_config(tmp_path / "missing.yaml")


def test_physical_plant_config():
    env = VibroBotEnv(
        version=0, config={"plant": {"physical": {"M": 0.1, "m": 0.03, "l": 0.03, "omega": 25.0, "k": 0.1}}}
    )
    assert env.params == VibroParams.prototype()


def test_bad_reset_options():
    env = VibroBotEnv(version=0)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"targets": 1.0})
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"state": [0, 0, np.nan, 0, 0, 0]})
    with pytest.raises(ValueError, match="target_schedule"):
        env.reset(options={"target_schedule": [np.nan]})


# ----------------------------------------------------------------------------- pickling, render
def test_pickling_preserves_the_episode():
    env = VibroBotEnv(version=0)
    env.reset(seed=4)
    env.step(np.array([0.5, 1.0]))
    clone = pickle.loads(pickle.dumps(env))
    a = np.array([0.2, -1.0], dtype=np.float32)
    o1 = env.step(a)[0]
    o2 = clone.step(a)[0]
    np.testing.assert_array_equal(o1, o2)


def test_subproc_vec_env_works():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = make_vec_env(
        VibroBotEnv, n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, vec_env_kwargs={"start_method": "fork"}
    )
    try:
        obs = venv.reset()
        obs, r, done, info = venv.step(np.zeros((2, 2), dtype=np.float32))
        assert obs.shape == (2, 8) and np.isfinite(r).all()
    finally:
        venv.close()


def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array", config={"render": {"width": 320, "height": 200}})
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (200, 320, 3)
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3  # something was drawn


def test_record_video_wrapper(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = gym.make(
        ENV_ID,
        render_mode="rgb_array",
        config={"max_episode_steps": 6, "render": {"width": 160, "height": 96}},
    )
    folder = tmp_path / "videos"
    env = RecordVideo(env, str(folder), episode_trigger=lambda ep: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(6):
        env.step(env.action_space.sample())
    env.close()
    videos = list(folder.glob("*.mp4"))
    assert videos and videos[0].stat().st_size > 0


def test_render_human_shows_frames_in_a_pygame_window(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make(
        ENV_ID, render_mode="human", config={"max_episode_steps": 3, "render": {"width": 160, "height": 96}}
    )
    env.reset(seed=0)
    window = env.unwrapped._window
    assert window is not None and window._screen is not None  # reset rendered
    for _ in range(3):
        env.step(np.array([1.0, 1.0], dtype=np.float32))
    assert window._screen.get_size() == (160, 96)
    assert env.render() is None  # human mode returns nothing
    env.close()
    assert window._screen is None


def test_render_human_without_pygame_is_refused_at_make(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pygame(name, *args, **kwargs):
        if name == "pygame" or name.startswith("pygame."):
            raise ImportError("no pygame here")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    with pytest.raises(gym.error.DependencyNotInstalled, match=r"vibrobot\[human\]"):
        gym.make(ENV_ID, render_mode="human")


def test_config_by_packaged_name_or_path(tmp_path):
    by_name = gym.make(ENV_ID, config="domain_randomized").unwrapped.config
    assert by_name["domain_randomization"]["eps"] == [0.042, 0.063]
    path = tmp_path / "mine.yaml"
    path.write_text("env:\n  periods_per_step: 2\n")
    assert gym.make(ENV_ID, config=str(path)).unwrapped.config["periods_per_step"] == 2
    with pytest.raises(ValueError, match="config must be a mapping"):
        gym.make(ENV_ID, config=3)


def test_render_draws_nothing_outside_its_primitives():
    """A tick left of the frame must not paint the whole row (a negative slice end wraps)."""
    from vibrobot_env.envs.render import Renderer

    r = Renderer({"width": 480, "height": 320, "history": 10}, 3.1, 25.0)
    state = np.zeros(8)
    state[:2] = 3.3  # the first tick falls left of the frame
    img = r.draw(state, None)
    row = img[int(320 * 0.55) - 12 + 5]
    painted = (row != np.array([250, 250, 247])).any(axis=1).sum()
    assert painted < 40  # a dozen 2-px ticks, not a band
