"""Formation metrics: pure, batch-first functions on arrays shaped ``(B, N, ·)``.

The environments report these in their ``infos``; the evaluation harness and the paper
reproduction call the same functions, so "in formation" means one thing everywhere.

Conventions (shared with :mod:`formation_env.neighbors`): neighbour slots that are not
sensed (farther than the sensing radius, or not existing because N ≤ 2) have
``mask = False`` and ``dist = NO_NEIGHBOR_DISTANCE``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from formation_env.shapes import Shape

__all__ = [
    "neighbor_exists",
    "distance_to_curve",
    "signed_distance_to_curve",
    "spring_error",
    "spring_error_saturated",
    "action_effort",
    "pairwise_distances",
    "min_pair_distance",
    "collision_count",
    "in_formation",
    "swarm_summary",
]


def neighbor_exists(n_robots: int) -> NDArray[np.bool_]:
    """Which of the two neighbour slots exist at all for a swarm of ``n_robots``: ``(2,)``.

    Slot 0 exists for N ≥ 2, slot 1 for N ≥ 3. This is independent of sensing: an
    existing but unsensed neighbour still counts against being in formation.
    """
    return np.array([n_robots >= 2, n_robots >= 3])


def distance_to_curve(shape: Shape, pos: ArrayLike) -> NDArray[np.float64]:
    """Geometric (Euclidean) distance of every robot to the curve, ``(...)``.

    Args:
        shape: the target shape; its ``closest`` does the projection onto the EFD curve.
        pos: positions ``(..., 2)``.
    """
    _, dist = shape.closest(np.asarray(pos, dtype=np.float64))
    return np.asarray(dist, dtype=np.float64)


def signed_distance_to_curve(shape: Shape, pos: ArrayLike) -> NDArray[np.float64]:
    """Geometric distance with the sign of F: negative inside, positive outside, ``(...)``."""
    pos = np.asarray(pos, dtype=np.float64)
    dist = distance_to_curve(shape, pos)
    return np.where(shape.contains(pos), -dist, dist)


def spring_error(
    nb_dist: ArrayLike, nb_mask: ArrayLike, d_des: float, fill: float = 0.0
) -> NDArray[np.float64]:
    """Mean spring error ``|d − d_des|`` over the *sensed* neighbours, ``(B, N)``.

    This is the coordination error of eq. (18): only sensed neighbours pull on a robot.

    Args:
        nb_dist: neighbour distances ``(B, N, 2)``.
        nb_mask: sensed neighbours ``(B, N, 2)``.
        d_des: desired distance.
        fill: value where no neighbour is sensed (0: nothing to correct).
    """
    d = np.asarray(nb_dist, dtype=np.float64)
    m = np.asarray(nb_mask, dtype=bool)
    err = np.where(m, np.abs(d - d_des), 0.0)
    count = m.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = err.sum(axis=-1) / count
    return np.where(count > 0, out, fill)


def spring_error_saturated(
    nb_dist: ArrayLike, n_robots: int, d_des: float, saturation: float
) -> NDArray[np.float64]:
    """Per-slot spring error ``min(|d − d_des|, saturation)``, ``(B, N, 2)``; 0 where the slot
    does not exist.

    An unsensed neighbour (``dist`` = NO_NEIGHBOR_DISTANCE) gets the saturated error
    ``saturation = sensing_radius − d_des``, which is exactly the error of a neighbour at
    the sensing radius: the value is continuous across the cut-off and bounded, and an
    isolated robot is not rewarded for having nobody to keep a distance to.
    """
    d = np.asarray(nb_dist, dtype=np.float64)
    err = np.minimum(np.abs(d - d_des), saturation)
    return err * neighbor_exists(n_robots)


def action_effort(action: ArrayLike) -> NDArray[np.float64]:
    """The mean squared normalised action ``½(a₀² + a₁²)``, ``(...)`` from ``(..., 2)``.

    Minus the env's ``effort`` reward term, whose compiled form
    (:func:`formation_env.core.robot.reward_terms`) is tested against this function, so
    effort means one thing in training and in evaluation. The action is taken as given:
    the env and the evaluation clip it to [−1, 1] first.
    """
    a = np.asarray(action, dtype=np.float64)
    return 0.5 * (a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1])


def pairwise_distances(pos: ArrayLike) -> NDArray[np.float64]:
    """All robot-robot distances ``(B, N, N)`` with ``inf`` on the diagonal."""
    p = np.asarray(pos, dtype=np.float64)
    diff = p[:, None, :, :] - p[:, :, None, :]  # (B, N, N, 2)
    d = np.sqrt(np.einsum("bijk,bijk->bij", diff, diff))
    n = p.shape[1]
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d


def min_pair_distance(pos: ArrayLike) -> NDArray[np.float64]:
    """The smallest distance between two robots of each swarm, ``(B,)`` (inf for N = 1)."""
    return pairwise_distances(pos).min(axis=(-2, -1))


def collision_count(pos: ArrayLike, radius: float) -> NDArray[np.int64]:
    """Number of robot pairs whose bodies overlap (distance < 2·radius), ``(B,)``."""
    d = pairwise_distances(pos)
    return (np.triu(d < 2.0 * radius, k=1)).sum(axis=(-2, -1)).astype(np.int64)


def in_formation(
    curve_dist: ArrayLike,
    nb_dist: ArrayLike,
    n_robots: int,
    d_des: float,
    curve_tolerance: float,
    spring_tolerance: float,
) -> NDArray[np.bool_]:
    """Whether each robot is in formation, ``(B, N)``.

    A robot is in formation when it is within ``curve_tolerance`` of the curve *and* every
    existing neighbour slot holds a sensed neighbour at ``|d − d_des| ≤ spring_tolerance``
    (an unsensed neighbour has ``dist`` = NO_NEIGHBOR_DISTANCE and fails). A single robot
    (N = 1) only needs to be on the curve.
    """
    on_curve = np.asarray(curve_dist) <= curve_tolerance
    ok = np.abs(np.asarray(nb_dist, dtype=np.float64) - d_des) <= spring_tolerance  # (B, N, 2)
    ok = ok | ~neighbor_exists(n_robots)
    return on_curve & ok.all(axis=-1)


def swarm_summary(
    shape: Shape,
    pos: ArrayLike,
    d_des: float,
    sensing_radius: float,
    robot_radius: float,
    curve_tolerance: float,
    spring_tolerance: float,
) -> dict[str, NDArray]:
    """Per-swarm formation metrics, each ``(B,)``, for evaluation and logging.

    Keys: ``mean_distance``, ``max_distance`` (geometric, to the curve),
    ``mean_spring_error`` (over sensed neighbours), ``fraction_in_formation``,
    ``all_in_formation``, ``min_pair_distance``, ``collisions``.
    """
    from formation_env.neighbors import two_nearest

    p = np.asarray(pos, dtype=np.float64)
    if p.ndim != 3 or p.shape[-1] != 2:
        raise ValueError(f"pos must have shape (B, N, 2), got {p.shape}")
    n = p.shape[1]
    dist = distance_to_curve(shape, p)  # (B, N)
    nb = two_nearest(p, sensing_radius)
    se = spring_error(nb.dist, nb.mask, d_des)  # (B, N)
    inf_ = in_formation(dist, nb.dist, n, d_des, curve_tolerance, spring_tolerance)
    return {
        "mean_distance": dist.mean(axis=-1),
        "max_distance": dist.max(axis=-1),
        "mean_spring_error": se.mean(axis=-1),
        "fraction_in_formation": inf_.mean(axis=-1),
        "all_in_formation": inf_.all(axis=-1),
        "min_pair_distance": min_pair_distance(p),
        "collisions": collision_count(p, robot_radius),
    }
