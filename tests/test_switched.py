"""SwitchedPolicy: the student for the first transient_steps intervals after each target
change, the feedback controller otherwise (agents/rl/switched.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT

from agents.controllers.base import BasePolicy
from agents.controllers.feedback import FeedbackController
from agents.evaluation.rollout import Episode, rollout
from agents.rl.switched import SwitchedPolicy
from vibrobot_env.envs.data_contract import OBS_MEAN_VELOCITY, OBS_SPRING_AMPLITUDE, OBS_TARGET_VELOCITY
from vibrobot_env.errors import UserInputError
from vibrobot_env.exact_map import exact_velocity_map
from vibrobot_env.params import VibroParams

MARK = np.float32(0.123456)


class Marker(BasePolicy):
    """A stand-in student whose phase command is MARK (no controller gives it)."""

    def _act(self, obs, state, deterministic):
        return np.tile(np.array([MARK, 1.0], dtype=np.float32), (obs.shape[0], 1)), None


def _obs(targets: list[float]) -> np.ndarray:
    rows = np.zeros((len(targets), 8))
    rows[:, OBS_TARGET_VELOCITY] = targets
    return rows


def test_the_student_acts_for_transient_steps_after_each_change():
    policy = SwitchedPolicy(Marker(), transient_steps=3)
    targets = [0.5] * 6 + [-0.3] * 5 + [-0.3]
    state, used = None, []
    for k, r in enumerate(targets):
        actions, state = policy.predict(_obs([r]), state=state, episode_start=np.array([k == 0]))
        used.append(bool(actions[0, 0] == MARK))
    # steps 0-2 after the start, steps 6-8 after the change; the feedback controller otherwise
    assert used == [True, True, True, False, False, False, True, True, True, False, False, False]


def test_a_slope_of_the_target_stays_with_the_feedback_controller():
    policy = SwitchedPolicy(Marker(), transient_steps=2, jump=0.2)
    targets = [0.1, 0.1, 0.1, 0.25, 0.4, 0.55, 0.7, 0.95, 0.95]  # a ramp of 0.15 per step, then +0.25
    state, used = None, []
    for k, r in enumerate(targets):
        actions, state = policy.predict(_obs([r]), state=state, episode_start=np.array([k == 0]))
        used.append(bool(actions[0, 0] == MARK))
    assert used == [True, True, False, False, False, False, False, True, True]


def test_a_moving_target_ends_the_students_transient():
    """A ramp from the start: the student's first interval only, then the feedback controller
    (the student never saw a moving target); a jump after it starts the student again."""
    policy = SwitchedPolicy(Marker(), transient_steps=10, jump=0.2)
    targets = [0.1, 0.1, 0.15, 0.2, 0.25, 0.25, 0.6, 0.6, 0.65]
    state, used = None, []
    for k, r in enumerate(targets):
        actions, state = policy.predict(_obs([r]), state=state, episode_start=np.array([k == 0]))
        used.append(bool(actions[0, 0] == MARK))
    assert used == [True, True, False, False, False, False, True, True, False]


def test_a_transient_cut_short_by_a_moving_target_hands_over_plainly():
    actions = {}
    for bumpless in (False, True):
        policy = SwitchedPolicy(Marker(), transient_steps=10, bumpless=bumpless)
        state = None
        for k, r in enumerate([0.5, 0.5, 0.55]):
            obs = _obs([r])
            obs[:, OBS_MEAN_VELOCITY] = 0.3
            actions[bumpless], state = policy.predict(obs, state=state, episode_start=np.array([k == 0]))
    assert actions[True][0, 0] != MARK
    np.testing.assert_array_equal(actions[True], actions[False])


def test_an_amplitude_above_the_guard_hands_over_plainly():
    """A measured amplitude above the guard ends the transient at once (plain handover: the
    same command as without the bumpless option), and the student waits for the next jump."""
    amplitudes = [1.0, 1.0, 2.6, 1.0, 1.0, 1.0, 1.0]
    targets = [0.5, 0.5, 0.5, 0.5, -0.2, -0.2, -0.2]
    commands = {}
    for bumpless in (False, True):
        policy = SwitchedPolicy(Marker(), transient_steps=10, bumpless=bumpless, amplitude_guard=2.5)
        state, used, rows = None, [], []
        for k, (a, r) in enumerate(zip(amplitudes, targets, strict=True)):
            obs = _obs([r])
            obs[:, OBS_SPRING_AMPLITUDE] = a
            obs[:, OBS_MEAN_VELOCITY] = 0.3
            actions, state = policy.predict(obs, state=state, episode_start=np.array([k == 0]))
            used.append(bool(actions[0, 0] == MARK))
            rows.append(actions[0].copy())
        assert used == [True, True, False, False, True, True, True]
        commands[bumpless] = rows[2]
    np.testing.assert_array_equal(commands[True], commands[False])
    # the same amplitude below the guard: the student goes on
    policy = SwitchedPolicy(Marker(), transient_steps=10, amplitude_guard=2.7)
    state = None
    for k, a in enumerate(amplitudes[:3]):
        obs = _obs([0.5])
        obs[:, OBS_SPRING_AMPLITUDE] = a
        actions, state = policy.predict(obs, state=state, episode_start=np.array([k == 0]))
    assert actions[0, 0] == MARK


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "3", None, True])
def test_bad_amplitude_guards_are_refused(bad):
    with pytest.raises(UserInputError, match="amplitude_guard"):
        SwitchedPolicy(Marker(), 3, amplitude_guard=bad)


def test_a_new_episode_starts_with_the_student_again():
    policy = SwitchedPolicy(Marker(), transient_steps=2)
    state = None
    for k in range(4):
        actions, state = policy.predict(_obs([0.5, 0.5]), state=state, episode_start=np.array([k == 0] * 2))
    actions, state = policy.predict(_obs([0.5, 0.5]), state=state, episode_start=np.array([True, False]))
    assert actions[0, 0] == MARK and actions[1, 0] != MARK


@pytest.fixture(scope="module")
def student():
    pytest.importorskip("torch")
    from agents.rl.policy import SB3Policy

    return SB3Policy.load(ROOT / "docs" / "rl_study" / "dagger" / "history_seed0" / "best_model.zip")


#: Both target changes are jumps (0.32 and 0.26 v_top, v_top = 3.12).
EPISODES = [Episode([(0, 0.6), (8, -0.4)], seed=11), Episode([(0, -0.2), (5, 0.6)], seed=12)]


def test_zero_transient_steps_is_the_feedback_controller(student):
    switched = rollout(SwitchedPolicy(student, 0), EPISODES, {}, steps=14)
    feedback = rollout(FeedbackController(), EPISODES, {}, steps=14)
    np.testing.assert_array_equal(switched.velocity, feedback.velocity)
    np.testing.assert_array_equal(switched.phase_command, feedback.phase_command)


def test_longer_than_the_episode_is_the_student(student):
    switched = rollout(SwitchedPolicy(student, 1000), EPISODES, {}, steps=14)
    alone = rollout(student, EPISODES, {}, steps=14)
    np.testing.assert_array_equal(switched.velocity, alone.velocity)
    assert SwitchedPolicy(student, 5).env_overrides == student.env_overrides


@pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
def test_bad_transient_steps_are_refused(bad):
    with pytest.raises(UserInputError, match="transient_steps"):
        SwitchedPolicy(Marker(), bad)


@pytest.mark.parametrize("bad", [0.0, -0.1, 2.5, True, "0.2", float("nan")])
def test_bad_jumps_are_refused(bad):
    with pytest.raises(UserInputError, match="jump"):
        SwitchedPolicy(Marker(), 3, jump=bad)


def test_the_benchmark_row_uses_the_committed_selection():
    import json

    from agents.benchmarking.registry import standard_policies
    from agents.rl.switched import SELECTED_AMPLITUDE_GUARD, SELECTED_BUMPLESS, SELECTED_TRANSIENT_STEPS

    selection = json.loads((ROOT / "docs" / "rl_study" / "switched" / "selection.json").read_text())
    assert selection["transient_steps"] == SELECTED_TRANSIENT_STEPS
    assert selection["bumpless"] == SELECTED_BUMPLESS
    assert selection["amplitude_guard"] == SELECTED_AMPLITUDE_GUARD
    dagger = ROOT / "agents" / "pretrained" / "dagger.zip"
    row = standard_policies(include=["switched"], models={"switched": dagger})
    assert row["switched"].transient_steps == SELECTED_TRANSIENT_STEPS
    assert row["switched"].bumpless == SELECTED_BUMPLESS
    assert row["switched"].amplitude_guard == SELECTED_AMPLITUDE_GUARD


def _selected_study_runs(study, selected: dict, run: int) -> list[str]:
    """A switched study's runs, after checking that ``selected`` is its selection on the tuning
    scenarios and that ``run`` is its run with the lowest tuning error at that selection."""
    import json

    selection = json.loads((study / "selection.json").read_text())
    assert {k: selection[k] for k in selected} == selected
    report = json.loads((study / "study.json").read_text())
    (runs,) = [entry["runs"] for entry in report["learners"].values()]
    handover = "bumpless" if selection["bumpless"] else "plain"
    errors = selection["tuning_error"][handover][str(selection["transient_steps"])]
    assert len(errors) == len(runs) and run == int(np.argmin(errors))
    return runs


def test_the_ensemble_row_uses_the_committed_selection_and_ensemble():
    """The switched_ensemble row: the ensemble study's selection (tuning scenarios), and the
    packaged ensemble is that study's run with the lowest tuning error there, member for
    member byte for byte the run folders' selected students."""
    import json

    from agents.benchmarking.registry import packaged_models, standard_policies
    from agents.rl.ensemble import EnsemblePolicy
    from agents.rl.switched import SELECTED_ENSEMBLE

    folder = ROOT / "agents" / "pretrained" / "dagger_ensemble"
    provenance = json.loads((folder / "provenance.json").read_text())
    runs = _selected_study_runs(ROOT / provenance["study"], SELECTED_ENSEMBLE, provenance["run"])
    members = [f"{run}/best_model.zip" for run in runs[provenance["run"]].split("+")]
    assert provenance["members"] == members
    zips = sorted(folder.glob("*.zip"))
    assert [p.read_bytes() for p in zips] == [(ROOT / m).read_bytes() for m in members]
    row = standard_policies(include=["switched_ensemble"], models=packaged_models())["switched_ensemble"]
    assert isinstance(row, SwitchedPolicy) and isinstance(row.student, EnsemblePolicy)
    assert [m.path for m in row.student.members] == [str(p) for p in zips]
    assert row.transient_steps == SELECTED_ENSEMBLE["transient_steps"]
    assert row.bumpless == SELECTED_ENSEMBLE["bumpless"]
    assert row.amplitude_guard == SELECTED_ENSEMBLE["amplitude_guard"]


