"""Issue 22's env options (vibrobot_env.envs.options): observation history, privileged
information, velocity action.

References are independent of the option under test: the same seed and actions on an env
without it (whose observations, engine state and applied controls are read directly), the
exact map's own inverse (``VelocityMap.controls_for``) and the controllers' numpy
``TabulatedInverse``; bit-identity across the single env, the native vector env and the SB3
adapter is checked on every option combination.
"""

from __future__ import annotations

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agents.controllers.model_based import TabulatedInverse
from vibrobot_env import ENV_ID
from vibrobot_env.envs import data_contract
from vibrobot_env.envs.data_contract import O_PHASE_COMMAND, OBS_LAYOUT, PRIVILEGED_LAYOUT
from vibrobot_env.envs.vector import VibroBotVectorEnv
from vibrobot_env.envs.vibrobot import VibroBotEnv
from vibrobot_env.exact_map import exact_velocity_map

NOISY = {"observation_noise": {"velocity": 0.05, "amplitude": 0.05}}
DR = {"domain_randomization": {"eps": [0.045, 0.06], "beta": [4.0, 4.8]}}
SEED = 5
SLOW = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def cfg(history=0, privileged=False, velocity=False, error_integral=False, base=None, target_age=0):
    out = copy.deepcopy(base) if base else {}
    obs = out.setdefault("observation", {})
    if target_age:
        obs["target_age"] = {"enabled": True, "limit": target_age}
    if history:
        obs["history"] = {"enabled": True, "length": history}
    if privileged:
        obs["privileged"] = {"enabled": True}
    if error_integral:
        obs["error_integral"] = {"enabled": True}
    if velocity:
        out["action"] = {"mode": "velocity"}
    return out


def controls_action(k: int) -> np.ndarray:
    return np.array([math.sin(0.7 * k) * 1.3, 1.0 if k % 5 else -0.5], dtype=np.float32)


def velocity_action(k: int) -> np.ndarray:
    return np.array([0.4 + 0.5 * math.sin(0.5 * k)], dtype=np.float32)


def rollout(env, steps, policy, seed=SEED):
    obs, _ = env.reset(seed=seed)
    rows = [(obs, None, None)]
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(policy(k))
        rows.append((obs, reward, info))
        if terminated or truncated:
            break
    return rows


