"""Issue 20: env copies are exact, refused calls change nothing, and the human renderer
initialises only what it uses.

Every comparison is against an independent reference: an env built fresh with the same seed
and the same actions, which was never copied and never got a refused call.
"""

from __future__ import annotations

import copy
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vibrobot_env import ENV_ID
from vibrobot_env.envs.engine import VibroBotEngine
from vibrobot_env.envs.vector import VibroBotVectorEnv
from vibrobot_env.envs.vibrobot import VibroBotEnv

NOISY = {"observation_noise": {"velocity": 0.05, "amplitude": 0.05}}
ERROR_INTEGRAL = {"observation": {"error_integral": {"enabled": True}}}
NOISY_ERROR_INTEGRAL = {**NOISY, **ERROR_INTEGRAL}
SEED = 7


def pickled(obj):
    return pickle.loads(pickle.dumps(obj))


COPIERS = {"pickle": pickled, "deepcopy": copy.deepcopy}


def flipping_action(k: int) -> np.ndarray:
    """A phase command that varies and a detuning sign that flips every step: this drives the
    spring to the envelope within about ten steps (an episode that terminates)."""
    return np.array([math.sin(0.7 * k), 1.0 if k % 2 == 0 else -1.0], dtype=np.float32)


def steady_action(k: int) -> np.ndarray:
    """A slowly varying forward action: the episode runs to its truncation."""
    return np.array([0.4 + 0.3 * math.sin(0.05 * k), 1.0], dtype=np.float32)


def comparable(result) -> tuple:
    """A step (or reset) result as plain, exactly comparable Python values."""
    head, *rest = result
    out = [np.asarray(head).tolist()]
    for item in rest:
        if isinstance(item, dict):
            out.append({k: np.asarray(v).tolist() for k, v in item.items()})
        else:
            out.append(np.asarray(item).tolist())
    return tuple(out)


def run_single(env, policy, start: int, n: int | None = None) -> list[tuple]:
    """Steps from step index ``start`` until the episode ends (or ``n`` steps)."""
    results = []
    k = start
    while True:
        result = env.step(policy(k))
        results.append(comparable(result))
        k += 1
        if result[2] or result[3] or (n is not None and len(results) >= n):
            return results


def assert_same(actual: list[tuple], expected: list[tuple]) -> None:
    assert len(actual) == len(expected)
    for k, (a, e) in enumerate(zip(actual, expected, strict=True)):
        assert a == e, f"step {k} differs"


# ---------------------------------------------------------------------------- exact copies
SINGLE_CASES = {
    # name: (config, policy, steps before the copy, max_episode_steps)
    "terminating": (None, flipping_action, 4, 200),
    "noisy": (NOISY, flipping_action, 4, 200),
    "error_integral": (ERROR_INTEGRAL, flipping_action, 3, 200),
    # an open horizon: the copy is made before the targets are drawn further (TargetStream,
    # every 64 steps) and before the targets array doubles (at step 200)
    "open_horizon_truncating": (NOISY_ERROR_INTEGRAL, steady_action, 60, 260),
}


