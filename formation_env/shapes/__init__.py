"""Formation shapes: elliptic Fourier descriptors and exact implicit polynomials."""

from __future__ import annotations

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
