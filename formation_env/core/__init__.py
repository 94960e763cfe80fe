"""The batched simulator shared by every environment API (see :mod:`formation_env.core.sim`)."""

from __future__ import annotations

from formation_env.core.layout import OBS_DIM, OBS_FIELDS, OBS_INDEX, obs_bounds, obs_table_markdown
from formation_env.core.sim import FormationCore, StepResult, resolve_shape

__all__ = [
    "FormationCore",
    "StepResult",
    "resolve_shape",
    "OBS_DIM",
    "OBS_FIELDS",
    "OBS_INDEX",
    "obs_bounds",
    "obs_table_markdown",
]
