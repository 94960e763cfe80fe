"""Numba compilation on first use, for modules that must stay light to import.

The task and shape modules are imported by ``import formation_env`` (the registry and the
config need them); importing numba there would cost ~40 MB and a second for every user
who only builds a config. :func:`lazy_njit` wraps a plain Python function so that numba
compiles it (``cache=True``) the first time it is called.

:func:`njit_variant` compiles one Python body into several kernels (a serial and a
threaded one), each with its own numba cache entry.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["kernel_array", "lazy_njit", "njit_variant"]


def kernel_array(a: Any, dtype: Any = np.float64) -> np.ndarray:
    """``a`` as a writeable C-contiguous array of ``dtype``, copied only where it is not one.

    Why: numba compiles one specialisation per array type, and a read-only array (a
    Shape's coefficients, a cached table) is a different type from a writeable one;
    passing the kernels writeable arrays only keeps one specialisation (one compilation,
    one cache entry), and a typed list of shape tables one item type.
    """
    return np.require(a, dtype=dtype, requirements=["C", "W"])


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


def njit_variant(fn: Callable[..., Any], *, parallel: bool, **options: Any) -> Any:
    """``fn`` compiled by ``numba.njit(cache=True, parallel=parallel, **options)`` under a
    name of its own, ``<fn>_parallel`` or ``<fn>_serial``.

    Why: one body written once serves both the serial and the threaded kernel (``prange``
    is ``range`` without ``parallel``). But numba names a cache entry after the function's
    qualified name and first line, and its index key does not hold the compile options,
    so two dispatchers of the *same* function would overwrite, and then load, each other's
    machine code. A copy of the function under another name keeps their entries apart.
    """
    import numba

    suffix = "_parallel" if parallel else "_serial"
    copy = types.FunctionType(
        fn.__code__, fn.__globals__, fn.__name__ + suffix, fn.__defaults__, fn.__closure__
    )
    copy.__qualname__ = fn.__qualname__ + suffix
    copy.__doc__ = fn.__doc__
    copy.__module__ = fn.__module__
    return numba.njit(cache=True, parallel=parallel, **options)(copy)
