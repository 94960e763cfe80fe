"""Named evaluation tasks: the task registry of :mod:`formation_env.task.registry`.

A task name is shorthand for the keyword arguments of the multi-agent env, so that every
policy is evaluated on exactly the same task. The names, the Gymnasium ids and the
training tasks all come from that one registry (tabulated there); here they are only
looked up. ``--task`` accepts an id (``Star6-v1``, the name every table and page uses), a
namespaced id (``formation_env/Star6-v1``) or a registry name (``star6_v1``, ``star6``).
Reports label a task by its id (:func:`task_label`), so that one task has one name
whichever spelling was typed.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from formation_env.task.registry import TASKS, TaskSpec, list_tasks
from formation_env.task.registry import get_task as _get_task

__all__ = [
    "Task",
    "TASKS",
    "get_task",
    "list_tasks",
    "resolve_task",
    "make_env",
    "task_label",
    "task_stem",
]

#: one named task (:class:`formation_env.task.registry.TaskSpec`)
Task = TaskSpec


def get_task(name: str) -> Task:
    """The task called ``name`` (a name or an id, see the module docstring).

    Raises:
        ValueError: an unknown name; the message lists the known ones.
    """
    return _get_task(name)


def task_label(task: Task) -> str:
    """The name of a task in reports: its Gymnasium id (``Star6-v1``), else its name."""
    return task.gym_id or task.name


def task_stem(label: str) -> str:
    """A file-name stem for a task label: ``Star6-v1`` -> ``star6_v1`` (the registry's name).

    Why: figure names stay lower-case and the same as before the labels became ids.
    """
    import re

    return re.sub(r"[^a-z0-9_.]+", "_", label.lower()).strip("_") or "task"


def resolve_task(
    task_or_env_kwargs: str | Task | Mapping[str, Any], **overrides: Any
) -> tuple[str, dict[str, Any]]:
    """Turn a task name, a :class:`Task` or a dict of env kwargs into ``(label, kwargs)``.

    Args:
        task_or_env_kwargs: a registered name, a Task, or keyword arguments of
            ``formation_env.parallel_env``.
        **overrides: env keyword arguments applied on top (``None`` values are ignored,
            so command-line options that were not given change nothing).

    Returns:
        A label for reports (the task's id, with the overrides spelled out) and a fresh
        dict of env keyword arguments.

    Raises:
        ValueError: an unknown task name, or a value that is neither name nor mapping.
    """
    if isinstance(task_or_env_kwargs, Task):
        label, kwargs = task_label(task_or_env_kwargs), dict(task_or_env_kwargs.env_kwargs)
    elif isinstance(task_or_env_kwargs, str):
        task = get_task(task_or_env_kwargs)
        label, kwargs = task_label(task), dict(task.env_kwargs)
    elif isinstance(task_or_env_kwargs, Mapping):
        label, kwargs = "custom", dict(task_or_env_kwargs)
    else:
        raise ValueError(
            "task must be a task name, a Task or a dict of env keyword arguments, "
            f"got {type(task_or_env_kwargs).__name__}"
        )
    changes = {k: v for k, v in overrides.items() if v is not None}
    if "n_robots" in changes and "spawn_positions" in kwargs:
        # fixed starts are given per robot; another swarm size starts at random instead
        if len(kwargs["spawn_positions"]) != changes["n_robots"]:
            kwargs.pop("spawn_positions")
    kwargs.update(changes)
    if changes:
        label += "[" + ",".join(f"{k}={_short(v)}" for k, v in sorted(changes.items())) + "]"
    return label, kwargs


def _short(value: Any) -> str:
    text = str(value)
    return text if len(text) <= 24 else "…" + text[-23:]


def make_env(env_kwargs: Mapping[str, Any], render_mode: str | None = None) -> Any:
    """Build the multi-agent env, ``formation_env.parallel_env(**env_kwargs)``."""
    import formation_env

    return formation_env.parallel_env(render_mode=render_mode, **dict(env_kwargs))
