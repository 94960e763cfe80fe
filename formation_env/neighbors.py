"""The two nearest neighbours of every robot, batched over swarms (section 4.1, Fig. 3).

The coordination law, eq. (18), couples each robot to its two nearest neighbours by
springs. This module finds them for a batch of swarms ``pos: (B, N, 2)`` and returns what
an onboard range sensor would report: the neighbour's index, its position *relative* to
the robot (world frame), its distance, and a validity mask. The controller consumes only
``rel`` and ``mask``, so an environment can feed the same law from sensed observations.

Conventions
    * ``rel[b, i, s] = pos[b, index[b, i, s]] − pos[b, i]`` (neighbour minus own position).
    * Slot 0 is the nearest neighbour, slot 1 the second nearest (ties: lower index first
      for the brute-force path, KD-tree order otherwise).
    * ``mask`` is True where the neighbour exists *and* lies within ``sensing_radius``
      (inclusive). An invalid slot is *not sensed*: ``index`` = the robot itself, ``rel`` = 0
      and ``dist`` = :data:`NO_NEIGHBOR_DISTANCE` (a large finite value instead of ``inf``
      so that observations and products stay finite, e.g. ``0 · dist`` is 0, not NaN).
    * N = 1: both slots invalid. N = 2: slot 1 invalid.
    * Coinciding robots are legal: they are each other's neighbours at distance 0 with
      ``rel`` = 0; nothing here divides, so no NaN can arise (the spring law handles the
      zero-length direction).

Algorithms
    ``brute``: the full ``(B, N, N)`` distance tensor and an ``argpartition``; vectorised
    over swarms and robots, O(B·N²) time and memory. ``kdtree``: one ``scipy.spatial.
    cKDTree`` over all swarms at once, each swarm lifted to its own plane ``z = b·S`` with
    ``S`` larger than any swarm's diameter, so no query can cross swarms (no Python loop
    over swarms); query k = 3 and drop the robot itself. ``auto`` picks ``kdtree`` when
    ``N > BRUTE_FORCE_MAX_N`` (see the constant's comment).
"""

from __future__ import annotations

import math
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "Neighbors",
    "NO_NEIGHBOR_DISTANCE",
    "BRUTE_FORCE_MAX_N",
    "two_nearest",
]

#: distance reported for a slot with no (sensed) neighbour
NO_NEIGHBOR_DISTANCE: float = 1.0e6

#: ``auto`` uses brute force up to this swarm size: the crossover with the KD-tree is near
#: N = 50 (``docs/performance.md``, "Neighbour search crossovers").
BRUTE_FORCE_MAX_N: int = 48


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


def _brute(pos: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Indices ``(B, N, 2)`` and squared distances of the two nearest (N ≥ 3)."""
    B, N, _ = pos.shape
    diff = pos[:, None, :, :] - pos[:, :, None, :]  # (B, N, N, 2): [b, i, j] = p_j - p_i
    d2 = np.einsum("bijk,bijk->bij", diff, diff)  # (B, N, N)
    idx = np.arange(N)
    d2[:, idx, idx] = np.inf
    # a stable sort: among equal distances the lower index comes first. (argpartition
    # picked an arbitrary two of several tied robots, e.g. on a lattice.)
    pair = np.argsort(d2, axis=-1, kind="stable")[..., :2]  # (B, N, 2)
    return pair.astype(np.int64), np.take_along_axis(d2, pair, axis=-1)


def _kdtree(pos: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices ``(B, N, 2)`` of the two nearest (N ≥ 3), one KD-tree for all swarms."""
    B, N, _ = pos.shape
    lo = pos.min(axis=1)  # (B, 2)
    hi = pos.max(axis=1)  # (B, 2)
    diameter = float(np.max(np.linalg.norm(hi - lo, axis=-1)))
    sep = 2.0 * diameter + 1.0
    local = pos - lo[:, None, :]  # (B, N, 2), keeps coordinates small
    z = np.broadcast_to((np.arange(B, dtype=np.float64) * sep)[:, None, None], (B, N, 1))
    pts = np.concatenate([local, z], axis=-1).reshape(B * N, 3)
    tree = cKDTree(pts)
    k = min(4, B * N)
    dist, res = tree.query(pts, k=k)  # (B*N, k), self usually among them
    me = np.arange(B * N)[:, None]
    # order (self last, then distance, then index): the tree's own order among equal
    # distances is arbitrary, and ties must go to the lower index
    key_self = (res == me).astype(np.float64)
    order = np.lexsort((res, dist, key_self), axis=1)[:, :2]
    nb = np.take_along_axis(res, order, axis=1)  # (B*N, 2) global indices
    d_second = np.take_along_axis(dist, order[:, 1:2], axis=1)[:, 0]
    # rows where more robots may tie at the second distance than the query returned
    # (its farthest result is that close too): decide exactly from every robot in range
    unsure = np.nonzero(dist[:, -1] <= d_second)[0] if k == 4 else np.empty(0, np.int64)
    for row in unsure.tolist():  # rare: exact ties of four or more robots
        cand = np.array(sorted(tree.query_ball_point(pts[row], d_second[row])), np.int64)
        cand = cand[cand != row]
        dc = np.linalg.norm(pts[cand] - pts[row], axis=1)
        nb[row] = cand[np.lexsort((cand, dc))[:2]]
    return (nb.reshape(B, N, 2) % N).astype(np.int64)


def two_nearest(
    pos: ArrayLike,
    sensing_radius: float = math.inf,
    method: Literal["auto", "brute", "kdtree"] = "auto",
) -> Neighbors:
    """Find the two nearest neighbours of every robot of every swarm.

    Args:
        pos: robot positions ``(B, N, 2)``.
        sensing_radius: neighbours farther than this are not sensed (mask False); the paper
            switches springs off beyond a threshold (section 4.1). ``inf`` = unlimited.
        method: ``"auto"`` (brute force for N ≤ BRUTE_FORCE_MAX_N, else KD-tree),
            ``"brute"`` or ``"kdtree"``.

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
    if method not in ("auto", "brute", "kdtree"):
        raise ValueError(f"unknown method {method!r}; use 'auto', 'brute' or 'kdtree'")

    self_idx = np.broadcast_to(np.arange(N, dtype=np.int64)[None, :, None], (B, N, 2))
    index = self_idx.copy()
    exists = np.zeros((B, N, 2), dtype=bool)
    if N == 2:
        index[:, :, 0] = 1 - np.arange(N)[None, :]
        exists[:, :, 0] = True
    elif N >= 3:
        use_tree = method == "kdtree" or (method == "auto" and N > BRUTE_FORCE_MAX_N)
        index = _kdtree(pos) if use_tree else _brute(pos)[0]
        exists[:] = True

    bidx = np.arange(B)[:, None, None]
    rel = pos[bidx, index] - pos[:, :, None, :]  # (B, N, 2, 2)
    dist = np.sqrt(np.einsum("bnsk,bnsk->bns", rel, rel))  # (B, N, 2)
    mask = exists & (dist <= radius)
    index = np.where(mask, index, self_idx)
    rel = np.where(mask[..., None], rel, 0.0)
    dist = np.where(mask, dist, NO_NEIGHBOR_DISTANCE)
    return Neighbors(index=index, rel=rel, dist=dist, mask=mask)
