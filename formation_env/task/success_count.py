"""The compiled success bookkeeping of :mod:`formation_env.task.success`: one sample of
each swarm's formed-run and closest-pair counters.

Apart from :mod:`formation_env.task.success` because it imports numba, which building a
task config must not.
"""

from __future__ import annotations

import numba

__all__ = ["count_rows", "count_swarm"]


@numba.njit(cache=True)
def count_swarm(curve_dist, nearest, gap_error, gap_limit, curve_tol, formed_run, min_pair, b):
    """One sample of swarm ``b``'s bookkeeping, in place (the formula of :func:`count_rows`
    and of the core's compiled formation pass)."""
    N = curve_dist.shape[1]
    gaps = gap_error.shape[0] > 0
    ok = True
    low = min_pair[b]
    for i in range(N):
        if not curve_dist[b, i] <= curve_tol:
            ok = False
        if gaps and not gap_error[b, i] <= gap_limit[b]:
            ok = False
        if nearest[b, i] < low:
            low = nearest[b, i]
    min_pair[b] = low
    formed_run[b] = formed_run[b] + 1 if ok else 0


@numba.njit(cache=True)
def count_rows(curve_dist, nearest, gap_error, gap_limit, curve_tol, formed_run, min_pair):
    """One sample of the bookkeeping, in place: the per-sample test and its counters.

    ``curve_dist``, ``nearest`` (each robot's nearest-neighbour distance) and
    ``gap_error`` are ``(B, N)``, ``gap_limit`` ``(B,)``; a ``gap_error`` with no rows
    means no spacing requirement. A swarm is formed when every robot is within
    ``curve_tol`` of the curve and every link error within its swarm's limit; then its
    ``formed_run`` grows by one, else it restarts at 0. ``min_pair`` keeps the smallest
    ``nearest``. (Compiled with numba on first use: one pass instead of ~6 numpy calls.)
    """
    for b in range(curve_dist.shape[0]):
        count_swarm(curve_dist, nearest, gap_error, gap_limit, curve_tol, formed_run, min_pair, b)
