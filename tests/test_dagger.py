"""DAgger (agents.rl.dagger) on a toy teacher whose action is a known function of the
observation: the labels are the teacher's, the executed actions the mixture's, the student
learns the teacher, the saved student reproduces its logged validation error through
SB3Policy, and a resumed run continues the interrupted one bit for bit."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

pytest.importorskip("torch")

from agents.rl.dagger import DaggerSettings, collect_labels, distil, validation_error
from agents.rl.hyperparams import parse_hyperparams
from agents.rl.policy import SB3Policy
from tests.tiny_training import tiny_ppo
from vibrobot_env.envs import VibroBotEngine
from vibrobot_env.envs.data_contract import O_PHASE_COMMAND, OBS_TARGET_VELOCITY
from vibrobot_env.errors import UserInputError

CONFIG = {"max_episode_steps": 12, "target": {"min_hold": 4, "max_hold": 6}}


def toy_action(obs: np.ndarray) -> np.ndarray:
    """The toy teacher: phase command a0 = 0.2 + 0.5 * target (normalised), sign of the target."""
    target = np.asarray(obs, dtype=np.float64)[:, OBS_TARGET_VELOCITY]
    return np.stack([0.2 + 0.5 * target, np.where(target >= 0.0, 1.0, -1.0)], axis=1)


class ToyTeacher:
    """A policy bound to an engine (as the oracle is): counts its calls, keeps no state."""

    def __init__(self, engine):
        self.engine = engine
        self.calls = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return toy_action(obs), None


def engine_with(n: int, seed: int = 0) -> VibroBotEngine:
    engine = VibroBotEngine(n, CONFIG)
    for i in range(n):
        engine.reset_one(i, seed=seed + i)
    return engine


def record_commands(engine: VibroBotEngine) -> list[np.ndarray]:
    """The actions of every later ``engine.step_all`` call, appended to the returned list."""
    commands: list[np.ndarray] = []
    original = engine.step_all

    def spy(actions, active=None):
        commands.append(np.asarray(actions, dtype=np.float64).copy())
        return original(actions, active)

    engine.step_all = spy
    return commands


def test_teacher_alone_labels_and_executes_its_own_actions():
    engine = engine_with(3)
    teacher = ToyTeacher(engine)
    commands = record_commands(engine)
    data, _ = collect_labels(engine, teacher, None, 1.0, np.random.default_rng(0))
    assert len(data) == 3 * 12 and teacher.calls == 12
    np.testing.assert_array_equal(data.actions, toy_action(data.obs))
    executed = np.concatenate(commands)
    np.testing.assert_array_equal(executed, data.actions)  # step k's rows follow step k's labels


def test_the_student_acts_where_beta_is_zero_and_the_labels_stay_the_teachers():
    engine = engine_with(4)
    student_action = np.array([-0.6, -1.0])
    data, _ = collect_labels(
        engine,
        ToyTeacher(engine),
        lambda obs: np.tile(student_action, (len(obs), 1)),
        0.0,
        np.random.default_rng(1),
    )
    np.testing.assert_array_equal(data.actions, toy_action(data.obs))
    # the plant ran the student's command: phi0 = (a0 + 1) pi / 2
    np.testing.assert_allclose(engine.outputs[:, O_PHASE_COMMAND], (student_action[0] + 1.0) * math.pi / 2)


def test_a_mixture_uses_both():
    engine = engine_with(64)
    student_action = np.array([-0.6, -1.0])
    commands = record_commands(engine)
    collect_labels(
        engine,
        ToyTeacher(engine),
        lambda obs: np.tile(student_action, (len(obs), 1)),
        0.5,
        np.random.default_rng(2),
    )
    first = commands[0]
    share = np.mean(np.all(first == student_action, axis=1))
    assert 0.3 < share < 0.7  # Binomial(64, 0.5): outside this band with probability < 0.2 %


def hyperparams():
    return parse_hyperparams(tiny_ppo(env_kwargs={"config": CONFIG}))


SETTINGS = DaggerSettings(
    iterations=1, episodes=8, beta_decay=0.5, epochs=60, batch_size=32, learning_rate=3e-3
)


@pytest.fixture(scope="module")
def toy_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dagger") / "run"
    result = distil(
        hyperparams(), out, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None
    )
    return out, result


def test_the_student_learns_the_teacher(toy_run):
    out, result = toy_run
    assert [int(r["iteration"]) for r in result.log] == [0, 1]
    policy = SB3Policy.load(out / "final_model.zip")
    engine = engine_with(16, seed=777)  # states the student was not fitted on
    obs = engine.obs.copy()
    actions, _ = policy.predict(obs)
    np.testing.assert_allclose(actions[:, 0], toy_action(obs)[:, 0], atol=0.1)
    clear = np.abs(obs[:, OBS_TARGET_VELOCITY]) > 0.2  # a smooth fit of a step is off near the step
    assert clear.sum() >= 8
    np.testing.assert_array_equal(np.sign(actions[clear, 1]), toy_action(obs)[clear, 1])


def test_a_reloaded_student_reproduces_its_logged_validation_error(toy_run):
    out, result = toy_run
    for row in result.log:
        policy = SB3Policy.load(out / f"student_{row['iteration']}.zip")
        error, ended = validation_error(lambda obs, p=policy: p.predict(obs)[0], CONFIG, 4)
        assert f"{error:.6f}" == row["validation_error"] and ended == int(row["validation_terminated"])


def _resumable_copy(toy_run, tmp_path):
    """A copy of the toy run's folder after iteration 0."""
    out, _ = toy_run
    copy = tmp_path / "run"
    copy.mkdir()
    for name in ("dagger_settings.json", "labels_0.npz", "student_0.zip"):
        (copy / name).write_bytes((out / name).read_bytes())
    with open(out / "dagger_log.csv", newline="") as fh:
        lines = fh.read().splitlines(keepends=True)
    (copy / "dagger_log.csv").write_text("".join(lines[:2]))  # header and iteration 0
    return copy