def make_single(config, max_episode_steps):
    return gym.make(ENV_ID, config=config, max_episode_steps=max_episode_steps)


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("case", sorted(SINGLE_CASES))
@pytest.mark.parametrize("level", ["wrapped", "unwrapped"])
def test_single_env_copy_is_exact_and_independent(case, how, level):
    config, policy, before, horizon = SINGLE_CASES[case]
    reference = make_single(config, horizon)
    original = make_single(config, horizon)
    if level == "unwrapped":
        reference, original = reference.unwrapped, original.unwrapped
    expected_reset = comparable(reference.reset(seed=SEED))
    assert comparable(original.reset(seed=SEED)) == expected_reset
    prefix = run_single(reference, policy, 0, before)
    assert run_single(original, policy, 0, before) == prefix
    # (the unwrapped env has no horizon of its own: it runs on to step ``horizon`` here)
    expected = run_single(reference, policy, before, horizon - before)
    if level == "wrapped" or case != "open_horizon_truncating":
        assert expected[-1][2] or expected[-1][3], "the episode must end"

    clone = COPIERS[how](original)
    # the copy runs ahead to the episode end first: the original must not notice
    assert_same(run_single(clone, policy, before, len(expected)), expected)
    assert_same(run_single(original, policy, before, len(expected)), expected)

    # after the episode: a reset without a seed continues each generator as the reference's
    next_reset = comparable(reference.reset())
    assert comparable(clone.reset()) == next_reset
    assert comparable(original.reset()) == next_reset
    expected = run_single(reference, policy, 0, 30)
    assert_same(run_single(clone, policy, 0, 30), expected)
    assert_same(run_single(original, policy, 0, 30), expected)


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("config", [None, NOISY_ERROR_INTEGRAL], ids=["plain", "noisy_integral"])
def test_reset_copy_equals_a_fresh_env(config, how):
    original = make_single(config, 200)
    original.reset(seed=1)
    run_single(original, flipping_action, 0, 5)
    clone = COPIERS[how](original)
    fresh = make_single(config, 200)
    assert comparable(clone.reset(seed=SEED)) == comparable(fresh.reset(seed=SEED))
    assert_same(run_single(clone, flipping_action, 0), run_single(fresh, flipping_action, 0))


def test_copy_of_a_never_reset_env_can_be_reset():
    clone = pickled(make_single(None, 200))
    fresh = make_single(None, 200)
    assert comparable(clone.reset(seed=SEED)) == comparable(fresh.reset(seed=SEED))
    assert_same(run_single(clone, flipping_action, 0), run_single(fresh, flipping_action, 0))


def run_vector(env, n_copies: int, start: int, n: int) -> list[tuple]:
    results = []
    for k in range(start, start + n):
        actions = np.stack([flipping_action(k + 3 * i) for i in range(n_copies)])
        results.append(comparable(env.step(actions)))
    return results


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("config", [None, NOISY_ERROR_INTEGRAL], ids=["plain", "noisy_integral"])
def test_vector_env_copy_is_exact_and_independent(config, how):
    n = 3
    reference = VibroBotVectorEnv(n, config)
    original = VibroBotVectorEnv(n, config)
    assert comparable(reference.reset(seed=SEED)) == comparable(original.reset(seed=SEED))
    assert run_vector(reference, n, 0, 5) == run_vector(original, n, 0, 5)
    # 30 more steps: every copy terminates and is reset by the autoreset at least once
    expected = run_vector(reference, n, 5, 30)
    assert sum(r[2].count(True) for r in expected) >= n
    clone = COPIERS[how](original)
    assert_same(run_vector(clone, n, 5, 30), expected)
    assert_same(run_vector(original, n, 5, 30), expected)
    fresh = VibroBotVectorEnv(n, config)
    assert comparable(clone.reset(seed=11)) == comparable(fresh.reset(seed=11))
    assert_same(run_vector(clone, n, 0, 20), run_vector(fresh, n, 0, 20))


def run_engine(engine, start: int, n: int) -> list[tuple]:
    """Steps of an engine of two copies: copy 0 by the single-copy path, then both at once."""
    results = []
    for k in range(start, start + n):
        result = engine.step_one(0, steady_action(k))
        results.append(comparable(result))
        actions = np.stack([steady_action(k + 1), steady_action(2 * k)]).astype(np.float64)
        results.append(comparable(engine.step_all(actions)))
        results.append(comparable((engine.obs, engine.infos())))
    return results


@pytest.mark.parametrize("how", sorted(COPIERS))
@pytest.mark.parametrize("open_horizon", [True, False], ids=["open_horizon", "closed_horizon"])
def test_engine_copy_is_exact_and_independent(open_horizon, how):
    def make():
        engine = VibroBotEngine(2, NOISY_ERROR_INTEGRAL, num_threads=1, open_horizon=open_horizon)
        engine.reset_one(0, seed=SEED)
        engine.reset_one(1, seed=SEED + 1)
        return engine

    reference, original = make(), make()
    assert run_engine(reference, 0, 20) == run_engine(original, 0, 20)
    # each round steps copy 0 twice: it passes its next target draw (step 63) and, in the
    # open horizon, the growth of the targets array (step 200)
    expected = run_engine(reference, 20, 95)
    clone = COPIERS[how](original)
    assert_same(run_engine(clone, 20, 95), expected)
    assert_same(run_engine(original, 20, 95), expected)


