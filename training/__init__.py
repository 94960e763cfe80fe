"""PPO training for formation_env with stable-baselines3 (optional extra ``[train]``).

Modules (imported lazily, so ``import formation_env.training`` does not pull in torch):

- :mod:`formation_env.training.ppo`: the single-file recipe (``formation-env train``).
- :mod:`formation_env.training.vec_adapter`: SB3 ``VecEnv`` over the batched core, one slot per
  robot.
- :mod:`formation_env.training.supersuit_compat`: the SuperSuit route with its SB3 2.x pitfalls
  fixed.
- :mod:`formation_env.training.policy`: checkpoint I/O and ``PPOPolicy`` (``ppo:PATH`` in evaluate).
- :mod:`formation_env.training.callbacks`: progress bar, metrics, periodic evaluation, checkpoints.
- :mod:`formation_env.training.rllib_ppo`: the RLlib recipe (``formation-env train --backend
  rllib``; extra ``[rllib]``), with :mod:`~formation_env.training.rllib_env` (the envs for RLlib)
  and :mod:`~formation_env.training.rllib_policy` (``rllib:PATH`` in evaluate).
- :mod:`formation_env.training.benchmarl_task`: the formation tasks as BenchMARL tasks (extra
  ``[benchmarl]``, in its own venv; ``examples/benchmarl_mappo.py``). Not in ``__all__``: a
  star import must not need BenchMARL.
"""

from __future__ import annotations

__all__ = [
    "ppo",
    "vec_adapter",
    "supersuit_compat",
    "policy",
    "callbacks",
    "rllib_ppo",
    "rllib_env",
    "rllib_policy",
]


def __getattr__(name: str) -> object:
    if name in __all__:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
