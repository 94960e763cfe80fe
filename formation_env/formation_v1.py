"""PettingZoo's versioned module for the v1 formation task (``from formation_env import
formation_v1``; ``formation_v1.parallel_env(n_robots=8, spacing="fixed")``).

v1 makes the task a formation: the right shape *and* the right spacing along the curve.
It sets :data:`formation_env.task.registry.V1_DEFAULTS` (even spacing, 1200 steps, the
spacing reward) under the caller's keyword arguments; the observation gains the ring
fields and success requires the spacing (:mod:`formation_env.task`). The v0 module keeps
the previous task unchanged.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import AECEnv

from formation_env.envs.pettingzoo_env import FormationParallelEnv
from formation_env.envs.pettingzoo_env import env as _env
from formation_env.envs.pettingzoo_env import raw_env as _raw_env
from formation_env.task.registry import V1_DEFAULTS

__all__ = ["FormationParallelEnv", "env", "parallel_env", "raw_env"]


def _kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in V1_DEFAULTS.items() if k != "reward_weights"}
    if "rewards" not in kwargs:
        out["reward_weights"] = dict(V1_DEFAULTS["reward_weights"])
    out.update(kwargs)
    return out


def parallel_env(**kwargs: Any) -> FormationParallelEnv:
    """The v1 ParallelEnv: :class:`FormationParallelEnv` with the v1 defaults."""
    return FormationParallelEnv(**_kwargs(kwargs))


def raw_env(**kwargs: Any) -> AECEnv:
    """The v1 AEC env without PettingZoo's order-enforcing wrapper."""
    return _raw_env(**_kwargs(kwargs))


def env(**kwargs: Any) -> AECEnv:
    """The v1 AEC env."""
    return _env(**_kwargs(kwargs))
