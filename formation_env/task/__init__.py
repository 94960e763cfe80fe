"""The formation task in one place: spacing, success criterion and the registry of tasks.

* :mod:`formation_env.task.spacing` — the ring of robots along the curve and its gaps;
* :mod:`formation_env.task.success` — the success criterion, defined once;
* :mod:`formation_env.task.registry` — every named task (Gymnasium ids, evaluation and
  training names are derived from it);
* :mod:`formation_env.task.schedule` — dynamic targets: switching shapes and a moving,
  turning, scaling frame;
* :mod:`formation_env.task.episode_length` — a model of the reference policy's time to
  formation, and the episode length it gives a task.

* :mod:`formation_env.task.task` — :class:`Task`, a task as one value (its config, and
  the observation layout, reward specification, success criterion, episode length and
  tags derived from it), and :func:`make_task`;
* :mod:`formation_env.task.task_config` — :class:`TaskConfig`, the task's configuration
  (also importable as ``formation_env.config``);
* :mod:`formation_env.task.episode_length` — the default episode length, a model of the
  reference policy's time to formation.

The observation layout is :mod:`formation_env.core.layout`; it and the registry are
re-exported here, loaded on first use (the layout pulls in the compiled core).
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
from formation_env.task.task import Task, make_task
from formation_env.task.task_config import TaskConfig

__all__ = [
    "FormationSchedule",
    "FrameMotion",
    "FramedShape",
    "MIN_PAIR_DISTANCE",
    "SPACINGS",
    "Ring",
    "SuccessCriterion",
    "Task",
    "TaskConfig",
    "TaskSpec",
    "TASKS",
    "desired_gap",
    "episode_success",
    "formed",
    "gap_error",
    "get_task",
    "make_task",
    "obs_fields",
    "ring",
    "success_criterion",
    "tasks_with",
    "trailing_run",
]

_LAZY = {
    "obs_fields": ("formation_env.core.layout", "obs_fields"),
    "TaskSpec": ("formation_env.task.registry", "TaskSpec"),
    "TASKS": ("formation_env.task.registry", "TASKS"),
    "get_task": ("formation_env.task.registry", "get_task"),
    "tasks_with": ("formation_env.task.registry", "tasks_with"),
}


def __getattr__(name: str) -> Any:
    # lazy: the layout loads the compiled core, and the registry builds every task
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        return getattr(importlib.import_module(module), attr)
    raise AttributeError(f"module 'formation_env.task' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
