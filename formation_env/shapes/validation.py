"""Checks on user-supplied contours and coefficient arrays.

Bad input is rejected with a :class:`ValueError` that names the problem; nothing is
silently repaired. The one normalisation we do perform is dropping a closing point that
repeats the first one and consecutive repeated points, since both are common ways of
writing a closed polygon and carry no geometric information.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MIN_POINTS",
    "as_contour",
    "check_finite_array",
    "polygon_signed_area",
    "polygon_self_intersects",
]

#: fewest distinct points accepted for a contour
MIN_POINTS = 8


def check_finite_array(name: str, value: object, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    """Return ``value`` as a float64 array, raising ``ValueError`` on NaN, inf or bad shape."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if shape_tail and (arr.ndim < len(shape_tail) or arr.shape[-len(shape_tail):] != shape_tail):
        raise ValueError(
            f"{name} must have shape (..., {', '.join(map(str, shape_tail))}), got {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def polygon_signed_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon ``points: (M, 2)``; positive when counter-clockwise."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def polygon_self_intersects(points: np.ndarray, chunk: int = 512) -> bool:
    """Whether two non-adjacent edges of the closed polygon ``points: (M, 2)`` cross.

    Vectorised O(M²) segment test in chunks; contours of a few thousand points take
    milliseconds. Touching at a shared vertex of adjacent edges is not a crossing.
    """
    p = points
    q = np.roll(points, -1, axis=0)
    m = len(p)
    idx = np.arange(m)

    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
            c[..., 0] - a[..., 0]
        )

    for start in range(0, m, chunk):
        i = idx[start : start + chunk]
        a, b = p[i][:, None, :], q[i][:, None, :]  # (c, 1, 2)
        c, d = p[None, :, :], q[None, :, :]  # (1, M, 2)
        o1, o2 = orient(a, b, c), orient(a, b, d)
        o3, o4 = orient(c, d, a), orient(c, d, b)
        cross = (o1 * o2 < 0) & (o3 * o4 < 0)
        gap = np.abs(i[:, None] - idx[None, :])
        adjacent = (gap <= 1) | (gap == m - 1)
        if np.any(cross & ~adjacent):
            return True
    return False


def as_contour(points: object) -> np.ndarray:
    """Validate a closed contour and return it as a float64 ``(M, 2)`` array.

    Raises:
        ValueError: wrong shape, NaN/inf, fewer than :data:`MIN_POINTS` distinct points,
            zero area (duplicate-only or collinear points), or a self-intersecting contour.
    """
    arr = check_finite_array("points", points)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"points must be an (M, 2) array of x, y rows, got shape {arr.shape}")
    if len(arr) >= 2 and np.array_equal(arr[0], arr[-1]):
        arr = arr[:-1]  # an explicitly closed polygon
    if len(arr) > 1:
        keep = np.ones(len(arr), dtype=bool)
        keep[1:] = np.any(np.diff(arr, axis=0) != 0.0, axis=1)
        arr = arr[keep]
    distinct = len(np.unique(arr, axis=0)) if len(arr) else 0
    if distinct < MIN_POINTS:
        raise ValueError(
            f"a contour needs at least {MIN_POINTS} distinct points, got {distinct}"
        )
    extent = float(np.max(np.ptp(arr, axis=0)))
    area = polygon_signed_area(arr)
    if extent == 0.0 or abs(area) <= 1e-9 * extent * extent:
        raise ValueError("the contour has zero area (duplicate or collinear points)")
    if polygon_self_intersects(arr):
        raise ValueError("the contour intersects itself; a formation shape must be a simple curve")
    return arr
