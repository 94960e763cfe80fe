"""PettingZoo's versioned module for the formation environment (``from formation_env import
formation_v0``; ``formation_v0.parallel_env(n_robots=8)``).

Following PettingZoo's module convention it exposes ``env`` (AEC, via
``parallel_to_aec``), ``raw_env`` (AEC without the order-enforcing wrapper) and
``parallel_env``. The version suffix changes whenever the observation, action, reward or
dynamics change in a way that breaks trained policies. PettingZoo 1.27 also has a registry:
this module is its entry point for ``formation_env/formation-v0``
(see :mod:`formation_env.registration`).
"""

from __future__ import annotations

from formation_env.envs.pettingzoo_env import FormationParallelEnv, env, parallel_env, raw_env

__all__ = ["FormationParallelEnv", "env", "parallel_env", "raw_env"]
