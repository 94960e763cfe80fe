"""Named evaluation tasks: the task registry of :mod:`formation_env.task.registry`.

A task name is shorthand for the keyword arguments of the multi-agent env, so that every
policy is evaluated on exactly the same task. The names, the Gymnasium ids and the
training tasks all come from that one registry (tabulated there); here they are only
looked up. ``--task`` accepts a name (``star6``, ``star6_v1``), an id (``Star6-v1``) or a
namespaced id (``formation_env/Star6-v1``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from formation_env.task.registry import TASKS, TaskSpec, list_tasks
from formation_env.task.registry import get_task as _get_task

__all__ = ["Task", "TASKS", "get_task", "list_tasks", "resolve_task", "make_env"]

#: one named task (:class:`formation_env.task.registry.TaskSpec`)
Task = TaskSpec


def get_task(name: str) -> Task:
    """The task called ``name`` (a name or an id, see the module docstring).

    Raises:
        ValueError: an unknown name; the message lists the known ones.
    """
    return _get_task(name)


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
        A label for reports (the task name, with the overrides spelled out) and a fresh
        dict of env keyword arguments.

    Raises:
        ValueError: an unknown task name, or a value that is neither name nor mapping.
    """
    if isinstance(task_or_env_kwargs, Task):
        label, kwargs = task_or_env_kwargs.name, dict(task_or_env_kwargs.env_kwargs)
    elif isinstance(task_or_env_kwargs, str):
        task = get_task(task_or_env_kwargs)
        label, kwargs = task.name, dict(task.env_kwargs)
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
