"""EnsemblePolicy: the mean of its members' actions (agents/rl/ensemble.py)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agents.controllers.base import BasePolicy
from agents.evaluation.rollout import Episode, rollout
from agents.rl.ensemble import EnsemblePolicy, ensemble_members, load_trained_policy
from agents.rl.policy import SB3Policy
from vibrobot_env.errors import UserInputError

STUDENT = ROOT / "docs" / "rl_study" / "dagger" / "history_seed0" / "best_model.zip"
OTHER_STUDENT = ROOT / "docs" / "rl_study" / "dagger" / "history_seed1" / "best_model.zip"


class Linear(BasePolicy):
    """A stand-in member: phase ``tanh(w . obs)``, direction ``c`` (two different rules, so a
    swapped or dropped component shows)."""

    def __init__(self, w, c):
        self.w = np.asarray(w, dtype=np.float64)
        self.c = float(c)

    def _act(self, obs, state, deterministic):
        phase = np.tanh(obs @ self.w)
        return np.stack([phase, np.full(obs.shape[0], self.c)], axis=1), None


class Stateful(Linear):
    state_size = 2


obs_rows = arrays(np.float64, st.tuples(st.integers(1, 5), st.just(8)), elements=st.floats(-3, 3))
weights = arrays(np.float64, 8, elements=st.floats(-1, 1))
directions = st.floats(-1, 1)


@settings(max_examples=40, deadline=None)
@given(obs_rows, st.lists(st.tuples(weights, directions), min_size=2, max_size=4))
def test_the_action_is_the_mean_of_the_members_actions(obs, specs):
    """Each component against a hand-computed mean of the members' rules (float32: the env's
    action dtype); and it lies between the members' smallest and largest action."""
    members = [Linear(w, c) for w, c in specs]
    actions, state = EnsemblePolicy(members).predict(obs)
    assert state is None and actions.shape == (obs.shape[0], 2)
    phases = np.array([np.tanh(obs @ w).astype(np.float32) for w, _ in specs], dtype=np.float64)
    signs = np.array([c for _, c in specs], dtype=np.float32).astype(np.float64)
    np.testing.assert_allclose(actions[:, 0], phases.mean(axis=0), rtol=0, atol=1e-6)
    np.testing.assert_allclose(actions[:, 1], signs.mean(), rtol=0, atol=1e-6)
    assert np.all(actions[:, 0] >= phases.min(axis=0) - 1e-6)
    assert np.all(actions[:, 0] <= phases.max(axis=0) + 1e-6)


def test_a_single_observation_gives_a_single_action():
    action, _ = EnsemblePolicy([Linear(np.ones(8), 1.0), Linear(-np.ones(8), -0.5)]).predict(np.full(8, 0.1))
    assert action.shape == (2,)
    assert action[0] == pytest.approx(0.0, abs=1e-7)  # tanh(0.8) and tanh(-0.8)
    assert action[1] == pytest.approx(0.25)


def test_copies_of_one_student_are_that_student(tmp_path):
    """Two copies of a DAgger student, loaded from a folder: the rollout of the student alone,
    bit for bit ((x + x) / 2 == x), with the student's env options (its history)."""
    for name in ("a.zip", "b.zip"):
        shutil.copy(STUDENT, tmp_path / name)
    ensemble = load_trained_policy(tmp_path)
    student = SB3Policy.load(STUDENT)
    assert isinstance(ensemble, EnsemblePolicy) and len(ensemble.members) == 2
    assert ensemble.env_overrides == student.env_overrides != {}
    episodes = [Episode(schedule=[0.4] * 6 + [-0.3] * 6, seed=3), Episode(schedule=[0.7] * 12, seed=4)]
    ro_ensemble = rollout(ensemble, episodes, None, steps=12)
    ro_student = rollout(student, episodes, None, steps=12)
    np.testing.assert_array_equal(ro_ensemble.phase_command, ro_student.phase_command)
    np.testing.assert_array_equal(ro_ensemble.sign, ro_student.sign)
    np.testing.assert_array_equal(ro_ensemble.velocity, ro_student.velocity)


def test_two_students_average_their_commands():
    """Two different students: the ensemble's first command is the mean of theirs."""
    a, b = SB3Policy.load(STUDENT), SB3Policy.load(OTHER_STUDENT)
    obs = np.zeros((1, a.obs_sizes[0]))
    obs[0, 0] = 0.5  # a target, the rest at rest
    mean = (a.predict(obs)[0].astype(np.float64) + b.predict(obs)[0].astype(np.float64)) / 2
    assert not np.allclose(a.predict(obs)[0], b.predict(obs)[0])
    np.testing.assert_allclose(EnsemblePolicy([a, b]).predict(obs)[0], mean, atol=1e-7)


def test_load_trained_policy_reads_a_file_as_one_model():
    policy = load_trained_policy(STUDENT)
    assert isinstance(policy, SB3Policy) and policy.path == str(STUDENT)


def test_the_packaged_ensemble_loads_by_name_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ensemble = load_trained_policy("dagger_ensemble")
    folder = ROOT / "agents" / "pretrained" / "dagger_ensemble"
    assert isinstance(ensemble, EnsemblePolicy)
    assert [m.path for m in ensemble.members] == [str(p) for p in sorted(folder.glob("*.zip"))]
    assert isinstance(load_trained_policy("ppo_memory"), SB3Policy)


def test_bad_ensembles_are_refused(tmp_path):
    with pytest.raises(UserInputError, match="at least two members, got 1"):
        EnsemblePolicy([Linear(np.ones(8), 1.0)])
    with pytest.raises(UserInputError, match="member 1 .*has a state"):
        EnsemblePolicy([Linear(np.ones(8), 1.0), Stateful(np.ones(8), 1.0)])
    wide = Linear(np.ones(9), 1.0)
    wide.obs_sizes = (9,)
    with pytest.raises(UserInputError, match=r"member 1 .*width \(9,\), member 0 of width"):
        EnsemblePolicy([Linear(np.ones(8), 1.0), wide])
    history = SB3Policy.load(STUDENT)
    plain = SB3Policy.load(ROOT / "agents" / "pretrained" / "ppo.zip")
    with pytest.raises(UserInputError, match="member 1 .*width"):
        EnsemblePolicy([history, plain])
    overrides = Linear(np.ones(8), 1.0)
    overrides.__class__ = type("WithOptions", (Linear,), {"env_overrides": {"observation": {"x": 1}}})
    with pytest.raises(UserInputError, match="member 1 .*needs the env options"):
        EnsemblePolicy([Linear(np.ones(8), 1.0), overrides])
    with pytest.raises(UserInputError, match="not a folder"):
        ensemble_members(tmp_path / "missing")
    shutil.copy(STUDENT, tmp_path / "only.zip")
    with pytest.raises(UserInputError, match="at least two model zips, found 1"):
        ensemble_members(tmp_path)


def test_members_are_read_in_name_order(tmp_path):
    for name in ("b.zip", "a.zip", "c.zip"):
        shutil.copy(STUDENT, tmp_path / name)
    (tmp_path / "provenance.json").write_text(json.dumps({}))
    assert [p.name for p in ensemble_members(tmp_path)] == ["a.zip", "b.zip", "c.zip"]