def _handover_command(bumpless: bool) -> tuple[float, int]:
    """The first command of the feedback controller after the Marker student's 3 steps, on a
    target of 0.5 v_top and a measured 0.3 v_top (no integration: the velocity is not settled)."""
    policy = SwitchedPolicy(Marker(), transient_steps=3, bumpless=bumpless)
    obs = _obs([0.5])
    obs[:, OBS_MEAN_VELOCITY] = 0.3
    state = None
    for k in range(4):
        actions, state = policy.predict(obs, state=state, episode_start=np.array([k == 0]))
    assert actions[0, 0] != MARK  # the feedback controller's step
    return 0.5 * (float(actions[0, 0]) + 1.0) * np.pi, 1 if actions[0, 1] >= 0 else -1


def test_a_bumpless_handover_continues_the_students_command():
    """The nominal exact map (an independent evaluation of the handed-over command) gives the
    feedback controller's first command the student's velocity; without it, the PI's own."""
    vmap = exact_velocity_map(VibroParams.prototype())
    v_top = float(vmap.v_max)
    student_velocity = float(vmap.velocity(0.5 * (float(MARK) + 1.0) * np.pi, 1)) / v_top
    phi0, sign = _handover_command(bumpless=True)
    assert float(vmap.velocity(phi0, sign)) / v_top == pytest.approx(student_velocity, abs=2e-3)
    phi0, sign = _handover_command(bumpless=False)
    pi_command = 0.5 + 0.25 * (0.5 - 0.3)  # r + kp e, the integral still 0
    assert float(vmap.velocity(phi0, sign)) / v_top == pytest.approx(pi_command, abs=2e-3)
    assert abs(pi_command - student_velocity) > 0.05


