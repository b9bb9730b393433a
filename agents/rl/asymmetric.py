"""Asymmetric actor-critic for PPO (issue 22, learner (a); Pinto et al. 2017, "Asymmetric
Actor Critic for Image-Based Robot Learning"): the critic sees the deployable observation
and the env's privileged information, the actor the deployable observation only.

The env's privileged option (``observation: {privileged: {enabled: true}}``,
:mod:`vibrobot_env.envs.options`) makes the observation ``Dict({"observation": Box,
"privileged": Box(14)})``.  :class:`AsymmetricActorCriticPolicy` is SB3's
``MultiInputActorCriticPolicy`` with two features extractors that are not shared: the actor's
(:class:`ObservationKeyExtractor`) flattens the ``observation`` key alone, the critic's
(SB3's ``CombinedExtractor``) both keys, concatenated in the space's order (``observation``
then ``privileged``).  Since the two give features of different widths, the actor's and the
critic's MLPs are built on their own widths (:class:`AsymmetricMlpExtractor`).

The privileged part therefore reaches the value estimate (and through the advantages, the
gradient), never the action: the trained actor runs on what a robot measures.  Its exported
float64 actor (:mod:`agents.rl.exported_actor`) records the key it reads
(``input_keys == ("observation",)``), so :class:`agents.rl.policy.SB3Policy` runs it on the
deployable observation and the benchmark builds the suite's env without the privileged
option.

Name it in a hyperparameter file by its class path:
``policy: agents.rl.asymmetric.AsymmetricActorCriticPolicy`` (configs/ppo/vibrobot_asymmetric.yaml);
a saved model reloads it by that path (SB3 pickles the class by reference).
"""

from __future__ import annotations

from typing import Any

import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, MlpExtractor
from torch import nn

from vibrobot_env.envs.data_contract import OBS_KEY

__all__ = ["AsymmetricActorCriticPolicy", "AsymmetricMlpExtractor", "ObservationKeyExtractor"]


class ObservationKeyExtractor(BaseFeaturesExtractor):
    """The features of one key of a Dict observation: that key's Box, flattened; the other
    keys are never read."""

    def __init__(self, observation_space: spaces.Dict, key: str = OBS_KEY):
        if not isinstance(observation_space, spaces.Dict) or key not in observation_space.spaces:
            raise ValueError(
                f"ObservationKeyExtractor needs a Dict observation space with the key {key!r}, "
                f"got {observation_space!r}"
            )
        sub = observation_space.spaces[key]
        if not isinstance(sub, spaces.Box):
            raise ValueError(f"ObservationKeyExtractor: key {key!r} must be a Box, got {sub!r}")
        super().__init__(observation_space, spaces.flatdim(sub))
        self.key = key
        self.flatten = nn.Flatten()

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return self.flatten(observations[self.key])


class AsymmetricMlpExtractor(nn.Module):
    """SB3's ``MlpExtractor`` (the attributes ``policy_net``, ``value_net``, ``latent_dim_pi``,
    ``latent_dim_vf``, the methods ``forward_actor``, ``forward_critic``) with the actor's
    and the critic's input widths apart: ``policy_net`` takes ``actor_dim`` features,
    ``value_net`` ``critic_dim``.  ``net_arch`` is ``dict(pi=[...], vf=[...])`` or a list
    (both), as for ``MlpExtractor``."""

    def __init__(
        self,
        actor_dim: int,
        critic_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: th.device | str = "auto",
    ):
        super().__init__()
        actor = MlpExtractor(actor_dim, net_arch, activation_fn, device)
        critic = MlpExtractor(critic_dim, net_arch, activation_fn, device)
        self.policy_net, self.latent_dim_pi = actor.policy_net, actor.latent_dim_pi
        self.value_net, self.latent_dim_vf = critic.value_net, critic.latent_dim_vf

    def forward(self, features: tuple[th.Tensor, th.Tensor]) -> tuple[th.Tensor, th.Tensor]:
        """``(actor features, critic features)`` -> ``(latent_pi, latent_vf)``."""
        pi_features, vf_features = features
        return self.forward_actor(pi_features), self.forward_critic(vf_features)

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


class AsymmetricActorCriticPolicy(MultiInputActorCriticPolicy):
    """PPO's actor-critic with an actor on the ``observation`` key and a critic on every key
    (module docstring).  Takes ``MultiInputActorCriticPolicy``'s arguments;
    ``features_extractor_class`` / ``features_extractor_kwargs`` are the critic's (default
    ``CombinedExtractor``), ``actor_key`` the key the actor reads (default ``observation``).
    ``share_features_extractor`` must be False (the default here)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        lr_schedule: Any,
        *args: Any,
        actor_key: str = OBS_KEY,
        share_features_extractor: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor,
        **kwargs: Any,
    ):
        if share_features_extractor:
            raise ValueError(
                "AsymmetricActorCriticPolicy: share_features_extractor must be False (the actor "
                "and the critic read different keys)"
            )
        if not isinstance(observation_space, spaces.Dict) or actor_key not in observation_space.spaces:
            raise ValueError(
                f"AsymmetricActorCriticPolicy needs a Dict observation with the key {actor_key!r} "
                "(the env's privileged option: observation: {privileged: {enabled: true}}), "
                f"got {observation_space!r}"
            )
        self.actor_key = actor_key
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            *args,
            share_features_extractor=False,
            features_extractor_class=features_extractor_class,
            **kwargs,
        )

    def make_features_extractor(self) -> BaseFeaturesExtractor:
        """The actor's extractor on the first call (``ActorCriticPolicy.__init__`` makes the
        actor's first), the critic's afterwards."""
        if getattr(self, "pi_features_extractor", None) is None:
            return ObservationKeyExtractor(self.observation_space, self.actor_key)
        return super().make_features_extractor()

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = AsymmetricMlpExtractor(
            self.pi_features_extractor.features_dim,
            self.vf_features_extractor.features_dim,
            self.net_arch,
            self.activation_fn,
            self.device,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(actor_key=self.actor_key, share_features_extractor=False)
        return data
