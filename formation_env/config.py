"""The task's configuration, under its import path of earlier releases.

:class:`TaskConfig` and its parts (limits, spawn region, reward weights) are defined in
:mod:`formation_env.task.task_config`, beside the rest of the task (spacing, success,
registry); this module re-exports them, so ``from formation_env.task.task_config import
TaskConfig`` keeps working.
"""

from __future__ import annotations

from formation_env.task.task_config import *  # noqa: F403 - the re-export is the point
from formation_env.task.task_config import __all__  # noqa: F401
