"""A MAPPO-style centralised critic for the shared PPO policy: SB3 and torch only.

Centralised training, decentralised execution. During training every robot's slot carries
``[local observation | swarm state]``, where the swarm state is the PettingZoo env's
``state()`` (:meth:`formation_env.core.sim.FormationCore.state_vector`: every robot's
observation and the elapsed episode fraction). The value network reads the whole vector,
so the advantage of a robot's action is judged against where the whole swarm stands (the
spacing reward depends on the neighbours' moves, which a local critic cannot see). The
actor reads only the first ``local_dim`` entries, so at execution time the state part can
be anything, and :class:`formation_env.training.policy.PPOPolicy` fills it with zeros: a
checkpoint trained at one N runs at any N, like the independent policy.

The split lives in the MLP extractor (:class:`SplitMlpExtractor`), the one part of SB3's
``ActorCriticPolicy`` that already keeps the actor and critic networks apart, so PPO,
saving, loading and ``predict`` are SB3's own.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn

__all__ = ["SplitMlpExtractor", "CentralCriticPolicy"]


def _mlp(in_dim: int, sizes: list[int], activation_fn: type[nn.Module]) -> nn.Sequential:
    layers: list[nn.Module] = []
    last = in_dim
    for size in sizes:
        layers += [nn.Linear(last, size), activation_fn()]
        last = size
    return nn.Sequential(*layers)


class SplitMlpExtractor(nn.Module):
    """Actor MLP on the first ``local_dim`` features, critic MLP on all of them.

    Args:
        feature_dim: size of the whole input (local observation and swarm state).
        local_dim: size of the local observation, the actor's only input.
        net_arch: ``{"pi": [...], "vf": [...]}`` hidden layer sizes (or one list for both).
        activation_fn: the activation class.
    """

    def __init__(
        self,
        feature_dim: int,
        local_dim: int,
        net_arch: dict[str, list[int]] | list[int],
        activation_fn: type[nn.Module],
    ) -> None:
        super().__init__()
        if not 1 <= local_dim <= feature_dim:
            raise ValueError(f"local_dim must be in [1, {feature_dim}], got {local_dim}")
        arch = net_arch if isinstance(net_arch, dict) else {"pi": net_arch, "vf": net_arch}
        pi, vf = list(arch.get("pi", [])), list(arch.get("vf", []))
        self.local_dim = int(local_dim)
        self.policy_net = _mlp(local_dim, pi, activation_fn)
        self.value_net = _mlp(feature_dim, vf, activation_fn)
        self.latent_dim_pi = pi[-1] if pi else local_dim
        self.latent_dim_vf = vf[-1] if vf else feature_dim

    def forward(self, features: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(actor latent, critic latent)``."""
        return self.forward_actor(features), self.forward_critic(features)

    def forward_actor(self, features: torch.Tensor) -> torch.Tensor:
        """The actor's latent, from the local observation only."""
        return self.policy_net(features[..., : self.local_dim])

    def forward_critic(self, features: torch.Tensor) -> torch.Tensor:
        """The critic's latent, from the local observation and the swarm state."""
        return self.value_net(features)


class CentralCriticPolicy(ActorCriticPolicy):
    """SB3's ``MlpPolicy`` with a :class:`SplitMlpExtractor` (see the module doc).

    Args:
        *args: ``ActorCriticPolicy``'s (observation space, action space, schedule).
        local_dim: size of the local part of each observation (the actor's input).
        **kwargs: ``ActorCriticPolicy``'s keyword arguments (``net_arch``,
            ``activation_fn``, ``log_std_init`` ...).
    """

    def __init__(self, *args: Any, local_dim: int, **kwargs: Any) -> None:
        self.local_dim = int(local_dim)
        super().__init__(*args, **kwargs)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = SplitMlpExtractor(
            self.features_dim, self.local_dim, self.net_arch, self.activation_fn
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["local_dim"] = self.local_dim
        return data
