"""Safety filters for any policy: a decentralised barrier certificate, compiled.

``safety_filter="barrier"`` (a task config keyword, so every environment API takes it)
passes every action through :func:`barrier_filter` before the dynamics; see
:mod:`formation_env.safety.barrier` for the formulation and its guarantee. The settings
live in :mod:`formation_env.safety.barrier_params`, which imports no compiled code.
"""

from __future__ import annotations

from typing import Any

from formation_env.safety.barrier_params import (
    DEFAULT_SAFETY_GAIN,
    SAFETY_FILTERS,
    BarrierParams,
    barrier_params,
    check_safety_settings,
    interaction_radius,
)

__all__ = [
    "DEFAULT_SAFETY_GAIN",
    "SAFETY_FILTERS",
    "BarrierParams",
    "FilterResult",
    "barrier_filter",
    "barrier_params",
    "check_safety_settings",
    "interaction_radius",
]


def __getattr__(name: str) -> Any:
    # the compiled filter loads numba: only when it is asked for
    if name in ("barrier_filter", "FilterResult"):
        from formation_env.safety import barrier

        return getattr(barrier, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
