"""A task as one value: its config and everything derived from it, read in one place.

Why: the environments, the evaluation harness and the training recipes each need the
same facts about a task (its observation layout, its reward terms and weights, its
success criterion, its episode length, its tags). :class:`Task` holds the frozen
:class:`~formation_env.task.task_config.TaskConfig` and derives the rest from it with
the functions the envs run, so a fact cannot be stated twice; :func:`make_task` builds it
from a registered id or name, from keywords, or both, exactly as every env does
(``TaskConfig.from_kwargs``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from formation_env.task.success import SuccessCriterion, success_criterion
from formation_env.task.task_config import TaskConfig

__all__ = ["Task", "make_task"]


@dataclass(frozen=True)
class Task:
    """One task.

    Attributes:
        config: the task's frozen configuration.
        name: the registry's name of the task it was built from (``"star6_v2"``), or
            ``None`` for a task built from keywords alone.
        tags: the registry's tags of that task (empty without a name).
    """

    config: TaskConfig
    name: str | None = None
    tags: frozenset[str] = frozenset()

    @property
    def observation_fields(self) -> tuple[str, ...]:
        """The names of the per-robot observation's fields, in order
        (:func:`formation_env.core.layout.obs_fields`)."""
        from formation_env.core.layout import obs_fields

        return tuple(f.name for f in obs_fields(self.config))

    @property
    def reward(self) -> Mapping[str, float]:
        """The reward specification: every term of the task and its weight, in reporting
        order (:func:`formation_env.rewards.term_names`); ``reward = Σ weight · term``."""
        from formation_env.rewards import term_names

        weights = self.config.rewards.as_dict()
        return MappingProxyType({k: weights[k] for k in term_names(self.config)})

    @property
    def criterion(self) -> SuccessCriterion:
        """The success criterion (:func:`formation_env.task.success.success_criterion`)."""
        return success_criterion(self.config)

    @property
    def max_cycles(self) -> int:
        """The episode length in steps."""
        return int(self.config.max_cycles)


def make_task(task: str | None = None, **kwargs: Any) -> Task:
    """The task of a registered id or name (``"Star6-v2"``), with ``kwargs`` changing its
    fields, or of ``kwargs`` alone: the task every env builds from the same arguments.

    Raises:
        ValueError: an unknown task (the message lists them) or an invalid argument.
    """
    if task is None:
        return Task(TaskConfig.from_kwargs(**kwargs))
    from formation_env.task.registry import get_task

    spec = get_task(task)
    return Task(TaskConfig.from_kwargs(task=spec.name, **kwargs), spec.name, spec.tags)
