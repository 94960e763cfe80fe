"""The fused step's closest point on the curve: a Taylor table of the EFD curve and a grid
of candidate sample runs.

Why: the reference search (:func:`formation_env.shapes.kernels.closest_on_curve`) costs
~300 ns per robot, two thirds of it in safeguarded Newton, whose iterations depend on each
other, so it runs at the *latency* of one curve evaluation (a sincos plus the harmonic
recurrence, ~70 ns) rather than at its throughput. Two exact-to-round-off replacements:

* :class:`CurveTable`: the curve as K Taylor polynomials of degree :data:`TAYLOR_DEGREE`
  in θ, one per segment of width 2π/K, expanded about the segment centre. One evaluation
  of x, x', x'' is a Horner pass (~10 ns latency). K is the smallest power of two for
  which the Lagrange remainder bound of x and x' (from ``Σ_k k^(D+1)·|harmonic k|``) is at
  most :data:`TABLE_TOLERANCE` times the shape's size: the table *is* the curve to that
  certified bound, and the refined θ is the reference's to about the same.
* :class:`RunGrid`: per cell of a grid over the arena, the coarse samples that can be the
  best sample or a refined local minimum for any point of the cell (a superset, by the
  triangle inequality), stored as runs of consecutive sample indices. The query scans each
  run with a sliding window of three squared distances and applies the reference's tests
  to the same candidates, in the same arithmetic, so it refines the same local minima from
  the same start. Points outside the grid scan all samples as one run.
"""

from __future__ import annotations

import math
import weakref
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from formation_env._numba_cache import drop_stale_cache
from formation_env.shapes.efd import efd_evaluate
from formation_env.shapes.kernels import _newton_update, _parabola_start

__all__ = [
    "CurveTable",
    "RunGrid",
    "TABLE_TOLERANCE",
    "TAYLOR_DEGREE",
    "curve_table",
    "run_grid",
    "table_point",
    "closest_table",
]

#: degree of each segment's Taylor polynomial
TAYLOR_DEGREE: int = 9
#: certified bound on |x − table| and |x' − table'|, relative to the shape's size
TABLE_TOLERANCE: float = 1e-13
#: cells per side of the closest-point grid over the arena
GRID_CELLS: int = 256
_MIN_SEGMENTS = 64
_MAX_SEGMENTS = 1 << 16

drop_stale_cache(__file__, "shapes/kernels.py")


class CurveTable(NamedTuple):
    """The EFD curve as per-segment Taylor polynomials (see module doc)."""

    coef: NDArray[np.float64]  # (K, 2, D+1): x^(n)/n! and y^(n)/n! at the segment centres
    h: float  # segment width 2π/K
    bound: float  # certified max |error| of x, y, x', y' (absolute)


class RunGrid(NamedTuple):
    """Per-cell candidate coarse samples as runs of consecutive indices (see module doc)."""

    origin: float  # the grid covers [origin, origin + n·cell]² (both axes)
    cell: float
    n: int
    start: NDArray[np.int32]  # (n·n + 1,) CSR offsets into runs
    runs: NDArray[np.int32]  # (R, 2): first and last sample index of each run
    padded: NDArray[np.float64]  # (m + 2, 2): coarse samples with one wrapped on each side
    spacing: float  # the reference's largest coarse-sample spacing


def _remainder_bound(coeffs: NDArray[np.float64], h: float, order: int, degree: int) -> float:
    """Lagrange bound of the degree-``degree`` Taylor remainder of the ``order``-th
    derivative over |s| ≤ h/2, for x and y: (h/2)^(D+1−o)/(D+1−o)!·max|x^(D+1)|."""
    k = np.arange(1, coeffs.shape[0] + 1, dtype=np.float64)
    p = degree + 1
    amp_x = np.hypot(coeffs[:, 0], coeffs[:, 1])
    amp_y = np.hypot(coeffs[:, 2], coeffs[:, 3])
    top = max(float(np.sum(k**p * amp_x)), float(np.sum(k**p * amp_y)))
    e = p - order
    return (0.5 * h) ** e / math.factorial(e) * top


_TABLES: weakref.WeakKeyDictionary[Any, CurveTable] = weakref.WeakKeyDictionary()