def test_a_resumed_run_continues_the_interrupted_one(toy_run, tmp_path):
    out, result = toy_run
    copy = _resumable_copy(toy_run, tmp_path)
    resumed = distil(
        hyperparams(), copy, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None
    )
    for a, b in zip(resumed.log, result.log, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_time_s"} == {
            k: v for k, v in b.items() if k != "wall_time_s"
        }
    np.testing.assert_array_equal(np.load(copy / "labels_1.npz")["obs"], np.load(out / "labels_1.npz")["obs"])


def test_the_same_student_file_elsewhere_resumes_and_an_edited_one_is_refused(toy_run, tmp_path):
    copy = _resumable_copy(toy_run, tmp_path)
    moved = dataclasses.replace(hyperparams(), source="/another/checkout/configs/ppo/student.yaml")
    resumed = distil(moved, copy, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None)
    assert [r["validation_error"] for r in resumed.log] == [r["validation_error"] for r in toy_run[1].log]
    recorded = json.loads((copy / "dagger_settings.json").read_text())
    assert recorded["hyperparams"] == hyperparams().source  # the first run's, kept
    edited = parse_hyperparams(tiny_ppo(env_kwargs={"config": CONFIG}, learning_rate=1e-2))
    assert edited.raw != hyperparams().raw
    with pytest.raises(UserInputError, match="student_hyperparams differ"):
        distil(edited, copy, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None)


def test_a_folder_of_other_settings_is_refused(toy_run):
    out, _ = toy_run
    other = DaggerSettings(iterations=2, episodes=8, epochs=60, batch_size=32, learning_rate=3e-3)
    with pytest.raises(UserInputError, match="other settings"):
        distil(hyperparams(), out, other, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None)
    with open(out / "dagger_log.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 2  # nothing of the run was touched


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("iterations", -1),
        ("episodes", 0),
        ("episodes", 5000),
        ("beta_decay", 1.5),
        ("epochs", 2.5),
        ("batch_size", True),
    ],
)
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(UserInputError, match=field if field != "episodes" or value != 5000 else "episodes"):
        DaggerSettings(**{field: value})


