"""The Robotarium (Georgia Tech) as a deployment target: a task profile and a portable law.

:mod:`~formation_env.robotarium.profile` turns a registered task into a
:class:`~formation_env.config.TaskConfig` with the Robotarium's arena, robots and clock;
:mod:`~formation_env.robotarium.portable` is the reference controller in plain numpy, the
file that ``formation-env robotarium`` ships next to an experiment's ``main.py``.
"""

from __future__ import annotations

from formation_env.robotarium.profile import (
    ROBOTARIUM,
    RobotariumProfile,
    initial_poses,
    robotarium_shape,
    robotarium_task_config,
)

__all__ = [
    "ROBOTARIUM",
    "RobotariumProfile",
    "initial_poses",
    "robotarium_shape",
    "robotarium_task_config",
]
