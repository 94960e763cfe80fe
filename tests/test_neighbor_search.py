"""The compiled neighbour search (formation_env.neighbor_search, run by
formation_env.neighbors.two_nearest) against the numpy brute force and the KD-tree oracles.

Exact equality: the search, the relative positions and the distances are the same IEEE
operations as the oracle's, and ties go to the lower index on every path.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy_oracle import oracle_brute_pairs, oracle_kdtree_pairs, oracle_two_nearest

from formation_env.neighbor_search import nearest_pairs, uses_cell_list
from formation_env.neighbors import two_nearest

METHODS = ("auto", "brute", "cells")
RADII = (math.inf, 0.6, 0.0)


def _assert_same(got, want, label: str) -> None:
    for name, a, b in zip(got._fields, got, want):
        assert a.shape == b.shape and a.dtype == b.dtype, (label, name)
        np.testing.assert_array_equal(a, b, err_msg=f"{label}: {name}")


def _lattice(n: int, rng: np.random.Generator) -> np.ndarray:
    """An exact lattice (binary fractions, so distances tie exactly), robots in random
    order, five of them coinciding."""
    side = int(np.ceil(np.sqrt(n)))
    ij = np.stack(np.divmod(np.arange(n), side), axis=-1).astype(float) * 0.25
    pos = ij[rng.permutation(n)]
    if n >= 6:
        pos[:4] = pos[4]
    return pos


@pytest.mark.parametrize(("B", "N"), [(1, 1), (4, 1), (1, 2), (3, 2), (1, 3), (5, 3), (2, 7),
                                      (64, 6), (70, 5), (16, 100), (1, 120), (2, 400)])  # fmt: skip
def test_two_nearest_equals_the_oracles(B: int, N: int) -> None:
    rng = np.random.default_rng(B * 1000 + N)
    pos = rng.uniform(-1.0, 1.0, (B, N, 2)) * math.sqrt(N)
    pos[::2] = np.stack([_lattice(N, rng) for _ in range(len(pos[::2]))])
    for radius in RADII:
        want = oracle_two_nearest(pos, radius)
        if N >= 3 and B * N <= 2000:
            _assert_same(oracle_two_nearest(pos, radius, kdtree=True), want, "kdtree oracle")
        for method in METHODS:
            got = two_nearest(pos, radius, method=method)
            _assert_same(got, want, f"{method} r={radius}")


def test_large_swarms_take_the_cell_list_and_match() -> None:
    """A single large swarm (and a few) goes through the cell list in the default choice,
    sparse and clustered (ring search beyond the 3×3 block), radius finite or not."""
    assert uses_cell_list(1, 1500) and uses_cell_list(3, 200)
    rng = np.random.default_rng(11)
    sparse = rng.uniform(-30.0, 30.0, (1, 1500, 2))
    clusters = rng.normal(0.0, 0.05, (3, 200, 2))
    clusters[:, ::2] += 15.0  # two far-apart clusters per swarm: rings cross empty cells
    for pos in (sparse, clusters):
        for radius in (math.inf, 2.0, 0.01):
            _assert_same(two_nearest(pos, radius), oracle_two_nearest(pos, radius), f"r={radius}")


@pytest.mark.parametrize("N", [3, 9, 64, 300])
def test_nearest_pairs_brute_and_cells_equal_the_oracles(N: int) -> None:
    """Unlimited radius: both compiled searches return the oracle's pairs exactly."""
    rng = np.random.default_rng(N)
    pos = np.stack([_lattice(N, rng), rng.uniform(-2.0, 2.0, (N, 2))])
    xy = np.ascontiguousarray(pos.reshape(-1, 2))
    want = oracle_brute_pairs(pos).reshape(-1, 2)
    np.testing.assert_array_equal(oracle_kdtree_pairs(pos).reshape(-1, 2), want)
    for cells in (False, True, None):
        np.testing.assert_array_equal(nearest_pairs(xy, 2, math.inf, cells), want)


def test_nearest_pairs_marks_missing_robots() -> None:
    """Local indices, −1 where a swarm has fewer than three robots, on both searches."""
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0], [5.0, 7.0]])
    for cells in (False, True):
        np.testing.assert_array_equal(nearest_pairs(xy, 2, math.inf, cells), [[1, -1], [0, -1]] * 2)
        np.testing.assert_array_equal(nearest_pairs(xy, 4, math.inf, cells), [[-1, -1]] * 4)


def test_cell_list_on_degenerate_swarms() -> None:
    """Swarms the grid cannot spread: every robot on one point, all on a line, two tight
    clusters far apart (most cells empty)."""
    rng = np.random.default_rng(4)
    line = np.stack([rng.uniform(-5.0, 5.0, 200), np.full(200, 0.5)], axis=-1)
    far = rng.normal(0.0, 1e-3, (200, 2))
    far[100:] += 1e3
    for pos in (np.full((1, 100, 2), 0.25), line[None], far[None]):
        for radius in (math.inf, 1e-3, 0.0):
            want = oracle_two_nearest(pos, radius)
            _assert_same(two_nearest(pos, radius, method="cells"), want, f"r={radius}")