# ---------------------------------------------------------------- the DAgger file and the CLI
def test_the_packaged_files_load_with_their_students():
    from agents.rl.dagger import load_dagger_file
    from vibrobot_env.envs.data_contract import observation_layout

    memory = load_dagger_file("vibrobot_memory")
    history = load_dagger_file("vibrobot_history")
    assert memory.teacher == history.teacher == "oracle"
    assert memory.settings == history.settings == DaggerSettings()
    assert observation_layout(memory.student.env_config).size == 9  # the error integral
    names = observation_layout(history.student.env_config).components
    assert "error_integral" in names and "mean_velocity_lag4" in names and "mean_velocity_lag5" not in names


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"iterationz": 3}, "iterationz"),
        ({"teacher": "feedback"}, "teacher 'feedback'"),
        ({"episodes": 0}, "episodes"),
    ],
)
def test_a_bad_dagger_file_is_refused_by_key(tmp_path, change, match):
    import yaml

    from agents.rl.dagger import load_dagger_file

    entry = {"student": "vibrobot_memory", "teacher": "oracle", **change}
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"vibrobot_env/VibroBot-v1": entry}))
    with pytest.raises(UserInputError, match=match):
        load_dagger_file(path)


def test_train_algo_dagger_refuses_timesteps_by_name(capsys):
    from vibrobot_cli.main import main

    assert main(["train", "--algo", "dagger", "--hyperparams", "vibrobot_memory", "--timesteps", "100"]) == 2
    assert "--timesteps" in capsys.readouterr().err


