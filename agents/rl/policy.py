"""A saved SB3 model (PPO, SAC, ...) behind the common ``predict`` interface: :class:`SB3Policy`."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from agents.controllers.base import BasePolicy
from agents.rl.algorithms import algorithm_name
from agents.rl.exported_actor import ExportedActor
from agents.rl.model_files import (
    check_compatible,
    load_model,
    normalization_from_metadata,
    privileged_normalization_from_metadata,
    read_metadata,
    trained_layout,
    zip_path,
)
from vibrobot_env.envs.data_contract import N_PRIVILEGED, OBS_KEY, PRIVILEGED_KEY
from vibrobot_env.envs.options import env_options
from vibrobot_env.errors import UserInputError
from vibrobot_env.files import find_file

__all__ = ["SB3Policy"]


class SB3Policy(BasePolicy):
    """A saved model of any algorithm of :mod:`agents.rl.algorithms` behind the common
    ``predict`` interface, with its VecNormalize observation statistics applied, read from
    the model's JSON metadata (:func:`agents.rl.model_files.normalization_from_metadata`);
    the ``*_vecnormalize.pkl`` beside the model is never read (a pickle runs code when it is
    loaded).

    ``SB3Policy.load(path, v_top=env.engine.scales.velocity)`` also checks the velocity
    normalisation; ``path`` is a model zip, or the name of a packaged one (``"ppo_memory"``:
    ``agents/pretrained/ppo_memory.zip``, from any working directory).  Observations may be
    single or batched, of the layout the model was
    trained on (:attr:`obs_sizes`); a model trained with the error-integral observation asks
    for it in :attr:`env_overrides` (the benchmark's rollout builds its env with them).
    :attr:`name` is the algorithm's zoo name (``ppo``, ``sac``, ``ppo_lstm``).  A recurrent
    model (RecurrentPPO, ``ppo_lstm``) has a state per episode, its LSTM's ``[h, c]``
    (:attr:`state_size` > 0): ``predict`` takes and returns it, zero where
    ``episode_start`` is True, as the benchmark's rollout threads it.  A model trained
    as a residual on the feedback controller (metadata ``residual``,
    :mod:`agents.rl.residual`) loads as a :class:`agents.rl.residual.ResidualPolicy` around it.

    **Reproducible across machines.**  ``predict(..., deterministic=True)`` runs the model's
    :class:`~agents.rl.exported_actor.ExportedActor` (float64, a fixed order of operations),
    not torch: the same actions on any CPU, thread count or torch version.  The actor is read
    from the zip (member ``vibrobot_actor.npz``, written by ``save_model``; no torch needed) or,
    for an older zip, exported from the SB3 model at load time.  The normalised observation is
    rounded to float32, as VecNormalize gives it to the network.  ``deterministic=False``
    samples through the SB3 model (:attr:`model`, loaded with torch on first use), as SB3 does.

    **Models on the privileged Dict observation** (the env's option ``observation.privileged``;
    the exported actor's ``input_keys`` say what the actor reads):

    * the asymmetric actor (:mod:`agents.rl.asymmetric`, ``input_keys == ("observation",)``)
      is deployable: :attr:`env_overrides` drop the privileged option, so the benchmark's env
      gives the deployable observation alone, and the actor runs on it;
    * a privileged teacher (``MultiInputPolicy``, ``("observation", "privileged")``) is **not
      deployable**: :attr:`env_overrides` keep the option, so the benchmark's env rows are the
      observation followed by the 14 privileged components
      (:data:`~vibrobot_env.envs.data_contract.PRIVILEGED_COMPONENTS`), each part normalised
      with its own recorded statistics (:attr:`privileged`).
    """

    name = "sb3"

    def __init__(
        self,
        model: Any,
        meta: dict[str, Any],
        actor: ExportedActor | None = None,
        obs_mean: np.ndarray | None = None,
        obs_var: np.ndarray | None = None,
        clip_obs: float = 10.0,
        epsilon: float = 1e-8,
        path: str = "",
        device: str = "cpu",
    ):
        self._model = model
        self.actor = ExportedActor.from_sb3(model) if actor is None else actor
        self.meta = meta
        self.name = algorithm_name(meta.get("algorithm", "ppo"))
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)
        self.path = path
        self.device = device
        #: A recurrent actor's state per episode, ``[h, c]`` (RecurrentPPO; BasePolicy.predict
        #: carries it and sets it to zero where ``episode_start`` is True); 0: stateless.
        self.state_size = self.actor.state_size
        layout = trained_layout(meta)
        keys = self.actor.input_keys
        if keys not in ((), (OBS_KEY,), (OBS_KEY, PRIVILEGED_KEY)):
            raise UserInputError(f"model {path!r}: its actor reads the observation keys {list(keys)}")
        #: Whether the actor reads the privileged part (a teacher: not deployable).
        self.privileged = PRIVILEGED_KEY in keys
        self.obs_sizes = (layout.size + (N_PRIVILEGED if self.privileged else 0),)
        config = meta.get("env_config") or {}
        observation = dict(config.get("observation") or {})
        if keys == (OBS_KEY,):  # the asymmetric actor: deployable, the env without the option
            observation.pop(PRIVILEGED_KEY, None)
        self._env_overrides = {"observation": observation} if layout.version != 1 and observation else {}
        if (config.get("action") or {}).get("mode", "controls") != "controls":
            self._env_overrides["action"] = config["action"]  # e.g. velocity commands

    @property
    def env_overrides(self) -> dict[str, Any]:
        """The env options the model was trained with and needs at test time: its observation
        option (empty for layout version 1; without the privileged option for the asymmetric
        actor, class docstring) and a non-default action mode."""
        return self._env_overrides

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], v_top: float | None = None, device: str = "cpu"
    ) -> BasePolicy:
        zpath = zip_path(path) if not Path(path).exists() else Path(path)
        if not zpath.exists() and len(Path(path).parts) == 1:  # a packaged model by name ("ppo_memory")
            zpath = find_file(zpath.name, "agents", "pretrained", suffix=".zip")
        meta = read_metadata(zpath)
        norm = normalization_from_metadata(meta, source=f"model {str(zpath)!r}")
        actor = ExportedActor.from_model_zip(zpath)
        if actor is None:  # a zip saved before the exported actor: export it from torch
            model, meta = load_model(zpath, device=device, v_top=v_top)
            actor = ExportedActor.from_sb3(model)
        else:
            size = check_compatible(meta, v_top, source=f"model file {str(zpath)!r}").size
            size += N_PRIVILEGED if PRIVILEGED_KEY in actor.input_keys else 0
            actions = len(env_options(meta.get("env_config") or {}).action_components)
            if actor.input_size != size or actor.output_size != actions:
                raise UserInputError(
                    f"model file {str(zpath)!r}: its exported actor maps {actor.input_size} to "
                    f"{actor.output_size} values, the env {size} to {actions}"
                )
            model = None
        if norm is not None and PRIVILEGED_KEY in actor.input_keys:
            # a privileged teacher: its rows are [observation, privileged], each part
            # normalised with its own statistics (VecNormalize on the Dict)
            priv = privileged_normalization_from_metadata(meta, source=f"model {str(zpath)!r}")
            if priv is None:
                raise UserInputError(f"model {str(zpath)!r} records no normalisation of its privileged input")
            norm.mean, norm.var = np.concatenate([norm.mean, priv.mean]), np.concatenate([norm.var, priv.var])
        stats = () if norm is None else (norm.mean, norm.var, norm.clip_obs, norm.epsilon)
        policy = cls(model, meta, actor, *stats, path=str(zpath), device=device)
        if meta.get("residual") is None:
            return policy
        # deferred: stable-baselines3 (train extra) is optional
        from agents.rl.residual import ResidualPolicy

        return ResidualPolicy.from_metadata(policy, meta)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.obs_mean is None:
            return obs
        return np.clip(
            (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon), -self.clip_obs, self.clip_obs
        )

    @property
    def model(self) -> Any:
        """The SB3 model (loaded with torch on first use when the zip has an exported actor)."""
        if self._model is None:
            self._model, _ = load_model(self.path, device=self.device)
        return self._model

    def _act(self, obs, state, deterministic):
        if deterministic:
            # the normalised observation rounded to float32, as VecNormalize hands it to the
            # network in training and in the evaluation callback (which runs this actor too)
            return self.actor.step(self.normalize(obs).astype(np.float32), state)
        x = self.normalize(obs).astype(np.float32)
        if self.actor.recurrent:  # RecurrentPPO samples from its LSTM state (h, c), float32
            half = self.state_size // 2
            lstm_state = tuple(
                np.asarray(part, dtype=np.float32)[None] for part in (state[:, :half], state[:, half:])
            )
            starts = np.zeros(x.shape[0], dtype=bool)  # predict has reset the new episodes' state
            actions, (h, c) = self.model.predict(x, lstm_state, starts, deterministic=False)
            return np.clip(actions, -1.0, 1.0), np.concatenate([h[0], c[0]], axis=1).astype(np.float64)
        if self.actor.input_keys:  # a model on the Dict observation: the keys its actor reads
            size = self.obs_sizes[0] - (N_PRIVILEGED if self.privileged else 0)
            parts = {OBS_KEY: x[:, :size]}
            if self.privileged:
                parts[PRIVILEGED_KEY] = x[:, size:]
            x = parts
        actions, _ = self.model.predict(x, deterministic=False)
        return np.clip(actions, -1.0, 1.0), None

    def __repr__(self) -> str:
        steps = self.meta.get("num_timesteps")
        return f"{type(self).__name__}({self.path!r}, algorithm={self.name}, timesteps={steps})"