def test_engine_copy_with_worker_threads():
    engine = VibroBotEngine(64, num_threads=2)  # 64 copies x 5 periods: the threaded path
    engine.reset_one(0, seed=SEED)
    actions = np.tile([0.2, 1.0], (64, 1))
    engine.step_all(actions)
    assert engine._pool is not None
    clone = copy.deepcopy(engine)
    again = pickled(engine)
    expected = comparable(engine.step_all(actions))
    assert comparable(clone.step_all(actions)) == expected
    assert comparable(again.step_all(actions)) == expected
    for e in (engine, clone, again):
        e.close()


# ---------------------------------------------------------------------------- refused calls
NAN = float("nan")
STATE_COLLIDED = [0.0, -25.0, 0.0, 0.0, 0.0, 0.0]  # deflection at -rest_length
REFUSED_RESETS = {
    "seed_negative": {"seed": -1},
    "seed_string": {"seed": "3"},
    "unknown_option": {"options": {"bogus": 1}},
    "unknown_option_with_seed": {"seed": 5, "options": {"bogus": 1}},
    "schedule_nan": {"options": {"target_schedule": NAN}},
    "schedule_nan_with_seed": {"seed": 5, "options": {"target_schedule": NAN}},
    "schedule_too_fast": {"options": {"target_schedule": 1e3}},
    "schedule_text": {"options": {"target_schedule": "fast"}},
    "schedule_pairs_bad": {"options": {"target_schedule": [(1, 0.5), (0, 0.2)]}},
    "params_string": {"options": {"params": {"eps": "0.05"}}},
    "params_bool": {"options": {"params": {"beta": True}}},
    "params_unknown": {"options": {"params": {"mass": 1.0}}},
    "params_negative": {"options": {"params": {"eps": -1.0}}},
    "params_lift_off": {"options": {"params": {"alpha": 0.9}}},
    "params_type": {"options": {"params": 3}},
    "params_ok_schedule_bad": {"seed": 5, "options": {"params": {"eps": 0.06}, "target_schedule": NAN}},
    "state_nan": {"options": {"state": [NAN, 0, 0, 0, 0, 0]}},
    "state_shape": {"options": {"state": [1.0, 2.0, 3.0]}},
    "state_collided": {"options": {"state": STATE_COLLIDED}},
    "state_over_stretched": {"options": {"state": [0.0, 30.0, 0.0, 0.0, 0.0, 0.0]}},
    "state_ok_schedule_bad": {"options": {"state": [0.0, 1.0, 0, 0, 0, 0], "target_schedule": NAN}},
}
REFUSED_ACTIONS = {
    "nan": np.array([NAN, 1.0], dtype=np.float32),
    "inf64": np.array([0.5, -np.inf]),
    "nan_list": [0.2, NAN],
    "shape": np.array([0.5], dtype=np.float32),
    "complex": np.array([0.5 + 1j, 1.0]),
    "complex_list": [0.5, 1j],
    "text": ["0.5", "1"],
    "none": None,
}
REFUSED_ERRORS = (ValueError, TypeError, gym.error.Error)


def refused_reset_then_rest(env, call, before=5, after=None, policy=flipping_action):
    """Reset with SEED, ``before`` steps, the refused ``call``, then the rest of the episode
    and a few steps of the next (seedless) episode."""
    env.reset(seed=SEED)
    assert len(run_single(env, policy, 0, before)) == before or before == 0
    if call is not None:
        with pytest.raises(REFUSED_ERRORS):
            call(env)
    rest = run_single(env, policy, before, after)
    rest.append(comparable(env.reset()))
    rest += run_single(env, steady_action, 0, 70)  # past the first target draw (step 63)
    return rest


@pytest.mark.parametrize("config", [None, NOISY], ids=["plain", "noisy"])
@pytest.mark.parametrize("name", sorted(REFUSED_RESETS))
def test_refused_reset_leaves_the_episode_as_it_was(name, config):
    kwargs = REFUSED_RESETS[name]
    expected = refused_reset_then_rest(VibroBotEnv(config), None)
    got = refused_reset_then_rest(VibroBotEnv(config), lambda env: env.reset(**kwargs))
    assert_same(got, expected)