def test_train_algo_dagger_runs_the_oracle_teacher_end_to_end(tmp_path, capsys):
    """The real teacher: the MPC oracle labels a tiny run; the best model loads and acts."""
    import yaml

    from vibrobot_cli.main import main

    student = tmp_path / "student.yaml"
    student.write_text(yaml.safe_dump({"vibrobot_env/VibroBot-v1": tiny_ppo(env_kwargs={"config": CONFIG})}))
    spec = tmp_path / "dagger.yaml"
    spec.write_text(
        yaml.safe_dump(
            {
                "vibrobot_env/VibroBot-v1": {
                    "student": "student.yaml",
                    "iterations": 1,
                    "episodes": 2,
                    "epochs": 2,
                }
            }
        )
    )
    out = tmp_path / "run"
    rc = main(
        ["train", "--algo", "dagger", "--hyperparams", str(spec), "--out", str(out), "--eval-episodes", "2"]
    )
    assert rc == 0, capsys.readouterr().err
    with open(out / "dagger_log.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["iteration"] for r in rows] == ["0", "1"] and [r["labels"] for r in rows] == ["24", "48"]
    policy = SB3Policy.load(out / "best_model.zip")
    actions, _ = policy.predict(engine_with(2).obs)
    assert actions.shape == (2, 2) and np.isfinite(actions).all()


# ---------------------------------------------------------------- a trained policy as the teacher
HISTORY_CONFIG = {**CONFIG, "observation": {"history": {"enabled": True, "length": 2}}}


class WidthTeacher(ToyTeacher):
    """The toy teacher, declaring the observation widths it reads and recording those it gets."""

    def __init__(self, engine, obs_sizes):
        super().__init__(engine)
        self.obs_sizes = obs_sizes
        self.widths: set[int] = set()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.widths.add(np.asarray(obs).shape[1])
        return super().predict(obs, state, episode_start, deterministic)


def test_a_teacher_that_reads_the_history_gets_it_and_the_oracle_the_current_observation():
    engine = VibroBotEngine(2, HISTORY_CONFIG)
    full, current = engine.obs_layout.size, engine.obs_layout.current_size
    assert full > current
    for sizes, expected in (((full,), full), ((8, 9), current), ((8, 9, full), current)):
        engine = VibroBotEngine(2, HISTORY_CONFIG)
        for i in range(2):
            engine.reset_one(i, seed=i)
        teacher = WidthTeacher(engine, sizes)
        data, _ = collect_labels(engine, teacher, None, 1.0, np.random.default_rng(0))
        assert teacher.widths == {expected}
        np.testing.assert_array_equal(data.actions, toy_action(data.obs))  # the target is in both


def test_a_student_distilled_from_a_trained_model_gets_that_models_actions(toy_run, tmp_path, capsys):
    """`teacher:` a model zip beside the DAgger file: every label is what SB3Policy.load of
    that zip predicts for the recorded observation, and the run records its teacher."""
    import yaml

    from vibrobot_cli.main import main

    out, _ = toy_run
    (tmp_path / "teacher.zip").write_bytes((out / "final_model.zip").read_bytes())
    student = tmp_path / "student.yaml"
    student.write_text(yaml.safe_dump({"vibrobot_env/VibroBot-v1": tiny_ppo(env_kwargs={"config": CONFIG})}))
    spec = tmp_path / "dagger.yaml"
    entry = {"student": "student.yaml", "teacher": "teacher.zip", "iterations": 1, "episodes": 2, "epochs": 2}
    spec.write_text(yaml.safe_dump({"vibrobot_env/VibroBot-v1": entry}))
    run = tmp_path / "run"
    rc = main(
        ["train", "--algo", "dagger", "--hyperparams", str(spec), "--out", str(run), "--eval-episodes", "2"]
    )
    assert rc == 0, capsys.readouterr().err
    teacher = SB3Policy.load(tmp_path / "teacher.zip")
    for i in (0, 1):
        labels = np.load(run / f"labels_{i}.npz")
        np.testing.assert_array_equal(labels["actions"], teacher.predict(labels["obs"])[0].astype(np.float64))
    assert json.loads((run / "dagger_settings.json").read_text())["teacher"] == "teacher.zip"


def test_a_teacher_of_another_observation_is_refused_by_width():
    from agents.rl.dagger import policy_teacher

    teacher = policy_teacher("dagger_ensemble")  # reads the history observation (53 values)
    with pytest.raises(UserInputError, match=r"dagger_ensemble.*width \(53,\).*gives 8"):
        teacher(engine_with(1))


def test_an_unknown_teacher_is_refused_by_name():
    from agents.rl.dagger import policy_teacher

    with pytest.raises(UserInputError, match="no_such_teacher"):
        policy_teacher("no_such_teacher")


def test_a_run_of_another_teacher_is_refused_and_one_recorded_before_teachers_resumes(toy_run, tmp_path):
    copy = _resumable_copy(toy_run, tmp_path)
    with pytest.raises(UserInputError, match="teacher differ"):
        distil(
            hyperparams(), copy, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4,
            log=lambda s: None, teacher_name="dagger_ensemble",
        )  # fmt: skip
    settings = copy / "dagger_settings.json"
    recorded = json.loads(settings.read_text())
    assert recorded["teacher"] == "oracle"
    del recorded["teacher"]  # a run recorded before other teachers: it had the oracle
    settings.write_text(json.dumps(recorded))
    resumed = distil(
        hyperparams(), copy, SETTINGS, teacher=ToyTeacher, seed=3, n_eval_episodes=4, log=lambda s: None
    )
    assert [r["validation_error"] for r in resumed.log] == [r["validation_error"] for r in toy_run[1].log]


def test_the_packaged_distillation_file_names_the_packaged_ensemble():
    from agents.rl.dagger import load_dagger_file, training_engine
    from agents.rl.ensemble import EnsemblePolicy

    spec = load_dagger_file("vibrobot_history_distil")
    assert spec.teacher == "dagger_ensemble" and spec.settings.episodes == 256
    teacher = spec.make_teacher(training_engine(spec.student.env_config, 1, 0, 0))
    assert isinstance(teacher, EnsemblePolicy) and len(teacher.members) == 4


def test_a_teacher_of_another_observation_option_of_the_same_width_is_refused():
    """The packaged PPO + integral model (gain 0.1) against a student's env whose integral
    has gain 0.2: both give 9 values, the option differs, and the error names it."""
    from agents.rl.dagger import policy_teacher

    teacher = policy_teacher("ppo_memory")
    same = VibroBotEngine(
        1, {"observation": {"error_integral": {"enabled": True, "gain": 0.1, "limit": 1.0}}}
    )
    assert teacher(same) is not None
    other = VibroBotEngine(
        1, {"observation": {"error_integral": {"enabled": True, "gain": 0.2, "limit": 1.0}}}
    )
    assert other.obs_layout.size == same.obs_layout.size
    with pytest.raises(UserInputError, match="error_integral differ"):
        teacher(other)