def test_bumpless_with_zero_transient_steps_is_the_feedback_controller(student):
    switched = rollout(SwitchedPolicy(student, 0, bumpless=True), EPISODES, {}, steps=14)
    feedback = rollout(FeedbackController(), EPISODES, {}, steps=14)
    np.testing.assert_array_equal(switched.phase_command, feedback.phase_command)


@pytest.mark.parametrize("bad", ["yes", 1, None])
def test_bad_bumpless_values_are_refused(bad):
    with pytest.raises(UserInputError, match="bumpless"):
        SwitchedPolicy(Marker(), 3, bumpless=bad)


def test_bumpless_needs_the_exact_map_feedforward():
    with pytest.raises(UserInputError, match="exact-map feedforward"):
        SwitchedPolicy(Marker(), 3, base=FeedbackController(feedforward="averaged"), bumpless=True)


def test_the_distilled_rows_use_the_committed_selection_and_student():
    """The distilled rows: the distilled study's selection (tuning scenarios); the packaged
    student is that study's run with the lowest tuning error there, byte for byte its run
    folder's selected student, whose teacher is the packaged ensemble."""
    import json

    from agents.benchmarking.registry import packaged_models, standard_policies
    from agents.rl.policy import SB3Policy
    from agents.rl.switched import SELECTED_DISTILLED

    provenance = json.loads((ROOT / "agents" / "pretrained" / "distilled.json").read_text())
    study = ROOT / provenance["selected"]["study"]
    runs = _selected_study_runs(study, SELECTED_DISTILLED, provenance["selected"]["run"])
    folder = ROOT / runs[provenance["selected"]["run"]]
    assert str(folder.relative_to(ROOT)) == provenance["selected"]["folder"]
    packaged = ROOT / "agents" / "pretrained" / "distilled.zip"
    assert packaged.read_bytes() == (folder / "best_model.zip").read_bytes()
    assert json.loads((folder / "dagger_settings.json").read_text())["teacher"] == "dagger_ensemble"
    rows = standard_policies(include=["distilled", "switched_distilled"], models=packaged_models())
    assert isinstance(rows["distilled"], SB3Policy) and rows["distilled"].path == str(packaged)
    switched = rows["switched_distilled"]
    assert isinstance(switched, SwitchedPolicy) and switched.student.path == str(packaged)
    assert switched.transient_steps == SELECTED_DISTILLED["transient_steps"]
    assert switched.bumpless == SELECTED_DISTILLED["bumpless"]
    assert switched.amplitude_guard == SELECTED_DISTILLED["amplitude_guard"]
