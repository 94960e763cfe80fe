"""The package's environments for RLlib, registered the RLlib way (``ray.tune.register_env``).

Why a registration at all: RLlib builds environments inside its env runners, which are
separate processes (on a cluster, separate machines) that never imported ``formation_env``,
and Gymnasium >= 1.0 loads no plugins, so ``gymnasium.make("formation_env/Ellipse5-v0")``
there fails with ``NamespaceNotFound``. :func:`register_rllib_envs` puts a creator for every
id into Ray's env registry, which the driver shares with every worker; after it,
``PPOConfig().environment("formation_env/Ellipse5-v0")`` works on any number of runners.

Registered names:

- every Gymnasium id of :data:`formation_env.registration.GYM_IDS` (the centralised
  single-agent env, ``env_config`` = keyword arguments of ``gymnasium.make``);
- :data:`MULTI_AGENT_ENV`: the PettingZoo ParallelEnv of a task, wrapped in RLlib's
  ``ParallelPettingZooEnv``, one agent per robot; ``env_config`` is
  ``{"task": NAME, "pool_seed": S, **env keyword overrides}``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["MULTI_AGENT_ENV", "make_multi_agent_env", "register_rllib_envs"]

#: RLlib env name of the multi-agent env (one agent per robot) of any task
MULTI_AGENT_ENV = "formation_env/MultiAgent"


def make_multi_agent_env(env_config: dict[str, Any]) -> Any:
    """``ParallelPettingZooEnv(formation_env.parallel_env(**task kwargs))`` for RLlib.

    Args:
        env_config: ``task`` (a task name or id, default ``ellipse5``), ``pool_seed`` (seed of
            a random-shape task's training pool, default 0) and any env keyword argument that
            overrides the task's (``max_cycles``, ``reward_weights`` ...). RLlib's
            ``EnvContext`` (a dict) is accepted as it is.

    Raises:
        ValueError: an unknown task.
    """
    import numba
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import formation_env
    from formation_env.training.ppo import task_env_kwargs

    # an env runner steps one swarm at a time, far below the kernel's parallel size, and
    # idle OpenMP workers spinning beside torch's inference only take its CPU
    numba.set_num_threads(1)
    cfg = dict(env_config)
    task = cfg.pop("task", "ellipse5")
    kwargs = task_env_kwargs(task, pool_seed=int(cfg.pop("pool_seed", 0)))
    kwargs.update(cfg)
    return ParallelPettingZooEnv(formation_env.parallel_env(**kwargs))


def _gym_creator(env_id: str) -> Any:
    def create(env_config: dict[str, Any]) -> Any:
        import gymnasium

        import formation_env  # noqa: F401 - registers the ids in this process

        return gymnasium.make(env_id, **dict(env_config))

    create.__name__ = f"make[{env_id}]"
    return create


def register_rllib_envs() -> None:
    """Register every id and :data:`MULTI_AGENT_ENV` with RLlib (``ray.tune.register_env``).

    Call it in the driver before building an algorithm; it may be called any number of times.

    Raises:
        ImportError: Ray is not installed (one line naming the extra).
    """
    from formation_env.ray_backend import import_ray
    from formation_env.registration import GYM_IDS

    import_ray()
    from ray.tune.registry import register_env

    register_env(MULTI_AGENT_ENV, make_multi_agent_env)
    for env_id in GYM_IDS:
        register_env(env_id, _gym_creator(env_id))
