"""The two nearest neighbours of every robot, compiled: the search both step paths run.

Why a module of its own: the fused step (:mod:`formation_env.core.fast`) compiles the
per-robot search in, and :func:`formation_env.neighbors.two_nearest` (the reference path,
the analytic controller, the paper's experiments) runs the same code through
:func:`nearest_pairs`, so the neighbour search exists once. The plain-numpy and KD-tree
searches it replaced are the test oracles (``tests/numpy_oracle.py``).

Two exact algorithms, picked by :func:`uses_cell_list`; both order candidates by
(squared distance, index), so ties go to the lower index:

* brute force over every other robot of the swarm, in SIMD over up to 64 swarms at once
  (:func:`_nb_brute`); O(N²) per swarm, the fastest for small swarms;
* a cell list for a few large swarms (:func:`_build_cells`, :func:`_nb_cells`): the 3×3
  block of cells first, as three contiguous ranges of cell-sorted coordinates, then a ring
  search where needed. Rings stop once no unvisited robot can be nearer, or once they lie
  beyond the sensing radius, where a neighbour would not be sensed (a result beyond the
  radius may then not be the true nearest: callers mask it).

Indices are local to the swarm, −1 where a swarm has too few robots.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

# the cache locator must be installed before a kernel is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401

__all__ = [
    "BATCHED_BRUTE_MAX_N",
    "BATCHED_BRUTE_MIN_SWARMS",
    "CellList",
    "CELL_LIST_MIN_N",
    "NO_NEIGHBOR_DISTANCE",
    "SensedSlot",
    "nearest_pairs",
    "sensed_slot",
    "uses_cell_list",
]

#: distance reported for a slot with no (sensed) neighbour (finite, so that products with
#: it stay finite; see :mod:`formation_env.neighbors`)
NO_NEIGHBOR_DISTANCE: float = 1.0e6

#: swarms of at least this many robots use the cell list for neighbours when the batch
#: has fewer than :data:`BATCHED_BRUTE_MIN_SWARMS` swarms (brute force below)
CELL_LIST_MIN_N: int = 64
#: from this many swarms on, the brute force runs in SIMD over swarms (:func:`_nb_brute`)
BATCHED_BRUTE_MIN_SWARMS: int = 16
#: ... and it stays faster than the cell list below this many robots per swarm
BATCHED_BRUTE_MAX_N: int = 320


@numba.njit(cache=True, inline="always")
def _offer(d2, j, b0, j0, b1, j1):
    """Insert candidate (d2, j) into the sorted pair; ties go to the lower index."""
    if d2 < b0 or (d2 == b0 and j < j0):
        return d2, j, b0, j0
    if d2 < b1 or (d2 == b1 and j < j1):
        return b0, j0, d2, j
    return b0, j0, b1, j1


class CellList(NamedTuple):
    """Per-swarm cell lists of B swarms of N robots (what :func:`_build_cells` returns).

    Attributes:
        meta: ``(B, 6)`` each swarm's grid: origin x0, y0, cell size h, nx, ny and the
            index of its first cell.
        start: ``(C + 1,)`` CSR offsets of the C cells of all swarms into ``order``.
        order: ``(B·N,)`` the robots sorted by cell (robots of a cell in index order).
        xy: ``(B·N, 2)`` their coordinates in that order.
    """

    meta: NDArray[np.float64]
    start: NDArray[np.int64]
    order: NDArray[np.int64]
    xy: NDArray[np.float64]


@numba.njit(cache=True)
def _build_cells(xy, B, N, sense):
    """The :class:`CellList` of positions ``xy (B·N, 2)``, about two robots per cell."""
    meta = np.empty((B, 6))
    offs = np.empty(B + 1, dtype=np.int64)
    offs[0] = 0
    for b in range(B):
        x0 = 1e300
        y0 = 1e300
        x1 = -1e300
        y1 = -1e300
        for i in range(N):
            q = b * N + i
            x0 = min(x0, xy[q, 0])
            y0 = min(y0, xy[q, 1])
            x1 = max(x1, xy[q, 0])
            y1 = max(y1, xy[q, 1])
        wx = max(x1 - x0, 1e-9)
        wy = max(y1 - y0, 1e-9)
        h = math.sqrt(wx * wy / (0.5 * N))  # about two robots per cell
        h = max(h, 1e-9)
        if sense < 1e300:
            h = min(h, max(sense, 1e-9) * 4.0)
        nx = min(int(wx / h) + 1, 4 * N)
        ny = min(int(wy / h) + 1, 4 * N)
        h = max(wx / nx, wy / ny) * (1.0 + 1e-12)
        if h <= 0.0:
            h = 1e-9
        meta[b, 0] = x0
        meta[b, 1] = y0
        meta[b, 2] = h
        meta[b, 3] = nx
        meta[b, 4] = ny
        meta[b, 5] = offs[b]
        offs[b + 1] = offs[b] + nx * ny
    total = offs[B]
    start = np.zeros(total + 1, dtype=np.int64)
    cell_of = np.empty(B * N, dtype=np.int64)
    for b in range(B):
        x0 = meta[b, 0]
        y0 = meta[b, 1]
        h = meta[b, 2]
        nx = int(meta[b, 3])
        ny = int(meta[b, 4])
        base = offs[b]
        for i in range(N):
            q = b * N + i
            cx = min(int((xy[q, 0] - x0) / h), nx - 1)
            cy = min(int((xy[q, 1] - y0) / h), ny - 1)
            c = base + cy * nx + cx
            cell_of[q] = c
            start[c + 1] += 1
    for c in range(total):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(B * N, dtype=np.int64)
    sorted_xy = np.empty((B * N, 2))
    for q in range(B * N):  # increasing q: robots of a cell stay in index order
        c = cell_of[q]
        order[fill[c]] = q
        sorted_xy[fill[c], 0] = xy[q, 0]
        sorted_xy[fill[c], 1] = xy[q, 1]
        fill[c] += 1
    return CellList(meta, start, order, sorted_xy)


@numba.njit(cache=True, inline="always")
def _scan(sorted_xy, order, t0, t1, q, bN, px, py, pair):
    """Offer the robots ``sorted_xy[t0:t1]`` (contiguous, cell order; see
    :class:`CellList`) to the nearest ``pair`` = (d0², j0, d1², j1) of robot q at
    ``(px, py)``; returns the new pair."""
    b0, j0, b1, j1 = pair
    for t in range(t0, t1):
        r = order[t]
        if r == q:
            continue
        dx = sorted_xy[t, 0] - px
        dy = sorted_xy[t, 1] - py
        b0, j0, b1, j1 = _offer(dx * dx + dy * dy, r - bN, b0, j0, b1, j1)
    return b0, j0, b1, j1


@numba.njit(cache=True, inline="always")
def _scan_select(sorted_xy, order, t0, t1, q, px, py, pair):
    """Offer robots ``sorted_xy[t0:t1]`` (self excluded) to the nearest ``pair``, ordered by
    (squared distance, robot index) as the reference. Why selects, not ``_offer``'s
    early returns: which candidate improves the pair is unpredictable, and the
    mispredicted jumps cost ~10 ns per candidate; the selects become conditional moves."""
    b0, j0, b1, j1 = pair
    for t in range(t0, t1):
        r = order[t]
        dx = sorted_xy[t, 0] - px
        dy = sorted_xy[t, 1] - py
        d = dx * dx + dy * dy
        d = np.inf if r == q else d
        lt0 = d < b0 or (d == b0 and r < j0)
        lt1 = d < b1 or (d == b1 and r < j1)
        nb1 = b0 if lt0 else (d if lt1 else b1)
        nj1 = j0 if lt0 else (r if lt1 else j1)
        b0 = d if lt0 else b0
        j0 = r if lt0 else j0
        b1 = nb1
        j1 = nj1
    return b0, j0, b1, j1


@numba.njit(cache=True, inline="always")
def _nb_cells(xy, q, b, N, meta, start, order, sorted_xy, sense):
    """The two nearest of robot q (swarm b, N robots a swarm; local indices, −1 where
    none) by the cell list ``(meta, start, order, sorted_xy)`` (the fields of a
    :class:`CellList`, passed apart: read from the tuple for every robot, they cost 13 %
    of the step): its 3×3 block of cells, then rings while the pair is not certain and
    the ring lies within the sensing radius."""
    px = xy[q, 0]
    py = xy[q, 1]
    x0 = meta[b, 0]
    y0 = meta[b, 1]
    h = meta[b, 2]
    nx = int(meta[b, 3])
    ny = int(meta[b, 4])
    base = int(meta[b, 5])
    cx = min(int((px - x0) / h), nx - 1)
    cy = min(int((py - y0) / h), ny - 1)
    bN = b * N
    # rings 0 and 1 at once: in each of the three rows, the cells cx − 1 … cx + 1 are
    # consecutive, so their robots are one contiguous range of the cell-sorted arrays,
    # scanned with conditional moves (self enters as +inf and is dropped below)
    xa = max(cx - 1, 0)
    xb = min(cx + 1, nx - 1)
    big = 1 << 62
    pair = (np.inf, big, np.inf, big)
    for yy in range(max(cy - 1, 0), min(cy + 1, ny - 1) + 1):
        row = base + yy * nx
        pair = _scan_select(sorted_xy, order, start[row + xa], start[row + xb + 1], q, px, py, pair)
    b0, j0, b1, j1 = pair
    j0 = j0 if b0 < np.inf else -1
    j1 = j1 if b1 < np.inf else -1
    j0 = j0 - bN if j0 >= 0 else -1
    j1 = j1 - bN if j1 >= 0 else -1
    # no unvisited robot is nearer than the block's edge (≥ h away); farther rings only
    # where the pair is not yet certain (sparse swarms)
    if b1 < h * h or h > sense:
        return j0, j1
    pair = (b0, j0, b1, j1)
    kmax = max(nx, ny)
    for k in range(2, kmax + 1):
        lo_y = max(cy - k, 0)
        hi_y = min(cy + k, ny - 1)
        for yy in range(lo_y, hi_y + 1):
            row = base + yy * nx
            if yy == cy - k or yy == cy + k:  # an edge row of the ring: all its cells
                c0 = row + max(cx - k, 0)
                c1 = row + min(cx + k, nx - 1)
                pair = _scan(sorted_xy, order, start[c0], start[c1 + 1], q, bN, px, py, pair)
            else:  # an inner row: the ring's two end cells
                for xx in (cx - k, cx + k):
                    if 0 <= xx < nx:
                        pair = _scan(
                            sorted_xy, order, start[row + xx], start[row + xx + 1], q, bN,
                            px, py, pair,
                        )  # fmt: skip
        b0, j0, b1, j1 = pair
        reach = k * h  # no unvisited robot is nearer than this
        if b1 < reach * reach or reach > sense:
            break
    return j0, j1


#: swarms whose brute-force neighbour search shares one pass (the SIMD lanes)
_SWARM_LANES: int = 64


@numba.njit(cache=True)
def _nb_brute(xy, N, q0, q1, nb_pair):
    """``nb_pair[q − q0]``: the two nearest robots of robot q's swarm (local indices, −1 where
    none), for q in [q0, q1), ties to the lower index as the reference.

    Why this layout: one robot's search is a chain of dependent selects, and a min-reduction
    plus a scan mispredicts its exit (~34 ns per robot at N = 5, ~190 at N = 50). Here
    the lanes are up to 64 *swarms*: robot i of every swarm is offered candidate j at once,
    from coordinates transposed to ``(N, lanes)``, so the select chain runs in SIMD over
    swarms (~4 ns per robot at N = 5, ~30 at N = 50). Each lane does exactly the scalar
    arithmetic of the reference, candidates in increasing j with a strict ``<``, so a lane
    keeps the lower index on ties and no result depends on the other lanes."""
    L = _SWARM_LANES
    X = np.empty((N, L))
    Y = np.empty((N, L))
    b0 = np.empty(L)
    b1 = np.empty(L)
    j0 = np.empty(L, dtype=np.int64)
    j1 = np.empty(L, dtype=np.int64)
    s_end = (q1 - 1) // N + 1
    for s0 in range(q0 // N, s_end, L):
        g = min(L, s_end - s0)
        for j in range(N):
            for s in range(g):
                X[j, s] = xy[(s0 + s) * N + j, 0]
                Y[j, s] = xy[(s0 + s) * N + j, 1]
        for i in range(N):
            for s in range(g):
                b0[s] = np.inf
                b1[s] = np.inf
                j0[s] = -1
                j1[s] = -1
            for j in range(N):
                if j == i:
                    continue
                for s in range(g):
                    dx = X[j, s] - X[i, s]
                    dy = Y[j, s] - Y[i, s]
                    d = dx * dx + dy * dy
                    lt0 = d < b0[s]
                    lt1 = d < b1[s]
                    nb1 = b0[s] if lt0 else (d if lt1 else b1[s])
                    nj1 = j0[s] if lt0 else (j if lt1 else j1[s])
                    b0[s] = d if lt0 else b0[s]
                    j0[s] = j if lt0 else j0[s]
                    b1[s] = nb1
                    j1[s] = nj1
            for s in range(g):
                q = (s0 + s) * N + i
                if q0 <= q < q1:
                    nb_pair[q - q0, 0] = j0[s]
                    nb_pair[q - q0, 1] = j1[s]


def uses_cell_list(B: int, N: int) -> bool:
    """Whether the fused step finds neighbours with the cell list (else brute force), for
    B swarms per thread chunk of N robots each.

    The brute force is SIMD over swarms, so it needs enough of them; the cell list wins
    for a few large swarms. The crossovers behind the thresholds are tabulated in
    ``docs/performance.md`` ("Neighbour search crossovers").
    """
    if N < CELL_LIST_MIN_N:
        return False
    return B < BATCHED_BRUTE_MIN_SWARMS or N >= BATCHED_BRUTE_MAX_N


class SensedSlot(NamedTuple):
    """One neighbour slot as a range sensor reports it (what :func:`sensed_slot` returns).

    Attributes:
        sensed: the neighbour exists and lies within the sensing radius (inclusive).
        rx, ry: its position minus the robot's (world frame); 0 where not sensed.
        dist: its distance; :data:`NO_NEIGHBOR_DISTANCE` where not sensed.
    """

    sensed: bool
    rx: float
    ry: float
    dist: float


@numba.njit(cache=True, inline="always")
def sensed_slot(xy, base, k, px, py, radius):
    """The view of a robot at ``(px, py)`` of its neighbour ``k`` (local index, −1 = none)
    of the swarm whose first row of ``xy`` is ``base``: offset and distance where ``k``
    lies within ``radius``."""
    sensed = False
    rx = 0.0
    ry = 0.0
    dist = NO_NEIGHBOR_DISTANCE
    if k >= 0:
        rx = xy[base + k, 0] - px
        ry = xy[base + k, 1] - py
        dd = math.sqrt(rx * rx + ry * ry)
        if dd <= radius:
            sensed = True
            dist = dd
        else:
            rx = 0.0
            ry = 0.0
    return SensedSlot(sensed, rx, ry, dist)


@numba.njit(cache=True)
def _cells_pairs(xy, B, N, sense, out):
    """``out[q]``: the two nearest of every robot q by the cell list (local indices)."""
    meta, start, order, sorted_xy = _build_cells(xy, B, N, sense)
    for q in range(B * N):
        k0, k1 = _nb_cells(xy, q, q // N, N, meta, start, order, sorted_xy, sense)
        out[q, 0] = k0
        out[q, 1] = k1


def nearest_pairs(
    xy: NDArray[np.float64],
    swarms: int,
    sensing_radius: float = math.inf,
    cells: bool | None = None,
) -> NDArray[np.int64]:
    """The two nearest robots of every robot of ``swarms`` swarms of equal size.

    Args:
        xy: positions ``(B·N, 2)`` float64, C-contiguous, swarm after swarm; finite.
        swarms: B (≥ 1; ``B·N`` rows).
        sensing_radius: the cell list may stop searching beyond it (≥ 0, ``inf`` = none);
            a pair farther than the radius is then not necessarily the nearest, so the
            caller masks it. The brute force ignores it.
        cells: ``True`` cell list, ``False`` brute force, ``None`` as the fused step picks
            (:func:`uses_cell_list`).

    Returns:
        ``(B·N, 2)`` int64: slot 0 the nearest, slot 1 the second nearest, as indices
        within the swarm (ties to the lower index), −1 where the swarm has no such robot.
    """
    M = xy.shape[0]
    N = M // swarms
    out = np.empty((M, 2), dtype=np.int64)
    if cells is None:
        cells = uses_cell_list(swarms, N)
    if cells:
        _cells_pairs(xy, swarms, N, float(sensing_radius), out)
    else:
        _nb_brute(xy, N, 0, M, out)
    return out
