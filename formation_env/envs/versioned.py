"""The constructors of a versioned PettingZoo module: the env with a version's defaults.

Why one place: ``formation_v1`` and ``formation_v2`` differ only in the keyword defaults
they set (:data:`formation_env.task.registry.V1_DEFAULTS`, ``V2_DEFAULTS``); the caller's
keywords override them; a mapping of reward weights changes only the terms it names.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from pettingzoo import AECEnv

from formation_env.envs.pettingzoo_env import FormationParallelEnv
from formation_env.envs.pettingzoo_env import env as _env
from formation_env.envs.pettingzoo_env import raw_env as _raw_env

__all__ = ["VersionedConstructors", "versioned"]


class VersionedConstructors(NamedTuple):
    """PettingZoo's three module-level constructors of one version."""

    parallel_env: Callable[..., FormationParallelEnv]
    raw_env: Callable[..., AECEnv]
    env: Callable[..., AECEnv]


def versioned(defaults: Mapping[str, Any], version: str) -> VersionedConstructors:
    """The constructors of the env with ``defaults`` under the caller's keywords."""

    def merged(kwargs: dict[str, Any]) -> dict[str, Any]:
        out = {**defaults, **kwargs}
        given = kwargs.get("reward_weights", kwargs.get("rewards"))
        if "reward_weights" in defaults and (given is None or isinstance(given, Mapping)):
            # a partial mapping changes only the terms it names (unknown ones are refused
            # by the config); a RewardWeights instance replaces the version's weights
            out.pop("rewards", None)
            out["reward_weights"] = {**defaults["reward_weights"], **(given or {})}
        elif "rewards" in kwargs:
            out.pop("reward_weights", None)
        return out

    def parallel_env(**kwargs: Any) -> FormationParallelEnv:
        return FormationParallelEnv(**merged(kwargs))

    def raw_env(**kwargs: Any) -> AECEnv:
        return _raw_env(**merged(kwargs))

    def env(**kwargs: Any) -> AECEnv:
        return _env(**merged(kwargs))

    parallel_env.__doc__ = (
        f"The {version} ParallelEnv: :class:`FormationParallelEnv` with the {version} defaults."
    )
    raw_env.__doc__ = f"The {version} AEC env without PettingZoo's order-enforcing wrapper."
    env.__doc__ = f"The {version} AEC env."
    return VersionedConstructors(parallel_env, raw_env, env)