@pytest.mark.parametrize("config", [None, NOISY], ids=["plain", "noisy"])
@pytest.mark.parametrize("name", sorted(REFUSED_ACTIONS))
def test_refused_step_leaves_the_episode_as_it_was(name, config):
    action = REFUSED_ACTIONS[name]
    expected = refused_reset_then_rest(VibroBotEnv(config), None)
    got = refused_reset_then_rest(VibroBotEnv(config), lambda env: env.step(action))
    assert_same(got, expected)


def test_refused_step_at_a_target_draw_leaves_the_episode_as_it_was():
    """A refused step where the next step would draw targets (open horizon, step 63)."""
    config = NOISY
    kwargs = {"before": 63, "after": 10, "policy": steady_action}
    expected = refused_reset_then_rest(VibroBotEnv(config), None, **kwargs)
    got = refused_reset_then_rest(VibroBotEnv(config), lambda env: env.step([NAN, 1.0]), **kwargs)
    assert_same(got, expected)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    before=st.integers(0, 6),
    slot=st.integers(0, 1),
    bad=st.sampled_from([NAN, math.inf, -math.inf]),
    dtype=st.sampled_from([np.float32, np.float64]),
)
def test_refused_non_finite_action_uses_no_random_draw(before, slot, bad, dtype):
    action = np.array([0.1, 1.0], dtype=dtype)
    action[slot] = bad
    expected = refused_reset_then_rest(VibroBotEnv(NOISY), None, before=before, after=8)
    got = refused_reset_then_rest(VibroBotEnv(NOISY), lambda env: env.step(action), before=before, after=8)
    assert_same(got, expected)


VECTOR_REFUSED = {
    "seed_in_last_copy": lambda env: env.reset(seed=[1, 2, -1]),
    "seed_count": lambda env: env.reset(seed=[1, 2]),
    "schedule_nan": lambda env: env.reset(options={"target_schedule": NAN}),
    "params_string_masked": lambda env: env.reset(
        seed=4, options={"reset_mask": [False, True, True], "params": {"eps": "0.05"}}
    ),
    "state_collided": lambda env: env.reset(options={"state": STATE_COLLIDED}),
    "mask_shape": lambda env: env.reset(options={"reset_mask": [True]}),
    "action_nan_in_one_copy": lambda env: env.step(np.array([[0.1, 1.0], [0.2, 1.0], [NAN, 1.0]])),
    "action_complex": lambda env: env.step(np.array([[0.1, 1.0], [0.2, 1.0], [0.3j, 1.0]])),
    "action_shape": lambda env: env.step(np.zeros((2, 2))),
}


def vector_rest(call, config):
    env = VibroBotVectorEnv(3, config)
    env.reset(seed=SEED)
    run_vector(env, 3, 0, 4)
    if call is not None:
        with pytest.raises(REFUSED_ERRORS):
            call(env)
    return run_vector(env, 3, 4, 30)


@pytest.mark.parametrize("config", [None, NOISY], ids=["plain", "noisy"])
@pytest.mark.parametrize("name", sorted(VECTOR_REFUSED))
def test_vector_refused_call_leaves_the_episodes_as_they_were(name, config):
    assert_same(vector_rest(VECTOR_REFUSED[name], config), vector_rest(None, config))


def test_engine_refused_step_all_uses_no_random_draw():
    def rest(refuse):
        engine = VibroBotEngine(2, NOISY, num_threads=1, open_horizon=True)
        engine.reset_one(0, seed=SEED)
        engine.reset_one(1, seed=SEED + 1)
        if refuse:
            with pytest.raises(ValueError, match="finite"):
                engine.step_all(np.array([[0.1, 1.0], [NAN, 1.0]]))
            with pytest.raises(ValueError, match="finite"):
                engine.step_one(1, np.array([0.1, NAN]))
        return run_engine(engine, 0, 10)

    assert_same(rest(True), rest(False))


