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
- :data:`ROBOT_SLOTS_ENV`: the batched route, B swarms of a task as a Gymnasium
  ``VectorEnv`` of B·N single-robot slots
  (:class:`~formation_env.training.robot_slots.RobotSlotVectorEnv`), for RLlib's
  single-agent env runners with ``gym_env_vectorize_mode="VECTOR_ENTRY_POINT"``: RLlib
  passes ``num_envs`` (the slots, a multiple of N) into ``env_config``, which otherwise is
  ``{"task": NAME, "pool_seed": S, **env keyword overrides}``;
- :data:`MULTI_AGENT_ENV`: the general route, the PettingZoo ParallelEnv of a task wrapped
  in RLlib's ``ParallelPettingZooEnv``, one agent per robot; ``env_config`` is
  ``{"task": NAME, "pool_seed": S, **env keyword overrides}``.

Which to use: the robot slots whenever one policy is shared by every robot (parameter
sharing, the recipe's default): RLlib then keeps one light episode per slot and the
simulator steps all swarms in one call (about 20x the multi-agent route's robot-steps/s
here, ``docs/performance.md``). The multi-agent route for what slots cannot express:
policies per robot or per team, agents that see other agents' actions, or any RLlib
multi-agent feature (``policy_mapping_fn``, per-agent connectors).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "MULTI_AGENT_ENV",
    "ROBOT_SLOTS_ENV",
    "make_multi_agent_env",
    "make_robot_slots_env",
    "register_rllib_envs",
]

#: RLlib env name of the multi-agent env (one agent per robot) of any task
MULTI_AGENT_ENV = "formation_env/MultiAgent"
#: RLlib env name of the batched robot-slot vector env of any task
ROBOT_SLOTS_ENV = "formation_env/RobotSlots"


def _one_thread_per_runner() -> None:
    """One numba and one torch thread in the env runner that builds the env.

    Why: a runner's env step (a few swarms in one fused call) and its policy forward (a few
    hundred rows) are far below the sizes where threads pay, and on a shared machine idle
    OpenMP workers spinning beside the other processes made sampling several times slower.
    """
    import numba
    import torch

    numba.set_num_threads(1)
    torch.set_num_threads(1)


def _task_kwargs(env_config: dict[str, Any]) -> dict[str, Any]:
    """The env keyword arguments of an ``env_config`` (task, pool seed, overrides)."""
    from formation_env.training.ppo import task_env_kwargs

    cfg = dict(env_config)
    task = cfg.pop("task", "ellipse5")
    kwargs = task_env_kwargs(task, pool_seed=int(cfg.pop("pool_seed", 0)))
    kwargs.update(cfg)
    return kwargs


def make_robot_slots_env(env_config: dict[str, Any]) -> Any:
    """The :class:`~formation_env.training.robot_slots.RobotSlotVectorEnv` of a task.

    Args:
        env_config: ``num_envs`` (robot slots: a multiple of the task's N; RLlib sets it
            from ``num_envs_per_env_runner``) and the keys of :func:`make_multi_agent_env`.

    Raises:
        ValueError: an unknown task, or ``num_envs`` not a multiple of N.
    """
    from formation_env.config import TaskConfig
    from formation_env.training.robot_slots import RobotSlotVectorEnv, swarms_for_slots

    _one_thread_per_runner()
    cfg = dict(env_config)
    slots = cfg.pop("num_envs", None)
    kwargs = _task_kwargs(cfg)
    n = TaskConfig.from_kwargs(**kwargs).n_robots
    swarms = 1 if slots is None else swarms_for_slots(slots, n)
    return RobotSlotVectorEnv(num_swarms=swarms, **kwargs)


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
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import formation_env

    _one_thread_per_runner()
    return ParallelPettingZooEnv(formation_env.parallel_env(**_task_kwargs(env_config)))


def _gym_creator(env_id: str) -> Any:
    def create(env_config: dict[str, Any]) -> Any:
        import gymnasium

        import formation_env  # noqa: F401 - registers the ids in this process

        return gymnasium.make(env_id, **dict(env_config))

    create.__name__ = f"make[{env_id}]"
    return create


def register_rllib_envs() -> None:
    """Register every id, :data:`ROBOT_SLOTS_ENV` and :data:`MULTI_AGENT_ENV` with RLlib.

    (Through ``ray.tune.register_env``, whose registry the driver shares with its workers.)

    Call it in the driver before building an algorithm; it may be called any number of times.

    Raises:
        ImportError: Ray is not installed (one line naming the extra).
    """
    from formation_env.ray_backend import import_ray
    from formation_env.registration import GYM_IDS

    import_ray()
    from ray.tune.registry import register_env

    register_env(MULTI_AGENT_ENV, make_multi_agent_env)
    register_env(ROBOT_SLOTS_ENV, make_robot_slots_env)
    for env_id in GYM_IDS:
        register_env(env_id, _gym_creator(env_id))
