"""Spacing along the curve: the ring of robots in counter-clockwise order and its arc gaps.

A formation is the right shape *and* the right spacing. Spacing is measured **along the
curve**: every robot is projected onto the curve (its closest point, parameter θ_c), the
robots are ordered counter-clockwise by the arc length ``s(θ_c)`` of their projections,
and the gap of robot i is the arc length from it to the next robot ahead (its ring
successor). For small gaps this is the chord length of the paper's springs; for even
spacing on a large shape it is what "evenly spread" means.

The two spacings of :class:`formation_env.config.TaskConfig`:

``"even"``
    the N robots share the whole curve: every gap should be ``perimeter / N``.
``"fixed"``
    the paper's spacing: one contiguous chain of N robots with consecutive robots
    ``d_des`` apart. Its N − 1 links are all gaps but the largest, the one ahead of the
    chain's *head* (the robot whose gap ahead is the swarm's largest; ties go to the
    robot that comes first counter-clockwise from θ = 0).

The ring is a communication topology, not a sensing one: the gaps of even spacing
(1.02 on the ellipse with five robots, 1.33 on the star with six) exceed the sensing
radius (0.5), so the robot ahead and the robot behind are linked whatever their distance.
Each robot learns its two gaps from them, and whether it is the head or the tail of the
chain (the robots ahead of and behind the largest gap), which is the outcome of a
max-consensus of the gaps around the ring (the environments give the converged value).
Everything else a robot observes stays local.

All functions are batch-first on ``(B, N)`` arrays with no Python loop over robots.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SPACINGS", "Ring", "ring", "desired_gap", "gap_error", "check_spacing_fits"]

#: the spacings of a formation task (``None`` in a config is the previous, v0 task:
#: reaching the curve, spacing reported but not required)
SPACINGS: tuple[str, ...] = ("even", "fixed")


class Ring(NamedTuple):
    """The robots of each swarm in counter-clockwise order along the curve.

    Attributes:
        order: ``(B, N)`` int64, robot indices sorted by arc position (stable: equal
            positions keep the lower index first).
        arc: ``(B, N)`` arc position ``s(θ_c)`` of each robot's projection, ``[0, P)``.
        ahead: ``(B, N)`` arc gap from each robot to its successor (counter-clockwise).
        behind: ``(B, N)`` arc gap from its predecessor to it.
        head: ``(B, N)`` bool, the robot whose gap ahead is the swarm's largest.
        tail: ``(B, N)`` bool, the robot whose gap behind is the swarm's largest (the
            head's successor; the head itself when N = 1).
    """

    order: NDArray[np.int64]
    arc: NDArray[np.float64]
    ahead: NDArray[np.float64]
    behind: NDArray[np.float64]
    head: NDArray[np.bool_]
    tail: NDArray[np.bool_]


def ring(arc: ArrayLike, perimeter: ArrayLike) -> Ring:
    """The ring of every swarm from the arc positions of its robots.

    Args:
        arc: ``(B, N)`` arc positions in ``[0, P)``.
        perimeter: ``(B,)`` or scalar, the curve length P of each swarm's shape.

    Returns:
        A :class:`Ring`. With one robot both gaps are the perimeter and it is the head.
    """
    s = np.ascontiguousarray(arc, dtype=np.float64)
    B, N = s.shape
    P = np.ascontiguousarray(np.broadcast_to(np.asarray(perimeter, dtype=np.float64), (B,)))
    order = np.empty((B, N), dtype=np.int64)
    ahead = np.empty((B, N))
    behind = np.empty((B, N))
    head = np.zeros((B, N), dtype=np.bool_)
    tail = np.zeros((B, N), dtype=np.bool_)
    from formation_env.task.ring_order import ring_rows  # compiled: imports numba

    ring_rows(s, P, order, ahead, behind, head, tail)
    return Ring(order, s, ahead, behind, head, tail)


def desired_gap(spacing: str, d_des: float, perimeter: ArrayLike, n_robots: int) -> NDArray:
    """The gap each link should have, ``(B,)``: ``P / N`` (even) or ``d_des`` (fixed)."""
    P = np.atleast_1d(np.asarray(perimeter, dtype=np.float64))
    if spacing == "even":
        return P / n_robots
    if spacing == "fixed":
        return np.full(P.shape, float(d_des))
    raise ValueError(f"unknown spacing {spacing!r}; use one of {list(SPACINGS)}")


def gap_error(r: Ring, spacing: str, desired: ArrayLike) -> NDArray[np.float64]:
    """``|gap ahead − desired|`` of every robot, ``(B, N)``, in units of length.

    For ``"fixed"`` the head's gap is the break of the chain, not a link, so its error is
    0; a single robot has no link at all (error 0 for both spacings).
    """
    want = np.asarray(desired, dtype=np.float64).reshape(-1, 1)  # (B, 1)
    err = np.abs(r.ahead - want)
    if spacing == "fixed" or err.shape[1] == 1:
        err = np.where(r.head, 0.0, err)
    return err


def check_spacing_fits(
    spacing: str,
    n_robots: int,
    d_des: float,
    perimeter: float,
    *,
    min_distance: float,
    link_tolerance: float,
    shape: str = "the shape",
) -> None:
    """Refuse a spacing that the robots cannot take on a curve of this perimeter.

    Gaps are arcs along the curve (as everywhere in this module) and a chord is never
    longer than its arc, so robots on the curve whose gap is ``g`` are at most ``g``
    apart. With ``min_distance`` the closest two robots may come (the success
    criterion's ``min_pair`` or two radii, whichever is larger):

    * ``"even"``: the gaps sum to P and the criterion wants each within 10 % of P / N, so
      the smallest is at most P / N: P / N must be at least ``min_distance``;
    * ``"fixed"``: the N − 1 links of ``d_des`` (a chain of ``(N − 1)·d_des``) and the gap
      that closes the ring must fit in P. That gap is the head's, the swarm's largest, or
      else it is counted as a link: it must be at least ``d_des − link_tolerance`` and at
      least ``min_distance``.

    A task outside these bounds could never succeed; its episodes would only show a
    success rate of 0.

    Args:
        spacing: ``"even"`` or ``"fixed"``.
        n_robots: N.
        d_des: the chain's link length (fixed spacing).
        perimeter: the curve length P, at the smallest scale the task shows the shape.
        min_distance: the smallest allowed distance between two robot centres.
        link_tolerance: the criterion's absolute link tolerance (fixed spacing).
        shape: how to name the shape in the message.

    Raises:
        ValueError: the spacing does not fit, with the numbers.
    """
    if n_robots < 2:
        return  # one robot has no gap to keep
    P = float(perimeter)
    if spacing == "even":
        gap = P / n_robots
        if gap < min_distance:
            raise ValueError(
                f"{n_robots} robots evenly on {shape} (perimeter {P:.4g}) would be "
                f"{gap:.4g} apart along the curve (less in a straight line), below the "
                f"{min_distance:g} two robots must keep (max of the success criterion's "
                f"minimum pair distance and 2·robot_radius): at most "
                f"{math.floor(P / min_distance)} robots fit"
            )
    elif spacing == "fixed":
        chain = (n_robots - 1) * d_des
        closing = max(d_des - link_tolerance, min_distance)
        if chain + closing > P * (1.0 + 1e-12):
            raise ValueError(
                f"a chain of {n_robots} robots with d_des = {d_des:g} is {chain:.4g} long "
                f"({n_robots - 1} links) and needs a gap of at least {closing:.4g} to close "
                f"the ring, {chain + closing:.4g} in all, but {shape} has a perimeter of "
                f"{P:.4g}: use fewer robots, a smaller d_des or a larger shape"
            )
    else:
        raise ValueError(f"unknown spacing {spacing!r}; use one of {list(SPACINGS)}")