# ---------------------------------------------------------------------------- refused values
@pytest.mark.parametrize("value", ["0.05", True, np.bool_(True), None, [0.05]])
def test_reset_params_refuse_what_configs_refuse(value):
    env = VibroBotEnv()
    with pytest.raises(ValueError, match=r"reset option 'params'.*eps") as err:
        env.reset(options={"params": {"eps": value}})
    assert repr(value) in str(err.value)


def test_reset_params_accept_numbers_of_any_numeric_type():
    env = VibroBotEnv()
    for value in (0.05, np.float32(0.05), np.float64(0.05)):
        env.reset(seed=0, options={"params": {"eps": value}})
        assert env.engine.episode_params[0].eps == pytest.approx(0.05)


@pytest.mark.parametrize(
    "action", [np.array([0.5 + 0j, 1.0]), [0.5, 1.0 + 2j], np.array([1j, 1j], np.complex64)]
)
def test_complex_action_is_refused_without_a_warning(action):
    env = VibroBotEnv()
    env.reset(seed=0)
    vec = VibroBotVectorEnv(2)
    vec.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match="complex"):
            env.step(action)
        with pytest.raises(ValueError, match="complex"):
            vec.step(np.stack([np.asarray(action)] * 2))


@pytest.mark.parametrize(
    ("deflection", "bound"), [(-25.0, "-25"), (-25.5, "-25"), (25.0, "25"), (40.0, "25")]
)
def test_reset_state_at_or_beyond_the_envelope_is_refused(deflection, bound):
    env = VibroBotEnv()
    limits = env.engine.deflection_limits
    assert limits == (-25.0, 25.0)  # the default envelope, 25 l either way
    with pytest.raises(ValueError, match="reset option 'state'") as err:
        env.reset(options={"state": [1.0, 1.0 + deflection, 0, 0, 0, 0]})
    message = str(err.value)
    assert f"{deflection:g}" in message and bound in message


def test_reset_state_inside_the_envelope_is_accepted():
    env = VibroBotEnv()
    for deflection in (-24.9, 24.9, 0.0):
        obs, info = env.reset(seed=0, options={"state": [1.0, 1.0 + deflection, 0, 0, 0, 0]})
        assert info["deflection"] == pytest.approx(deflection)
    # a full 8-value state is checked the same way
    full = np.array(env.engine.states[0])
    full[1] = full[0] - 26.0
    with pytest.raises(ValueError, match="-26"):
        env.reset(options={"state": full})
    # v0 has no envelope: any finite deflection is a state
    VibroBotEnv(version=0).reset(options={"state": [0.0, -40.0, 0, 0, 0, 0]})


# ---------------------------------------------------------------------------- human renderer
def test_human_render_initialises_only_the_display(monkeypatch):
    pygame = pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    pygame.quit()
    env = gym.make(ENV_ID, render_mode="human", config={"render": {"width": 60, "height": 40, "history": 5}})
    assert not pygame.get_init() and not pygame.display.get_init()  # nothing before the first render
    assert pygame.mixer.get_init() is None
    env.reset(seed=0)  # renders the first frame
    env.step(np.array([0.1, 1.0], dtype=np.float32))
    assert pygame.display.get_init()
    assert pygame.mixer.get_init() is None
    assert not pygame.font.get_init()
    clone = pickled(env)  # the window is copied as its size and rate
    env.close()
    assert not pygame.display.get_init()
    clone.step(np.array([0.1, 1.0], dtype=np.float32))  # opens the copy's own display
    assert pygame.display.get_init() and pygame.mixer.get_init() is None
    clone.close()
    assert not pygame.display.get_init()


def test_refused_step_after_the_end_still_leaves_the_warning_to_come():
    env = VibroBotEnv()
    env.reset(seed=SEED)
    last = run_single(env, flipping_action, 0)[-1]
    assert last[2], "the flipping policy ends the episode at the envelope"
    with pytest.raises(ValueError, match="finite"):
        env.step([NAN, 1.0])
    with pytest.warns(UserWarning, match="already returned terminated"):
        result = env.step(np.array([0.1, 1.0], dtype=np.float32))
    assert comparable(result)[:4] == (last[0], 0.0, True, False)
