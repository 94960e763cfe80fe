"""The environment APIs over the batched core: PettingZoo, Gymnasium, native VectorEnv."""

from __future__ import annotations

from formation_env.envs.gym_env import FormationEnv
from formation_env.envs.pettingzoo_env import FormationParallelEnv, env, parallel_env, raw_env
from formation_env.envs.vector_env import FormationVectorEnv

__all__ = [
    "FormationParallelEnv",
    "FormationEnv",
    "FormationVectorEnv",
    "env",
    "parallel_env",
    "raw_env",
]
