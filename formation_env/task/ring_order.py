"""The compiled ring of :mod:`formation_env.task.spacing`: each swarm's robots in
counter-clockwise order along the curve, and their arc gaps.

Apart from :mod:`formation_env.task.spacing` because it imports numba, which building a
task config must not (``spacing`` is imported by the config's checks).
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["ring_of_swarm", "ring_rows"]


@numba.njit(cache=True)
def ring_of_swarm(s, P, order, ahead, behind, head, tail, b):
    """The ring of swarm ``b`` into row b of the ``(B, N)`` outputs (``head`` and
    ``tail`` all False before): the one formula of :func:`~formation_env.task.spacing.ring`
    and of the core's compiled formation pass.

    Stable order (equal arc positions keep the lower index first); the gap of the last
    robot wraps one lap; the head is the first robot (in that order) with the largest
    gap ahead and the tail its successor.
    """
    N = s.shape[1]
    o = np.argsort(s[b], kind="mergesort")
    widest = 0
    best = -1.0
    for k in range(N):
        i = o[k]
        j = o[(k + 1) % N]
        g = s[b, j] - s[b, i]
        if k == N - 1:
            g += P[b]
        order[b, k] = i
        ahead[b, i] = g
        behind[b, j] = g
        if g > best:
            best = g
            widest = k
    head[b, o[widest]] = True
    tail[b, o[(widest + 1) % N]] = True


@numba.njit(cache=True)
def ring_rows(s, P, order, ahead, behind, head, tail):
    """:func:`~formation_env.task.spacing.ring`'s work, one swarm after the other."""
    for b in range(s.shape[0]):
        ring_of_swarm(s, P, order, ahead, behind, head, tail, b)
