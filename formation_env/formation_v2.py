"""PettingZoo's versioned module for the v2 formation task (``from formation_env import
formation_v2``; ``formation_v2.parallel_env(n_robots=8, spacing="fixed")``).

v2 is the v1 formation (shape, spacing, success criterion and observation unchanged) with
the reward that learns: :data:`formation_env.task.registry.V2_DEFAULTS`, the weights of
:data:`formation_env.config.LEARNING_REWARD_WEIGHTS` (geometric distance, the two
precision bonuses, the link error, contacts and proximity; :mod:`formation_env.rewards`),
and the task's default episode length. An env built by keywords with a ``spacing`` is
this version's task.
"""

from __future__ import annotations

from formation_env.envs.pettingzoo_env import FormationParallelEnv
from formation_env.envs.versioned import versioned
from formation_env.task.registry import V2_DEFAULTS

__all__ = ["FormationParallelEnv", "env", "parallel_env", "raw_env"]

parallel_env, raw_env, env = versioned(V2_DEFAULTS, "v2")
