"""The batched simulator shared by every environment API (see :mod:`formation_env.core.sim`)."""

from __future__ import annotations

# first: every numba kernel of the package lives in core/ or shapes/, and the cache
# locator must be installed before the first one is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401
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
