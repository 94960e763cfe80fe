"""Formation shapes: elliptic Fourier descriptors and exact implicit polynomials."""

from __future__ import annotations

# first: every numba kernel of the package lives in core/ or shapes/, and the cache
# locator must be installed before the first one is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401
from formation_env.shapes.library import (
    get_shape,
    list_shapes,
    load_shape,
    random_shape,
    shape_builders,
)
from formation_env.shapes.pool import ShapePool
from formation_env.shapes.shape import MAX_HARMONICS, Shape

__all__ = [
    "MAX_HARMONICS",
    "Shape",
    "ShapePool",
    "get_shape",
    "list_shapes",
    "load_shape",
    "random_shape",
    "shape_builders",
]
