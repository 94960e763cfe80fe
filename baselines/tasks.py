"""Named evaluation tasks: a small registry of ``formation_env.parallel_env`` keyword arguments.

A task name is shorthand for the keyword arguments of the multi-agent env, so that every
policy is evaluated on exactly the same task. The unicycle tasks are the Gymnasium presets
of :mod:`formation_env.registration` (``single`` = ``SingleRobot-v0``, ``ellipse5`` =
``Ellipse5-v0``, ``star6`` = ``Star6-v0``); they are read from ``PRESETS`` rather than
copied, so the two registries cannot drift apart. The ``*_point`` tasks are the same
scenarios with the point-particle model of eq. (16) (the paper's section 5.1).

| task | shape | N | dynamics | start |
| --- | --- | --- | --- | --- |
| ``single`` | star (7 harmonics, IP degree 14) | 1 | unicycle | (2.5, −2) |
| ``ellipse5`` | ellipse (1 harmonic, IP degree 2) | 5 | unicycle | random in the spawn box |
| ``star6`` | star | 6 | unicycle | random in the spawn box |
| ``single_point``, ``ellipse5_point``, ``star6_point`` | as above | | point | |
| ``formation`` | the env's defaults (``Formation-v0``) | 6 | unicycle | random |
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from formation_env.registration import PRESETS

__all__ = ["Task", "TASKS", "get_task", "list_tasks", "resolve_task", "make_env"]


@dataclass(frozen=True)
class Task:
    """One named evaluation task.

    Attributes:
        name: the registry key (``--task`` on the command line).
        env_kwargs: keyword arguments of ``formation_env.parallel_env``.
        description: one line for tables and reports.
        gym_id: the Gymnasium id with the same task, if any.
    """

    name: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""
    gym_id: str | None = None


def _preset(gym_id: str, **changes: Any) -> dict[str, Any]:
    kwargs = dict(PRESETS[gym_id])
    kwargs.update(changes)
    return kwargs


_SINGLE = "formation_env/SingleRobot-v0"
_ELLIPSE = "formation_env/Ellipse5-v0"
_STAR = "formation_env/Star6-v0"
_DEFAULT = "formation_env/Formation-v0"

#: task name -> :class:`Task`
TASKS: dict[str, Task] = {
    "single": Task("single", _preset(_SINGLE), "1 unicycle from (2.5, -2) onto the star", _SINGLE),
    "ellipse5": Task("ellipse5", _preset(_ELLIPSE), "5 unicycles onto the ellipse", _ELLIPSE),
    "star6": Task("star6", _preset(_STAR), "6 unicycles onto the 7-harmonic star", _STAR),
    "single_point": Task(
        "single_point", _preset(_SINGLE, dynamics="point"), "1 point robot onto the star"
    ),
    "ellipse5_point": Task(
        "ellipse5_point", _preset(_ELLIPSE, dynamics="point"), "5 point robots onto the ellipse"
    ),
    "star6_point": Task(
        "star6_point", _preset(_STAR, dynamics="point"), "6 point robots onto the star"
    ),
    "formation": Task("formation", _preset(_DEFAULT), "the env's defaults", _DEFAULT),
}


def list_tasks() -> list[str]:
    """The registered task names."""
    return list(TASKS)


def get_task(name: str) -> Task:
    """The task called ``name``.

    Raises:
        ValueError: an unknown name; the message lists the known ones.
    """
    try:
        return TASKS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}") from None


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