def curve_table(shape: Any) -> CurveTable:
    """The Taylor table of ``shape`` (cached per shape object; a few ms to build)."""
    if shape in _TABLES:
        return _TABLES[shape]
    coeffs = np.asarray(shape.coeffs, dtype=np.float64)
    deg = TAYLOR_DEGREE
    tol = TABLE_TOLERANCE * float(shape.size)
    k = _MIN_SEGMENTS
    while True:
        h = 2.0 * math.pi / k
        bound = max(_remainder_bound(coeffs, h, o, deg) for o in (0, 1))
        if bound <= tol:
            break
        if k >= _MAX_SEGMENTS:
            raise ValueError(
                f"the curve has too much high-harmonic content for a {deg}-degree table "
                f"of {k} segments (remainder bound {bound:.3g} > {tol:.3g})"
            )
        k *= 2
    centres = (np.arange(k) + 0.5) * h
    coef = np.empty((k, 2, deg + 1))
    for n in range(deg + 1):
        coef[:, :, n] = efd_evaluate(shape.a0, shape.c0, coeffs, centres, n) / math.factorial(n)
    table = CurveTable(coef, h, bound)
    _TABLES[shape] = table
    return table


@numba.njit(cache=True, inline="always")
def table_point(coef, h, th):  # pragma: no cover - numba
    """x(θ), x'(θ), x''(θ) from the table: one Horner pass per coordinate."""
    kk = math.floor(th / h)
    s = th - (kk + 0.5) * h
    k = int(kk) & (coef.shape[0] - 1)  # K is a power of two; wraps negative k too
    deg = coef.shape[2] - 1
    x = coef[k, 0, deg]
    y = coef[k, 1, deg]
    dx = 0.0
    dy = 0.0
    ddx = 0.0
    ddy = 0.0
    for n in range(deg - 1, -1, -1):
        ddx = ddx * s + 2.0 * dx
        ddy = ddy * s + 2.0 * dy
        dx = dx * s + x
        dy = dy * s + y
        x = x * s + coef[k, 0, n]
        y = y * s + coef[k, 1, n]
    return x, y, dx, dy, ddx, ddy


@numba.njit(cache=True)
def _refine_table(coef, h, px, py, lo, hi, th, max_iter):  # pragma: no cover - numba
    """``shapes.kernels._refine`` (the same safeguarded Newton and stopping rules, through
    :func:`~formation_env.shapes.kernels._newton_update`) on the table's curve."""
    for _ in range(max_iter):
        x, y, dx, dy, ddx, ddy = table_point(coef, h, th)
        done, new, lo, hi, r2 = _newton_update(x, y, dx, dy, ddx, ddy, px, py, th, lo, hi)
        if done:
            return th, math.sqrt(r2), x, y, dx, dy
        th = new
    x, y, dx, dy, _, _ = table_point(coef, h, th)
    return th, math.sqrt((x - px) ** 2 + (y - py) ** 2), x, y, dx, dy


@numba.njit(cache=True, inline="always")
def _sq(padded, i, px, py):  # pragma: no cover - numba
    dx = padded[i, 0] - px
    dy = padded[i, 1] - py
    return dx * dx + dy * dy


@numba.njit(cache=True, inline="always")
def closest_table(coef, h, padded, spacing, g_origin, g_cell, g_n, g_start, g_runs, px, py):
    """``(θ mod 2π, distance, x, y, x', y')`` of the closest curve point to (px, py).

    The candidates and the tests are those of ``shapes.kernels._closest_range``: the best
    coarse sample, then every coarse local minimum within ``√best + spacing`` refined from
    the vertex of its parabola in the bracket ``θ_j ± h``. Sample j is ``padded[j + 1]``.
    """  # pragma: no cover - numba
    m = padded.shape[0] - 2
    hc = 2.0 * math.pi / m
    fx = (px - g_origin) / g_cell
    fy = (py - g_origin) / g_cell
    inside = 0.0 <= fx < g_n and 0.0 <= fy < g_n
    if inside:
        c = int(fy) * g_n + int(fx)
        r0 = g_start[c]
        r1 = g_start[c + 1]
    else:  # outside the grid: every sample, as one run
        r0 = 0
        r1 = 1
    best = 1e300
    for r in range(r0, r1):
        lo = g_runs[r, 0] if inside else 0
        hi = g_runs[r, 1] if inside else m - 1
        for j in range(lo + 1, hi + 2):
            best = min(best, _sq(padded, j, px, py))
    margin = math.sqrt(best) + spacing
    margin2 = margin * margin
    bt = 0.0
    bd = 1e300
    bx = 0.0
    by = 0.0
    btx = 0.0
    bty = 0.0
    for r in range(r0, r1):
        lo = g_runs[r, 0] if inside else 0
        hi = g_runs[r, 1] if inside else m - 1
        dm = _sq(padded, lo, px, py)
        dj = _sq(padded, lo + 1, px, py)
        for j in range(lo, hi + 1):
            dp = _sq(padded, j + 2, px, py)
            if dj <= margin2 and dj <= dm and dj <= dp:
                th0 = j * hc
                t0 = _parabola_start(th0, hc, dm, dj, dp)
                th, dist, x, y, tx, ty = _refine_table(coef, h, px, py, th0 - hc, th0 + hc,
                                                       t0, 30)
                if dist < bd:
                    bd = dist
                    bt = th
                    bx = x
                    by = y
                    btx = tx
                    bty = ty
            dm = dj
            dj = dp
    if bd == 1e300:  # pragma: no cover - the best sample always qualifies
        bx, by, btx, bty, _, _ = table_point(coef, h, 0.0)
    return bt % (2.0 * math.pi), bd, bx, by, btx, bty