# ---------------------------------------------------------------------------- off by default
def test_defaults_are_off_and_the_spaces_unchanged():
    env = VibroBotEnv()
    assert env.observation_space == gym.spaces.Box(data_contract.OBS_LOW, data_contract.OBS_HIGH)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.obs_components == OBS_LAYOUT and env.obs_layout_version == 1
    assert env.privileged_components == ()
    # the option keys are optional: a config (and a model file recording it) stays as it was
    assert set(env.config["observation"]) == {"error_integral"} and "action" not in env.config
    on = VibroBotEnv(cfg(3, True, True)).config
    assert on["observation"]["history"] == {"enabled": True, "length": 3}
    assert on["observation"]["privileged"] == {"enabled": True} and on["action"] == {"mode": "velocity"}
    assert VibroBotEnv({"observation": {"history": {"enabled": True}}}).config["observation"]["history"] == {
        "enabled": True,
        "length": 4,
    }


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"observation": {"history": {"enabled": True, "length": 0}}}, "observation.history.length"),
        ({"observation": {"history": {"enabled": True, "length": 65}}}, "observation.history.length"),
        ({"observation": {"history": {"enabled": True, "length": 2.5}}}, "observation.history.length"),
        ({"observation": {"history": {"enabled": "yes"}}}, "observation.history.enabled"),
        ({"observation": {"history": {"size": 3}}}, "observation.history.size"),
        ({"observation": {"privileged": {"enabled": 1}}}, "observation.privileged.enabled"),
        ({"observation": {"privileged": True}}, "observation.privileged"),
        ({"action": {"mode": "torque"}}, "action.mode"),
        ({"action": {"mode": None}}, "action.mode"),
        ({"action": {"kind": "velocity"}}, "action.kind"),
        ({"observation": {"histroy": {"enabled": True}}}, "observation.histroy"),
        ({"observation": {"target_age": {"enabled": True, "limit": 0}}}, "observation.target_age.limit"),
        ({"observation": {"target_age": {"enabled": True, "limit": 10_001}}}, "observation.target_age.limit"),
        ({"observation": {"target_age": {"enabled": True, "limit": 3.5}}}, "observation.target_age.limit"),
        ({"observation": {"target_age": {"enabled": "on"}}}, "observation.target_age.enabled"),
        ({"observation": {"target_age": {"cap": 3}}}, "observation.target_age.cap"),
    ],
)
def test_bad_option_values_are_refused_naming_the_key(overrides, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        VibroBotEnv(overrides)


# ---------------------------------------------------------------------------- history
def expected_history(plain_rows, actions, k, reset_command):
    """The history option's observations from a plain env's observations and the applied
    actions: current, then (o_{t-j}, a_{t-j}) for j = 1..k, padded with (o_0, reset command)."""
    out = []
    for t, (obs, _, _) in enumerate(plain_rows):
        parts = [obs]
        for j in range(1, k + 1):
            if t - j >= 0:
                parts += [plain_rows[t - j][0], actions[t - j]]
            else:
                parts += [plain_rows[0][0], reset_command]
        out.append(np.concatenate(parts).astype(np.float32))
    return out


def applied(action, velocity):
    """The action as the history shows it: a0 clipped, the direction as its sign."""
    a = np.asarray(action, dtype=np.float64)
    if velocity:
        return np.array([min(max(a[0], -1.0), 1.0)], dtype=np.float32)
    return np.array([min(max(a[0], -1.0), 1.0), 1.0 if a[1] >= 0 else -1.0], dtype=np.float32)


@SLOW
@given(
    k=st.integers(1, 5),
    velocity=st.booleans(),
    error_integral=st.booleans(),
    noisy=st.booleans(),
    seed=st.integers(0, 2**16),
)
def test_history_is_the_plain_observations_and_actions(k, velocity, error_integral, noisy, seed):
    base = NOISY if noisy else None
    policy = velocity_action if velocity else controls_action
    plain = rollout(VibroBotEnv(cfg(0, False, velocity, error_integral, base)), 9, policy, seed)
    env = VibroBotEnv(cfg(k, False, velocity, error_integral, base))
    got = rollout(env, 9, policy, seed)
    actions = [applied(policy(t), velocity) for t in range(len(plain) - 1)]
    reset_command = np.array([0.0] if velocity else [-1.0, 1.0], dtype=np.float32)
    expected = expected_history(plain, actions, k, reset_command)
    assert len(got) == len(plain)
    for t, (row, ref) in enumerate(zip(got, expected, strict=True)):
        assert row[0].tobytes() == ref.tobytes(), t
        assert row[1] == plain[t][1] and row[2] == plain[t][2]
    assert env.observation_space.contains(got[-1][0])


def test_history_reset_command_is_the_reset_phase_shift():
    state = [0.0, 1.0, 0.0, 0.0, 0.0, 2.0]  # phi2 - phi1 = 2 rad
    env = VibroBotEnv(cfg(2))
    obs, _ = env.reset(seed=1, options={"state": state})
    m, g = 8, 10
    for j in range(2):
        np.testing.assert_array_equal(obs[m + j * g : m + j * g + m], obs[:m])
        assert obs[m + j * g + m] == np.float32(2.0 * 2.0 / math.pi - 1.0)
        assert obs[m + j * g + m + 1] == 1.0


def test_history_names_and_bounds():
    env = VibroBotEnv(cfg(2, velocity=True, error_integral=True))
    names = env.obs_components
    current = (*OBS_LAYOUT, "error_integral")
    group = lambda j: tuple(f"{n}_lag{j}" for n in (*current, "velocity_command"))  # noqa: E731
    assert names == current + group(1) + group(2)
    layout = data_contract.observation_layout(cfg(2, velocity=True, error_integral=True))
    assert layout.current_size == len(current) == 9
    assert data_contract.observation_layout(cfg(0, velocity=False, error_integral=False)).current_size == 8
    assert env.obs_layout_version == data_contract.OPTIONS_LAYOUT_VERSION == 3
    space = env.observation_space
    assert space.shape == (9 + 2 * 10,)
    np.testing.assert_array_equal(space.low[9:18], space.low[:9])
    assert (space.low[18], space.high[18]) == (-1.0, 1.0)
    assert data_contract.observation_layout(cfg(2, velocity=True, error_integral=True)).components == names
    assert data_contract.observation_space(cfg(2, velocity=True, error_integral=True)) == space
    assert data_contract.observation_space(cfg(1, True)) == VibroBotEnv(cfg(1, True)).observation_space


# ---------------------------------------------------------------------------- target age
def brute_force_age(targets, limit):
    """Intervals each shown target has stayed the same (0 at a change and at reset), capped:
    counted on the plain env's shown targets."""
    ages = [0]
    for t in range(1, len(targets)):
        ages.append(min(ages[-1] + 1, limit) if targets[t] == targets[t - 1] else 0)
    return ages


@SLOW
@given(
    limit=st.integers(1, 40),
    k=st.sampled_from([0, 2]),
    privileged=st.booleans(),
    error_integral=st.booleans(),
    hold=st.integers(1, 6),
    seed=st.integers(0, 2**16),
)
def test_target_age_counts_the_intervals_since_the_target_changed(
    limit, k, privileged, error_integral, hold, seed
):
    """The age is the plain env's shown targets counted by brute force; everything else in
    the row (the observation, its history, the privileged part), the reward and info are the
    plain env's bit for bit."""
    base = {**NOISY, **DR, "target": {"min_hold": hold, "max_hold": hold + 3}}
    plain = VibroBotEnv(cfg(k, privileged, False, error_integral, base))
    env = VibroBotEnv(cfg(k, privileged, False, error_integral, base, target_age=limit))
    assert env.obs_components[-1] == "target_age"
    assert env.obs_components[:-1] == plain.obs_components
    got, ref = rollout(env, 30, controls_action, seed), rollout(plain, 30, controls_action, seed)
    deployable = (lambda o: o["observation"]) if privileged else (lambda o: o)
    shown = [float(deployable(o)[1]) for o, _, _ in ref]
    ages = brute_force_age(shown, limit)
    assert max(ages) > 0 and 0 in ages[1:]  # both branches are exercised
    for t, ((o, r, info), (o_p, r_p, info_p)) in enumerate(zip(got, ref, strict=True)):
        row, row_p = deployable(o), deployable(o_p)
        assert row[-1] == ages[t], t
        assert row[:-1].tobytes() == row_p.tobytes(), t
        if privileged:
            assert o["privileged"].tobytes() == o_p["privileged"].tobytes(), t
        assert r == r_p and info == info_p
        assert env.observation_space.contains(o)


def test_target_age_stays_zero_on_a_moving_target_and_is_capped():
    env = VibroBotEnv(cfg(target_age=5))
    v_top = env.engine.scales.velocity
    obs, _ = env.reset(seed=SEED, options={"target_schedule": np.linspace(0.1, 0.6, 12) * v_top})
    ages = [obs[-1]] + [env.step(controls_action(k))[0][-1] for k in range(10)]
    assert ages == [0.0] * 11  # a ramp changes the target every interval
    schedule = np.array([0.3] * 8 + [0.5] * 2 + [0.3] * 3) * v_top
    obs, _ = env.reset(seed=SEED, options={"target_schedule": schedule})
    ages = [obs[-1]] + [env.step(controls_action(k))[0][-1] for k in range(12)]
    assert ages == [0, 1, 2, 3, 4, 5, 5, 5, 0, 1, 0, 1, 2]
    space = env.observation_space
    assert (space.low[-1], space.high[-1]) == (0.0, 5.0)
    assert data_contract.observation_layout(cfg(target_age=5)).components == (*OBS_LAYOUT, "target_age")


# ---------------------------------------------------------------------------- privileged
def expected_privileged(engine, target, tab):
    """Privileged components from a plain engine's own state and episode parameters."""
    st_, prm = engine.states[0], engine.episode_params[0]
    phi, sign = tab(target)
    return np.array(
        [
            prm.eps,
            prm.alpha,
            prm.beta,
            prm.delta,
            st_[1] - st_[0],
            st_[3] - st_[2],
            st_[2],
            st_[3],
            st_[4] % (2 * math.pi),
            (st_[5] - st_[4]) % (2 * math.pi),
            st_[6],
            st_[7],
            2.0 * float(phi) / math.pi - 1.0,
            float(sign),
        ],
        dtype=np.float32,
    )


@SLOW
@given(velocity=st.booleans(), k=st.sampled_from([0, 2]), seed=st.integers(0, 2**16))
def test_privileged_is_the_true_plant_and_state(velocity, k, seed):
    base = {**NOISY, **DR}
    policy = velocity_action if velocity else controls_action
    plain = VibroBotEnv(cfg(k, False, velocity, False, base))
    env = VibroBotEnv(cfg(k, True, velocity, False, base))
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert env.privileged_components == PRIVILEGED_LAYOUT
    vmap = exact_velocity_map(plain.params)
    tab = TabulatedInverse(vmap.controls_for, vmap.v_min, vmap.v_max)
    obs_p, _ = plain.reset(seed=seed)
    obs, _ = env.reset(seed=seed)
    for t in range(8):
        assert set(obs) == {"observation", "privileged"}
        assert obs["observation"].tobytes() == obs_p.tobytes()
        target = plain.engine.targets[0, t]  # the coming interval's (after t steps)
        assert obs["privileged"].tobytes() == expected_privileged(plain.engine, target, tab).tobytes(), t
        assert env.observation_space.contains(obs)
        obs_p, r_p, *_ = plain.step(policy(t))
        obs, r, *_ = env.step(policy(t))
        assert r == r_p


def test_feedforward_is_the_exact_maps_inverse():
    env = VibroBotEnv(cfg(privileged=True, base={"target": {"kind": "constant"}}))
    vmap = exact_velocity_map(env.params)
    v_top = env.engine.scales.velocity
    for v in np.linspace(-0.7, 0.9, 17) * v_top:
        obs, _ = env.reset(options={"target_schedule": float(v)})
        c = vmap.controls_for(float(v))
        priv = obs["privileged"]
        assert priv[-1] == c.detuning_sign
        assert abs((priv[-2] + 1.0) * math.pi / 2 - c.phi0) < 1e-4


# ---------------------------------------------------------------------------- velocity action
def test_velocity_action_applies_the_exact_maps_inverse():
    env = VibroBotEnv(cfg(velocity=True))
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    vmap = exact_velocity_map(env.params)
    v_top = env.engine.scales.velocity
    env.reset(seed=SEED)
    for c in [0.9, -0.3, 0.0, 0.55, -0.7, 0.2, 1.7, -4.0]:
        _, _, _, _, info = env.step(np.array([c], dtype=np.float32))
        ref = vmap.controls_for(min(max(float(np.float32(c)), -1.0), 1.0) * v_top)
        assert info["detuning_sign"] == ref.detuning_sign
        assert abs(env.engine.outputs[0, O_PHASE_COMMAND] - ref.phi0) < 1e-4


@settings(max_examples=200, deadline=None)
@given(command=st.floats(-1.0, 1.0))
def test_velocity_inverse_gives_the_commanded_steady_speed(command):
    """On the nominal map (an independent evaluation of it), the tabulated inverse's
    controls reach the command within 1e-4 v_top, or its nearest end."""
    from vibrobot_env.envs.kernel_options import inverse_command
    from vibrobot_env.envs.options import inverse_table

    params = VibroBotEnv().params
    vmap = exact_velocity_map(params)
    v_top = max(abs(vmap.v_min), abs(vmap.v_max))
    phi, sign = inverse_command(inverse_table(params), command * v_top)
    reached = min(max(command * v_top, vmap.v_min), vmap.v_max)
    assert abs(vmap.velocity(phi, int(sign)) - reached) <= 1e-4 * v_top


def test_velocity_action_reaches_the_commanded_speed_on_the_nominal_plant():
    """Held long enough, the plant's mean velocity is the command (the map is exact)."""
    env = VibroBotEnv(cfg(velocity=True))
    env.reset(seed=SEED)
    for _ in range(40):
        _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert abs(info["mean_velocity"] / env.engine.scales.velocity - 0.5) < 5e-3


@pytest.mark.parametrize(
    "bad",
    [
        np.array([np.nan], dtype=np.float32),
        np.array([np.inf]),
        [0.5, 1.0],
        np.array([[0.5]]),
        [1j],
        ["0.5"],
        None,
    ],
)
def test_velocity_action_refuses_bad_input_and_changes_nothing(bad):
    config = cfg(velocity=True, history=2, base=NOISY)
    expected = rollout(VibroBotEnv(config), 5, velocity_action)
    env = VibroBotEnv(config)
    env.reset(seed=SEED)
    got = [expected[0]]
    for k in range(5):
        if k == 2:
            with pytest.raises(ValueError, match="action"):
                env.step(bad)
        obs, reward, _, _, info = env.step(velocity_action(k))
        got.append((obs, reward, info))
    for (a, ra, ia), (b, rb, ib) in zip(got[1:], expected[1:], strict=True):
        assert a.tobytes() == b.tobytes() and ra == rb and ia == ib


# ---------------------------------------------------------------------------- three front ends
def as_bytes(obs):
    if isinstance(obs, dict):
        return tuple(obs[key].tobytes() for key in sorted(obs))
    return obs.tobytes()


def pick(obs, i):
    """Copy ``i`` of a batched observation (an array or a Dict of arrays)."""
    return {key: obs[key][i] for key in obs} if isinstance(obs, dict) else obs[i]


COMBOS = [
    cfg(3),
    cfg(privileged=True),
    cfg(velocity=True),
    cfg(target_age=3, base={"target": {"min_hold": 2, "max_hold": 3}}),
    cfg(2, True, True, True, {**NOISY, **DR, "max_episode_steps": 6}, target_age=4),
]


@pytest.mark.parametrize("config", COMBOS, ids=["history", "privileged", "velocity", "target_age", "all"])
def test_single_vector_and_sb3_are_bit_identical(config):
    pytest.importorskip("stable_baselines3")
    from agents.rl.sb3_vec_env import VibroBotSB3VecEnv

    n, steps = 2, 8
    velocity = config.get("action", {}).get("mode") == "velocity"
    policy = velocity_action if velocity else controls_action
    horizon = config.get("max_episode_steps", 200)
    single = []
    single_config = {key: value for key, value in config.items() if key != "max_episode_steps"}
    for i in range(n):
        env = gym.make(ENV_ID, config=single_config, max_episode_steps=horizon)
        obs, _ = env.reset(seed=SEED + i)
        rows = [as_bytes(obs)]
        for k in range(steps):
            obs, reward, terminated, truncated, _ = env.step(policy(k))
            rows.append((as_bytes(obs), reward))
            if terminated or truncated:
                break
        single.append(rows)
    vec = VibroBotVectorEnv(n, config)
    sb3 = VibroBotSB3VecEnv(n, config)
    sb3.seed(SEED)
    obs_v, _ = vec.reset(seed=SEED)
    obs_s = sb3.reset()
    for i in range(n):
        assert as_bytes(pick(obs_v, i)) == as_bytes(pick(obs_s, i)) == single[i][0]
    for k in range(steps):
        actions = np.stack([policy(k)] * n)
        obs_v, r_v, term_v, trunc_v, _ = vec.step(actions)
        obs_s, r_s, done_s, infos = sb3.step(actions)
        for i in range(n):
            if k + 1 < len(single[i]):
                ref_obs, ref_r = single[i][k + 1]
                assert as_bytes(pick(obs_v, i)) == ref_obs
                assert r_v[i] == ref_r and np.float32(ref_r) == r_s[i]
                if done_s[i]:
                    assert as_bytes(infos[i]["terminal_observation"]) == ref_obs
                else:
                    assert as_bytes(pick(obs_s, i)) == ref_obs
    assert vec.single_observation_space == gym.make(ENV_ID, config=single_config).observation_space
    assert sb3.observation_space == vec.single_observation_space
    assert sb3.action_space == vec.single_action_space


def test_sb3_vecnormalize_takes_the_privileged_dict():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.rl.sb3_vec_env import make_sb3_vec_env

    venv = VecNormalize(make_sb3_vec_env(2, cfg(2, True, base={"max_episode_steps": 3}), seed=1))
    obs = venv.reset()
    assert set(obs) == {"observation", "privileged"} and obs["privileged"].shape == (2, 14)
    for _ in range(4):
        obs, _, dones, infos = venv.step(np.zeros((2, 2), dtype=np.float32))
        if dones.any():
            i = int(np.flatnonzero(dones)[0])
            assert set(infos[i]["terminal_observation"]) == {"observation", "privileged"}
    assert obs["observation"].shape == (2, 8 + 2 * 10)
    venv.close()


@pytest.mark.parametrize("how", [copy.deepcopy, lambda e: pickle.loads(pickle.dumps(e))])
def test_copies_with_options_are_exact(how):
    config = cfg(2, True, True, True, NOISY, target_age=4)
    env = VibroBotEnv(config)
    env.reset(seed=SEED)
    for k in range(3):
        env.step(velocity_action(k))
    clone = how(env)
    for k in range(3, 6):
        a, b = env.step(velocity_action(k)), clone.step(velocity_action(k))
        assert as_bytes(a[0]) == as_bytes(b[0]) and a[1:] == b[1:]


def test_gymnasium_env_checker_passes_with_every_option():
    from gymnasium.utils.env_checker import check_env

    check_env(VibroBotEnv(cfg(2, True, True, True, target_age=8)), skip_render_check=True)


def test_step_records_refuses_controls_for_a_velocity_engine():
    """A predictive controller's clones step with controls (N, 2): a velocity engine would
    read them as velocity commands, so it refuses them."""
    engine = VibroBotEnv(cfg(velocity=True)).engine
    records = engine.records.copy()
    with pytest.raises(ValueError, match=r"actions must have shape \(N, 1\)"):
        engine.step_records(records, np.zeros((1, 2)), engine.targets, engine.obs.copy(), np.ones(1, bool))
