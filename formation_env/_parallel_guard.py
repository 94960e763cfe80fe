"""Serialise numba's parallel kernels where the threading layer is not thread-safe.

Why: numba's ``workqueue`` layer (what it picks when neither OpenMP nor TBB is
installed, or with ``NUMBA_THREADING_LAYER=workqueue``) aborts the whole process
(SIGABRT, "Concurrent access has been detected") when two Python threads launch parallel
kernels at once, e.g. two vector envs stepped from two threads. Every parallel launch of
the package goes through :func:`parallel_section`, which holds one process-wide lock
while the layer is ``workqueue`` or not yet known (before the first launch), and costs
nothing once a thread-safe layer (OpenMP, TBB) is active.
"""

from __future__ import annotations

import contextlib
import threading
from typing import Any

import numba

__all__ = ["parallel_section"]

_LOCK = threading.RLock()
_NO_LOCK = contextlib.nullcontext()
_SAFE_LAYERS = frozenset({"omp", "tbb"})
_safe: bool = False


def parallel_section() -> Any:
    """A context manager to wrap one parallel kernel launch in."""
    global _safe
    if _safe:
        return _NO_LOCK
    try:
        layer = numba.threading_layer()  # ValueError before the first parallel launch
    except ValueError:
        return _LOCK
    if layer in _SAFE_LAYERS:
        _safe = True
        return _NO_LOCK
    return _LOCK
