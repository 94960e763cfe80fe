"""The formation task in one place: spacing, success criterion and the registry of tasks.

* :mod:`formation_env.task.spacing` — the ring of robots along the curve and its gaps;
* :mod:`formation_env.task.success` — the success criterion, defined once;
* :mod:`formation_env.task.registry` — every named task (Gymnasium ids, evaluation and
  training names are derived from it);
* :mod:`formation_env.task.schedule` — dynamic targets: switching shapes and a moving,
  turning, scaling frame;
* :mod:`formation_env.task.episode_length` — a model of the reference policy's time to
  formation, and the episode length it gives a task.

The task's configuration is :class:`formation_env.config.TaskConfig` and its observation
layout :mod:`formation_env.core.layout`; both are re-exported here.
"""

from __future__ import annotations

from typing import Any

from formation_env.task.schedule import FormationSchedule, FramedShape, FrameMotion
from formation_env.task.spacing import SPACINGS, Ring, desired_gap, gap_error, ring
from formation_env.task.success import (
    MIN_PAIR_DISTANCE,
    SuccessCriterion,
    episode_success,
    formed,
    success_criterion,
    trailing_run,
)

__all__ = [
    "FormationSchedule",
    "FrameMotion",
    "FramedShape",
    "MIN_PAIR_DISTANCE",
    "SPACINGS",
    "Ring",
    "SuccessCriterion",
    "TaskConfig",
    "TaskSpec",
    "TASKS",
    "desired_gap",
    "episode_success",
    "formed",
    "gap_error",
    "get_task",
    "obs_fields",
    "ring",
    "success_criterion",
    "tasks_with",
    "trailing_run",
]

_LAZY = {
    "TaskConfig": ("formation_env.config", "TaskConfig"),
    "obs_fields": ("formation_env.core.layout", "obs_fields"),
    "TaskSpec": ("formation_env.task.registry", "TaskSpec"),
    "TASKS": ("formation_env.task.registry", "TASKS"),
    "get_task": ("formation_env.task.registry", "get_task"),
    "tasks_with": ("formation_env.task.registry", "tasks_with"),
}


def __getattr__(name: str) -> Any:
    # lazy: the config imports this package's spacing module, so importing the config
    # here eagerly would be circular
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'formation_env.task' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
