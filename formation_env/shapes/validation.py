"""Checks on user-supplied contours and coefficient arrays.

Bad input is rejected with a :class:`ValueError` that names the problem; nothing is
silently repaired. The one normalisation we do perform is dropping a closing point that
repeats the first one and consecutive repeated points, since both are common ways of
writing a closed polygon and carry no geometric information.
"""

from __future__ import annotations

import math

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


#: array kinds read as real numbers: signed and unsigned integers, floats, and objects
#: (a list mixing Python and numpy numbers); complex, bool and text are refused
_REAL_KINDS = frozenset("iufO")


def check_finite_array(name: str, value: object, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
    """Return ``value`` as a float64 array, raising ``ValueError`` on NaN, inf or bad shape.

    Complex, boolean and text arrays are refused rather than cast: numpy would drop the
    imaginary part (a complex contour would silently become its real projection), read
    booleans as 0/1 and parse numeric strings, each a quietly different curve.
    """
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if raw.dtype.kind not in _REAL_KINDS:
        raise ValueError(
            f"{name} must be a numeric array of real numbers, got dtype {raw.dtype} "
            f"(complex, boolean and text values are not cast)"
        )
    try:
        arr = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {type(value).__name__}") from exc
    if shape_tail and (arr.ndim < len(shape_tail) or arr.shape[-len(shape_tail) :] != shape_tail):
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


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        c[..., 0] - a[..., 0]
    )


def _candidate_pairs(p: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Edge pairs ``(i, j)``, ``i < j``, whose edges share a cell of a uniform grid.

    Each edge is entered in every cell its bounding box touches; only edges sharing a cell
    can cross. The cell is at least the median edge length and about ``extent/√M``, so a
    contour traced from an image (even spacing) puts O(1) edges in a cell: O(M log M) in
    all (the sort), against the O(M²) of testing every pair.
    """
    m = len(p)
    lo = np.minimum(p, q)
    hi = np.maximum(p, q)
    origin = lo.min(axis=0)
    extent = float(np.max(hi.max(axis=0) - origin))
    edge = np.linalg.norm(q - p, axis=1)
    h = max(extent / math.sqrt(m), float(np.median(edge)), 1e-300)
    c0 = np.floor((lo - origin) / h).astype(np.int64)  # (M, 2) first cell per axis
    c1 = np.floor((hi - origin) / h).astype(np.int64)
    nx = c1[:, 0] - c0[:, 0] + 1
    ny = c1[:, 1] - c0[:, 1] + 1
    counts = nx * ny
    owner = np.repeat(np.arange(m), counts)
    offset = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    cx = c0[owner, 0] + offset % nx[owner]
    cy = c0[owner, 1] + offset // nx[owner]
    cell = cx * (int(c1[:, 1].max()) + 1) + cy
    order = np.lexsort((owner, cell))
    cell, owner = cell[order], owner[order]
    # group boundaries; pair each entry with the later entries of its group
    starts = np.flatnonzero(np.r_[True, cell[1:] != cell[:-1]])
    ends = np.r_[starts[1:], len(cell)]
    group_end = np.repeat(ends, ends - starts)
    later = group_end - np.arange(len(cell)) - 1
    a = np.repeat(np.arange(len(cell)), later)
    b = a + 1 + (np.arange(len(a)) - np.repeat(np.cumsum(later) - later, later))
    return owner[a], owner[b]


def polygon_self_intersects(points: np.ndarray, chunk: int = 1 << 20) -> bool:
    """Whether two non-adjacent edges of the closed polygon ``points: (M, 2)`` cross.

    Only edges that share a cell of a uniform grid are tested (:func:`_candidate_pairs`):
    10⁵ points take about a second. Non-adjacent edges that touch (a vertex on another
    edge, as where a figure-eight's lobes meet) count as well: the curve is then not
    simple. Adjacent edges share their common vertex only.
    """
    p = np.asarray(points, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    m = len(p)
    if m < 4:
        return False
    ia, ib = _candidate_pairs(p, q)
    gap = np.abs(ia - ib)
    keep = (gap > 1) & (gap != m - 1)
    ia, ib = ia[keep], ib[keep]
    for start in range(0, len(ia), chunk):
        i, j = ia[start : start + chunk], ib[start : start + chunk]
        a, b, c, d = p[i], q[i], p[j], q[j]
        o1, o2 = _orient(a, b, c), _orient(a, b, d)
        o3, o4 = _orient(c, d, a), _orient(c, d, b)
        cross = (o1 * o2 < 0) & (o3 * o4 < 0)
        touch = (
            ((o1 == 0) & _on_box(a, b, c))
            | ((o2 == 0) & _on_box(a, b, d))
            | ((o3 == 0) & _on_box(c, d, a))
            | ((o4 == 0) & _on_box(c, d, b))
        )
        if np.any(cross | touch):
            return True
    return False


def _on_box(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Whether ``c`` (collinear with segment ab) lies on it: inside its bounding box."""
    return (
        (np.minimum(a[:, 0], b[:, 0]) <= c[:, 0])
        & (c[:, 0] <= np.maximum(a[:, 0], b[:, 0]))
        & (np.minimum(a[:, 1], b[:, 1]) <= c[:, 1])
        & (c[:, 1] <= np.maximum(a[:, 1], b[:, 1]))
    )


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
        raise ValueError(f"a contour needs at least {MIN_POINTS} distinct points, got {distinct}")
    extent = float(np.max(np.ptp(arr, axis=0)))
    area = polygon_signed_area(arr)
    crossing = "the contour intersects itself; a formation shape must be a simple curve"
    if extent == 0.0 or abs(area) <= 1e-9 * extent * extent:
        # a figure-eight's lobes cancel too: zero area, but it is two-dimensional
        centred = arr - arr.mean(axis=0)
        sv = np.linalg.svd(centred, compute_uv=False)
        if sv[1] > 1e-9 * sv[0] and polygon_self_intersects(arr):
            raise ValueError(crossing)
        raise ValueError("the contour has zero area (duplicate or collinear points)")
    if polygon_self_intersects(arr):
        raise ValueError(crossing)
    return arr