@numba.njit(cache=True)
def _spacing(coarse):  # pragma: no cover - numba
    m = coarse.shape[0]
    spacing = 0.0
    for j in range(m):
        jn = (j + 1) % m
        spacing = max(spacing, (coarse[jn, 0] - coarse[j, 0]) ** 2
                      + (coarse[jn, 1] - coarse[j, 1]) ** 2)
    return math.sqrt(spacing)


@numba.njit(cache=True)
def _build_runs(coarse, origin, cell, n, spacing):  # pragma: no cover - numba
    """Per cell: the samples within ``best + 2·half-diagonal + spacing`` of its centre, as
    runs of consecutive indices (two passes: count, then fill)."""
    m = coarse.shape[0]
    half_diag = 0.5 * cell * math.sqrt(2.0)
    counts = np.zeros(n * n + 1, dtype=np.int32)
    runs = np.empty((0, 2), dtype=np.int32)
    fill = np.empty(0, dtype=np.int32)
    dc = np.empty(m)
    for rep in range(2):
        if rep == 1:
            for c in range(n * n):
                counts[c + 1] += counts[c]
            runs = np.empty((counts[n * n], 2), dtype=np.int32)
            fill = counts[:-1].copy()
        for iy in range(n):
            cy = origin + (iy + 0.5) * cell
            for ix in range(n):
                cx = origin + (ix + 0.5) * cell
                best = 1e300
                for j in range(m):
                    d = math.sqrt((coarse[j, 0] - cx) ** 2 + (coarse[j, 1] - cy) ** 2)
                    dc[j] = d
                    best = min(best, d)
                bound = best + 2.0 * half_diag + spacing + 1e-9 * (1.0 + best)
                c = iy * n + ix
                j = 0
                while j < m:
                    if dc[j] > bound:
                        j += 1
                        continue
                    first = j
                    while j + 1 < m and dc[j + 1] <= bound:
                        j += 1
                    if rep == 0:
                        counts[c + 1] += 1
                    else:
                        runs[fill[c], 0] = first
                        runs[fill[c], 1] = j
                        fill[c] += 1
                    j += 1
    return counts, runs


_GRIDS: weakref.WeakKeyDictionary[Any, dict[float, RunGrid]] = weakref.WeakKeyDictionary()


def run_grid(shape: Any, half_size: float) -> RunGrid:
    """The closest-point grid of ``shape`` over ``[−half_size, half_size]²`` (cached per
    shape object: ~30 ms to build, then every step reuses it)."""
    per = _GRIDS.setdefault(shape, {})
    key = float(half_size)
    if key not in per:
        coarse = np.ascontiguousarray(shape._coarse, dtype=np.float64)
        spacing = float(_spacing(coarse))
        n = GRID_CELLS
        origin = -key * (1.0 + 1e-9)
        cell = 2.0 * -origin / n
        start, runs = _build_runs(coarse, origin, cell, n, spacing)
        padded = np.concatenate([coarse[-1:], coarse, coarse[:1]])
        per[key] = RunGrid(origin, cell, n, start, runs, padded, spacing)
    return per[key]
