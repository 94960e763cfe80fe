"""Per-swarm means of the per-robot step results, in one compiled pass.

Why: the vector env reports ten swarm means per step (distance, spring error, the
in-formation fraction and flag, five reward terms, the reward). As ten numpy reductions
over (B, N) arrays, three of them strided views of the fused step's geometry buffer,
they cost 0.9-1.8 ms per step at (4096, 5), ~10 % of the step. One pass over the robots
reads each value once.
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = ["RobotResults", "SWARM_MEAN_COLUMNS", "SwarmMeans", "swarm_means", "swarm_range"]

#: columns of the ``(B, K + 4)`` array of :func:`swarm_means`, after the K terms
SWARM_MEAN_COLUMNS: tuple[str, ...] = ("distance", "spring_error", "in_formation", "reward")


class RobotResults(NamedTuple):
    """Per-robot results flat over the robots (robot i of swarm b at ``b·N + i``):
    ``dist``, ``spring_error``, ``reward`` and ``in_formation`` ``(M,)``, and the K
    unweighted reward terms ``terms (K, M)``."""

    dist: NDArray[np.float64]
    spring_error: NDArray[np.float64]
    in_formation: NDArray[np.bool_]
    terms: NDArray[np.float64]
    reward: NDArray[np.float64]


class SwarmMeans(NamedTuple):
    """``means (B, K + 4)``: the K term means, then :data:`SWARM_MEAN_COLUMNS`;
    ``all_in (B,)``: whether every robot of the swarm is in formation."""

    means: NDArray[np.float64]
    all_in: NDArray[np.bool_]


@numba.njit(cache=True)
def swarm_range(robots, N, b0, b1, out):
    """Rows ``b0 ≤ b < b1`` of :func:`swarm_means` from ``robots`` (a
    :class:`RobotResults`) into ``out`` (a :class:`SwarmMeans`). The fused step calls it
    too, on its own output buffers, so the means exist once."""
    terms = robots.terms
    dist = robots.dist
    spring_error = robots.spring_error
    in_formation = robots.in_formation
    reward = robots.reward
    means = out.means
    all_in = out.all_in
    K = terms.shape[0]
    for b in range(b0, b1):
        base = b * N
        for k in range(K):
            acc = 0.0
            for i in range(N):
                acc += terms[k, base + i]
            means[b, k] = acc / N
        acc_d = 0.0
        acc_s = 0.0
        acc_i = 0.0
        acc_r = 0.0
        every = True
        for i in range(N):
            q = base + i
            acc_d += dist[q]
            acc_s += spring_error[q]
            acc_i += 1.0 if in_formation[q] else 0.0
            every = every and in_formation[q]
            acc_r += reward[q]
        means[b, K] = acc_d / N
        means[b, K + 1] = acc_s / N
        means[b, K + 2] = acc_i / N
        means[b, K + 3] = acc_r / N
        all_in[b] = every


def swarm_means(
    dist: NDArray[np.float64],
    spring_error: NDArray[np.float64],
    in_formation: NDArray[np.bool_],
    terms: tuple[NDArray[np.float64], ...],
    reward: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Means over robots of ``(B, N)`` arrays, and whether every robot is in formation.

    Args:
        dist: distance to the curve ``(B, N)``.
        spring_error: mean spring error per robot ``(B, N)``.
        in_formation: per-robot flags ``(B, N)``.
        terms: the K unweighted reward terms, each ``(B, N)``.
        reward: the per-robot rewards ``(B, N)``.

    Returns:
        ``(means (B, K + 4), all_in (B,))``: the K term means, then the columns of
        :data:`SWARM_MEAN_COLUMNS`. Sums run in robot order (a sequential sum: it differs
        from numpy's pairwise ``mean`` by round-off only).
    """
    B, N = dist.shape
    if N == 0:
        raise ValueError("swarm_means needs at least one robot per swarm")
    K = len(terms)
    out = np.empty((B, K + 4))
    all_in = np.empty(B, dtype=np.bool_)
    flat = np.empty((K, B * N))  # (K, M)
    for k, term in enumerate(terms):
        flat[k] = term.reshape(-1)
    robots = RobotResults(
        dist.reshape(-1), spring_error.reshape(-1), in_formation.reshape(-1), flat,
        reward.reshape(-1),
    )  # fmt: skip
    swarm_range(robots, N, 0, B, SwarmMeans(out, all_in))
    return out, all_in
