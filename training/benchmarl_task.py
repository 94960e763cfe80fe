"""The formation tasks as BenchMARL tasks (extra ``[benchmarl]``; ``examples/benchmarl_mappo.py``).

BenchMARL builds its environments from :class:`~benchmarl.environments.common.TaskClass`
objects. Its own ``PettingZooClass`` already derives every spec (observation, info, state,
action, groups) from a TorchRL ``PettingZooWrapper``, so :class:`FormationTask` only says
how to make the package's PettingZoo ParallelEnv for a task of the registry
(:mod:`formation_env.task.registry`): ``FormationTask("Star6-v2", {"max_cycles": 200})`` is
the PettingZoo env of ``formation_env/Star6-v2`` with 200-step episodes, wrapped by TorchRL
with the env's global ``state()`` for MAPPO's centralised critic. The formation env's infos are
flat numbers, which is what lets TorchRL turn them into tensors (BenchMARL logs them).

The default task, :data:`DEFAULT_TASK`, is ``Star6-v2``: the v1 formation with the reward
that learns (geometric distance, precision bonuses, spacing, contacts and proximity, all
computed by the env), the one registered for training; any other id stays choosable.

Why a module of the package and not a class in the example script: BenchMARL pickles the
task into every run folder (``config.pkl``) and its checkpoints restore from it, so the
class must be importable by a stable name, which ``__main__`` is not.

BenchMARL, TorchRL and torch are imported here only; the environment library never imports
this module.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from benchmarl.environments.pettingzoo.common import PettingZooClass
from torchrl.envs import EnvBase, PettingZooWrapper

from formation_env.task.registry import get_task

__all__ = ["DEFAULT_TASK", "ENV_NAME", "FormationTask", "env_kwargs", "make_parallel_env"]

#: BenchMARL's environment name of these tasks (the run names read ALGO_TASK_MODEL)
ENV_NAME = "formation_env"
#: the task trained when none is named: its registered reward is the one PPO learns from
DEFAULT_TASK = "Star6-v2"


def env_kwargs(task: str, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The PettingZoo env's keyword arguments for ``task`` with ``overrides`` on top.

    Args:
        task: a task id (``"Star6-v2"``), its name (``"star6_v2"``) or a namespaced id.
        overrides: env keyword arguments that replace the task's (``max_cycles``, ...).

    Returns:
        A fresh dict, the same arguments ``pettingzoo.make`` passes for the task's id.
    """
    out = dict(get_task(task).env_kwargs)
    out.update(overrides or {})
    return out


def make_parallel_env(task: str, overrides: Mapping[str, Any] | None = None) -> Any:
    """The package's PettingZoo ParallelEnv for ``task`` (see :func:`env_kwargs`)."""
    from formation_env.formation_v0 import parallel_env  # the registry's entry point

    return parallel_env(**env_kwargs(task, overrides))


class FormationTask(PettingZooClass):
    """A formation task of the registry as a BenchMARL task.

    ``name`` is the task id (default :data:`DEFAULT_TASK`; ``"Ellipse5-v2"``, a v1 id, any
    name :func:`~formation_env.task.registry.get_task` reads) and ``config`` holds env keyword
    arguments that replace the task's; both are what BenchMARL pickles, so a run folder
    restores the same task.
    Actions are continuous (the robots' wheel or velocity commands); there is no action mask.
    """

    def __init__(self, name: str = DEFAULT_TASK, config: Mapping[str, Any] | None = None) -> None:
        get_task(name)  # fail here, with the registry's message, rather than in a worker
        super().__init__(name=name, config=dict(config or {}))

    def env_kwargs(self) -> dict[str, Any]:
        """The env keyword arguments of this task (the task's, then ``config``)."""
        return env_kwargs(self.name, self.config)

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Callable[[], EnvBase]:
        """A factory of one TorchRL env; BenchMARL batches ``num_envs`` of them itself."""
        name, config = self.name, dict(self.config)
        return lambda: PettingZooWrapper(
            env=make_parallel_env(name, config),
            return_state=True,  # the env's global state() for MAPPO's centralised critic
            use_mask=False,  # every robot acts at every step until the episode ends
            categorical_actions=False,
            seed=seed,
            device=device,
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False  # rendering would pull pygame and video writers into the run

    def max_steps(self, env: EnvBase) -> int:
        """The episode length the env itself runs: the task's ``max_cycles`` or, for a task
        that gives none (the v2 ids), the length the env derives from its curve and swarm."""
        max_cycles = self.env_kwargs().get("max_cycles")
        if max_cycles is None:  # the env's own default: build it once and read it
            max_cycles = make_parallel_env(self.name, self.config).config.max_cycles
        return int(max_cycles)

    @staticmethod
    def env_name() -> str:
        return ENV_NAME
