"""An ensemble of trained policies: the mean of their actions, :class:`EnsemblePolicy`.

Students trained alike but with different seeds (the DAgger students of
:mod:`agents.rl.dagger`) fit the oracle's labels with errors of their own: on the tuning
scenarios a single history student's error varies from 0.039 to 0.041 with its seed when
switched with the feedback controller (:mod:`agents.rl.switched`).  The mean of the members'
actions averages the seed's part away, the deep-ensemble idea (Lakshminarayanan et al. 2017)
applied to a regression policy.  The measurements (three members capture most of the gain)
are in docs/rl_study.md, "An ensemble of students".

The members must be stateless (no LSTM) and read the same observation (the same layout and
env options): the ensemble is then a policy of that observation, deployable when its
members are.  Both action components are averaged: the phase command, and the detuning sign's
component (the env takes its sign), so that the sign is a vote weighted by each member's
confidence.  ``deterministic=False`` averages the members' samples.

On disk an ensemble is a folder of model zips (``vibrobot train`` run files or copies of
them); :meth:`EnsemblePolicy.load` loads every ``*.zip`` in it, in name order, and
:func:`load_trained_policy` loads a model zip or such a folder (the benchmark's trained rows and
``vibrobot benchmark --agent``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.controllers.base import BasePolicy
from agents.rl.policy import SB3Policy
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import packaged_file

__all__ = ["EnsemblePolicy", "ensemble_members", "load_trained_policy"]


def ensemble_members(folder: str | os.PathLike[str]) -> list[Path]:
    """The model zips of the ensemble in ``folder``, in name order (``UserInputError`` if it
    is not a folder or holds fewer than two)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserInputError(f"ensemble {str(folder)!r}: not a folder of model zips")
    members = sorted(folder.glob("*.zip"))
    if len(members) < 2:
        raise UserInputError(
            f"ensemble {str(folder)!r}: an ensemble needs at least two model zips, found {len(members)}"
        )
    return members


class EnsemblePolicy(BasePolicy):
    """The mean of ``members``' actions (module docstring).  ``members``: at least two
    stateless policies with the same observation (``obs_sizes`` and ``env_overrides``)."""

    name = "ensemble"

    def __init__(self, members: Sequence[Any]):
        members = list(members)
        if len(members) < 2:
            raise UserInputError(f"an ensemble needs at least two members, got {len(members)}")
        first = members[0]
        for i, member in enumerate(members):
            if getattr(member, "state_size", 0) != 0:
                raise UserInputError(
                    f"ensemble member {i} ({member!r}) has a state (a recurrent policy); "
                    "an ensemble averages stateless members only"
                )
            if tuple(member.obs_sizes) != tuple(first.obs_sizes):
                raise UserInputError(
                    f"ensemble member {i} ({member!r}) reads observations of width "
                    f"{tuple(member.obs_sizes)}, member 0 of width {tuple(first.obs_sizes)}"
                )
            options = getattr(member, "env_overrides", {})
            if options != getattr(first, "env_overrides", {}):
                raise UserInputError(
                    f"ensemble member {i} ({member!r}) needs the env options {options}, "
                    f"member 0 {getattr(first, 'env_overrides', {})}"
                )
        self.members = members
        self.obs_sizes = tuple(first.obs_sizes)

    @classmethod
    def load(cls, folder: str | os.PathLike[str], v_top: float | None = None) -> EnsemblePolicy:
        """The ensemble of the model zips in ``folder`` (:func:`ensemble_members`), each loaded
        as :meth:`agents.rl.policy.SB3Policy.load` loads it (``v_top`` checked for each)."""
        return cls([SB3Policy.load(path, v_top=v_top) for path in ensemble_members(folder)])

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The members' (one for all of them)."""
        return getattr(self.members[0], "env_overrides", {})

    def _act(self, obs, state, deterministic):
        actions = [
            np.asarray(member.predict(obs, deterministic=deterministic)[0], dtype=np.float64)
            for member in self.members
        ]
        return sum(actions[1:], actions[0]) / len(actions), None

    def __repr__(self) -> str:
        return f"{type(self).__name__}([{', '.join(repr(m) for m in self.members)}])"


def load_trained_policy(path: str | os.PathLike[str], v_top: float | None = None) -> BasePolicy:
    """A model zip as :meth:`agents.rl.policy.SB3Policy.load` loads it (also a packaged model's
    name, ``"ppo_memory"``), or the ensemble of a folder of them (:meth:`EnsemblePolicy.load`;
    also a packaged ensemble's name, ``"dagger_ensemble"``, from any working directory)."""
    folder = Path(path)
    if not folder.exists() and len(folder.parts) == 1:
        packaged = packaged_file("agents", "pretrained", folder.name)
        folder = packaged if packaged.is_dir() else folder
    if folder.is_dir():
        return EnsemblePolicy.load(folder, v_top=v_top)
    return SB3Policy.load(path, v_top=v_top)
