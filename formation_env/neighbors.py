"""The two nearest neighbours of every robot, batched over swarms (section 4.1, Fig. 3).

The coordination law, eq. (18), couples each robot to its two nearest neighbours by
springs. This module finds them for a batch of swarms ``pos: (B, N, 2)`` and returns what
an onboard range sensor would report: the neighbour's index, its position *relative* to
the robot (world frame), its distance, and a validity mask. The controller consumes only
``rel`` and ``mask``, so an environment can feed the same law from sensed observations.

Conventions
    * ``rel[b, i, s] = pos[b, index[b, i, s]] − pos[b, i]`` (neighbour minus own position).
    * Slot 0 is the nearest neighbour, slot 1 the second nearest (ties: lower index first).
    * ``mask`` is True where the neighbour exists *and* lies within ``sensing_radius``
      (inclusive). An invalid slot is *not sensed*: ``index`` = the robot itself, ``rel`` = 0
      and ``dist`` = :data:`NO_NEIGHBOR_DISTANCE` (a large finite value instead of ``inf``
      so that observations and products stay finite, e.g. ``0 · dist`` is 0, not NaN).
    * N = 1: both slots invalid. N = 2: slot 1 invalid.
    * Coinciding robots are legal: they are each other's neighbours at distance 0 with
      ``rel`` = 0; nothing here divides, so no NaN can arise (the spring law handles the
      zero-length direction).

Algorithms
    The compiled search of :mod:`formation_env.neighbor_search`, the same code the fused
    step compiles in: brute force over the swarm's robots, in SIMD over up to 64 swarms,
    for small swarms, and a cell list (3×3 block of cells, then rings where needed) for a
    few large swarms, chosen by :func:`formation_env.neighbor_search.uses_cell_list` as in
    the fused step. Both are exact, with ties to the lower index. Around them, this module
    checks the input and builds the relative positions, distances and mask. The numpy
    brute force and the ``scipy`` KD-tree that ran here before are the test oracles.
"""

from __future__ import annotations

import math
import warnings
from typing import Literal, NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.neighbor_search import NO_NEIGHBOR_DISTANCE, nearest_pairs, sensed_slot

__all__ = [
    "Neighbors",
    "NO_NEIGHBOR_DISTANCE",
    "two_nearest",
]

#: the values of ``two_nearest(method=...)``; ``"kdtree"`` is the old name of ``"cells"``
_METHODS = ("auto", "brute", "cells", "kdtree")


class Neighbors(NamedTuple):
    """Two nearest neighbours of each robot.

    Attributes:
        index: ``(B, N, 2)`` int64, neighbour indices within the swarm (self if invalid).
        rel: ``(B, N, 2, 2)`` float64, neighbour position minus own position, world frame.
        dist: ``(B, N, 2)`` float64, Euclidean distances (NO_NEIGHBOR_DISTANCE if invalid).
        mask: ``(B, N, 2)`` bool, neighbour exists and lies within the sensing radius.
    """

    index: NDArray[np.int64]
    rel: NDArray[np.float64]
    dist: NDArray[np.float64]
    mask: NDArray[np.bool_]


@numba.njit(cache=True)
def _sense(xy, pairs, N, radius, index, rel, dist, mask):
    """Each robot's two slots as a range sensor reports them (see :func:`sensed_slot`)."""
    for q in range(xy.shape[0]):
        own = q % N
        for slot in range(2):
            seen = sensed_slot(xy, q - own, pairs[q, slot], xy[q, 0], xy[q, 1], radius)
            index[q, slot] = pairs[q, slot] if seen.sensed else own
            rel[q, slot, 0] = seen.rx
            rel[q, slot, 1] = seen.ry
            dist[q, slot] = seen.dist
            mask[q, slot] = seen.sensed


def two_nearest(
    pos: ArrayLike,
    sensing_radius: float = math.inf,
    method: Literal["auto", "brute", "cells", "kdtree"] = "auto",
) -> Neighbors:
    """Find the two nearest neighbours of every robot of every swarm.

    Args:
        pos: robot positions ``(B, N, 2)``.
        sensing_radius: neighbours farther than this are not sensed (mask False); the paper
            switches springs off beyond a threshold (section 4.1). ``inf`` = unlimited.
        method: ``"auto"`` (the fused step's choice: brute force for small swarms or many
            of them, else the cell list), ``"brute"`` or ``"cells"``. All give the same
            result. ``"kdtree"`` is a deprecated name of ``"cells"`` (the KD-tree is gone).

    Returns:
        A :class:`Neighbors` tuple; see the module docstring for the conventions.

    Raises:
        ValueError: if ``pos`` is not ``(B, N, 2)`` with B, N ≥ 1, contains NaN/inf, the
            radius is negative/NaN, or ``method`` is unknown.
    """
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 2:
        raise ValueError(f"pos must have shape (B, N, 2), got {pos.shape}")
    B, N, _ = pos.shape
    if B < 1 or N < 1:
        raise ValueError(f"pos must hold at least one swarm and one robot, got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("pos contains NaN or inf")
    radius = float(sensing_radius)
    if math.isnan(radius) or radius < 0.0:
        raise ValueError(f"sensing_radius must be >= 0 (or inf), got {sensing_radius!r}")
    if method not in _METHODS:
        raise ValueError(f"unknown method {method!r}; use 'auto', 'brute' or 'cells'")
    if method == "kdtree":
        warnings.warn(
            "two_nearest(method='kdtree') is deprecated: the search is compiled now; "
            "'cells' (the cell list) is its replacement",
            DeprecationWarning,
            stacklevel=2,
        )
    cells = None if method == "auto" else method != "brute"
    M = B * N
    xy = np.ascontiguousarray(pos.reshape(M, 2))
    pairs = nearest_pairs(xy, B, radius, cells)
    index = np.empty((B, N, 2), dtype=np.int64)
    rel = np.empty((B, N, 2, 2))
    dist = np.empty((B, N, 2))
    mask = np.empty((B, N, 2), dtype=np.bool_)
    _sense(xy, pairs, N, radius, *(a.reshape(M, *a.shape[2:]) for a in (index, rel, dist, mask)))
    return Neighbors(index=index, rel=rel, dist=dist, mask=mask)
