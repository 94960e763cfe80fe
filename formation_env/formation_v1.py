"""PettingZoo's versioned module for the v1 formation task (``from formation_env import
formation_v1``; ``formation_v1.parallel_env(n_robots=8, spacing="fixed")``).

v1 makes the task a formation: the right shape *and* the right spacing along the curve.
It sets :data:`formation_env.task.registry.V1_DEFAULTS` (even spacing, 1200 steps, the
distance and spacing rewards) under the caller's keyword arguments; the observation gains
the ring fields and success requires the spacing (:mod:`formation_env.task`). The v0
module keeps the previous task unchanged; :mod:`formation_env.formation_v2` rewards what
learns.
"""

from __future__ import annotations

from formation_env.envs.pettingzoo_env import FormationParallelEnv
from formation_env.envs.versioned import versioned
from formation_env.task.registry import V1_DEFAULTS

__all__ = ["FormationParallelEnv", "env", "parallel_env", "raw_env"]

parallel_env, raw_env, env = versioned(V1_DEFAULTS, "v1")
