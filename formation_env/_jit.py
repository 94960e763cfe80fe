"""Numba compilation on first use, for modules that must stay light to import.

The task and shape modules are imported by ``import formation_env`` (the registry and the
config need them); importing numba there would cost ~40 MB and a second for every user
who only builds a config. :func:`lazy_njit` wraps a plain Python function so that numba
compiles it (``cache=True``) the first time it is called.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

__all__ = ["lazy_njit"]


def lazy_njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``fn`` compiled by ``numba.njit(cache=True)`` at its first call; ``.py_func`` is the
    plain Python function."""
    compiled: list[Any] = []

    def call(*args: Any) -> Any:
        if not compiled:
            import numba

            compiled.append(numba.njit(cache=True)(fn))
        return compiled[0](*args)

    call.__name__ = fn.__name__
    call.__doc__ = fn.__doc__
    call.py_func = fn  # type: ignore[attr-defined]
    return call
