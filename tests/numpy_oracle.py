"""Plain-numpy oracles of the compiled per-robot formulas: observation and reward
terms, robot dynamics, two nearest neighbours.

Why in the tests: the running code writes each formula once, in compiled form
(:mod:`formation_env.core.robot` for a robot's observation and rewards,
:mod:`formation_env.dynamics` for its motion, :mod:`formation_env.neighbor_search` for its
neighbours), compiled into the fused step and run by the reference path. This module
recomputes them with plain numpy (the reward terms at its end, ``scipy``'s KD-tree),
the slow and obviously-right way, so that the compiled formulas have an independent
computation to be checked against. Nothing in the package runs it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from formation_env.core.layout import OBS_INDEX
from formation_env.metrics import spring_error_saturated
from formation_env.neighbors import NO_NEIGHBOR_DISTANCE, Neighbors

__all__ = [
    "oracle_terms",
    "oracle_observation",
    "distance_term",
    "spring_term",
    "collision_term",
    "effort_term",
    "tracking_term",
    "combine",
    "oracle_wrap_angle",
    "oracle_saturate_speed",
    "oracle_saturate_unicycle",
    "oracle_point_step",
    "oracle_unicycle_step",
    "oracle_brute_pairs",
    "oracle_kdtree_pairs",
    "oracle_two_nearest",
]

_TINY = 1e-12


def oracle_terms(core: Any) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """The unweighted reward terms ``(B, N)`` and the weighted reward of ``core``'s state."""
    cfg = core.config
    nb = core.nb
    pos = core.pose[..., :2]
    terms = {
        "distance": distance_term(core.F, core._shape_size),
        "spring": spring_term(nb.dist, core.N, cfg.d_des, cfg.spring_saturation),
        "collision": collision_term(nb.dist, nb.mask, cfg.limits.radius),
        "effort": effort_term(core._last_action),
        "tracking": tracking_term(pos, core.target),
        "geometric": geometric_term(pos, core.curve_point),
        "precision": precision_term(pos, core.curve_point),
        "proximity": proximity_term(nb.dist, nb.mask),
    }
    return terms, combine(terms, core._weights)


def oracle_observation(core: Any) -> NDArray[np.float32]:
    """The per-robot observations ``(B, N, D)`` of ``core``'s cached geometry (the 25
    per-robot entries; ring fields, if any, stay 0)."""
    B, N = core.B, core.N
    ix = OBS_INDEX
    th = core.pose[..., 2]
    c = np.cos(th)  # (B, N)
    s = np.sin(th)
    pos = core.pose[..., :2]

    def rot(v: NDArray[np.float64]) -> NDArray[np.float64]:
        # world -> robot frame; v (B, N, ..., 2), broadcast c/s over middle axes
        extra = v.ndim - 3
        cc = c.reshape(c.shape + (1,) * extra)
        ss = s.reshape(s.shape + (1,) * extra)
        x, y = v[..., 0], v[..., 1]
        return np.stack([cc * x + ss * y, cc * y - ss * x], axis=-1)

    gn = np.sqrt(core.G[..., 0] ** 2 + core.G[..., 1] ** 2)[..., None]
    gdir = np.where(gn > _TINY, core.G / np.where(gn > _TINY, gn, 1.0), 0.0)
    tn = np.sqrt(core.tangent[..., 0] ** 2 + core.tangent[..., 1] ** 2)[..., None]
    tdir = np.where(tn > _TINY, core.tangent / np.where(tn > _TINY, tn, 1.0), 0.0)
    nb = core.nb
    mask = nb.mask
    nb_err = np.where(mask, nb.dist - core.config.d_des, 0.0)  # (B, N, 2)
    nb_rel = rot(nb.rel)  # (B, N, 2, 2)

    out = np.zeros((B, N, core.obs_dim), dtype=np.float32)  # ring fields: _formation_pass
    out[..., 0] = c
    out[..., 1] = s
    out[..., ix["control"]] = core.control
    out[..., ix["position"]] = pos - core._center
    out[..., ix["F"].start] = np.tanh(core.F / core._shape_size)
    out[..., ix["grad_dir"]] = rot(gdir)
    out[..., ix["to_curve"]] = rot(core.curve_point - pos)
    out[..., ix["tangent"]] = rot(tdir)
    out[..., ix["signed_distance"].start] = np.where(core.F < 0, -core.curve_dist, core.curve_dist)
    out[..., ix["nb0_rel"]] = nb_rel[:, :, 0]
    out[..., ix["nb0_error"].start] = nb_err[..., 0]
    out[..., ix["nb1_rel"]] = nb_rel[:, :, 1]
    out[..., ix["nb1_error"].start] = nb_err[..., 1]
    out[..., ix["nb_mask"]] = mask
    out[..., ix["to_target"]] = rot(core.target - pos)
    out[..., ix["latched"].start] = core.latched
    np.clip(out, core.obs_low, core.obs_high, out=out)
    return out


# ----------------------------------------------------------------------------- dynamics
# eq. (6) and (16) as vectorised numpy, on valid input (the checks are the package's)


def oracle_wrap_angle(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped to (−π, π]: ``π − ((π − a) mod 2π)`` maps π and −π to π."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def oracle_saturate_speed(vel: NDArray[np.float64], v_max: float) -> NDArray[np.float64]:
    """Velocities ``(..., 2)`` scaled down to the speed ``v_max`` (``inf``: unchanged)."""
    if math.isinf(v_max):
        return vel.copy()
    speed = np.sqrt(np.sum(vel * vel, axis=-1, keepdims=True))  # (..., 1)
    scale = np.minimum(1.0, v_max / np.maximum(speed, 1e-300))
    return vel * scale


def oracle_saturate_unicycle(
    u: NDArray[np.float64], v_max: float, w_max: float
) -> NDArray[np.float64]:
    """Unicycle inputs ``(..., 2)`` clipped to ``|u1| ≤ v_max``, ``|u2| ≤ w_max``."""
    out = np.empty_like(u)
    out[..., 0] = np.clip(u[..., 0], -v_max, v_max)
    out[..., 1] = np.clip(u[..., 1], -w_max, w_max)
    return out


def oracle_point_step(
    pos: NDArray[np.float64], vel: NDArray[np.float64], dt: float, v_max: float
) -> NDArray[np.float64]:
    """Point particles after one period with the saturated velocity held."""
    return pos + dt * oracle_saturate_speed(vel, v_max)


def oracle_unicycle_step(
    pose: NDArray[np.float64], u: NDArray[np.float64], dt: float, v_max: float, w_max: float
) -> NDArray[np.float64]:
    """Unicycles after one period: the exact arc of the clipped inputs, heading wrapped."""
    u = oracle_saturate_unicycle(u, v_max, w_max)
    v = u[..., 0]
    w = u[..., 1]
    th = pose[..., 2]
    half = 0.5 * w * dt
    # chord length of the arc: v·dt·sin(half)/half; np.sinc(x) = sin(πx)/(πx)
    chord = v * dt * np.sinc(half / np.pi)
    mid = th + half
    shape = np.broadcast_shapes(pose.shape, u.shape[:-1] + (3,))
    out = np.empty(shape, dtype=np.float64)
    out[..., 0] = pose[..., 0] + chord * np.cos(mid)
    out[..., 1] = pose[..., 1] + chord * np.sin(mid)
    out[..., 2] = oracle_wrap_angle(th + w * dt)
    return out


# ----------------------------------------------------------------------------- neighbours


def oracle_brute_pairs(pos: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices ``(B, N, 2)`` of the two nearest (N ≥ 3): the full distance tensor and a
    stable sort, so among equal distances the lower index comes first."""
    B, N, _ = pos.shape
    diff = pos[:, None, :, :] - pos[:, :, None, :]  # (B, N, N, 2): [b, i, j] = p_j - p_i
    d2 = np.einsum("bijk,bijk->bij", diff, diff)  # (B, N, N)
    idx = np.arange(N)
    d2[:, idx, idx] = np.inf
    pair = np.argsort(d2, axis=-1, kind="stable")[..., :2]  # (B, N, 2)
    return pair.astype(np.int64)


def oracle_kdtree_pairs(pos: NDArray[np.float64]) -> NDArray[np.int64]:
    """Indices ``(B, N, 2)`` of the two nearest (N ≥ 3) from one ``scipy`` KD-tree over all
    swarms, each lifted to its own plane ``z = b·S`` (S beyond any swarm's diameter)."""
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


def oracle_two_nearest(
    pos: NDArray[np.float64], sensing_radius: float = math.inf, kdtree: bool = False
) -> Neighbors:
    """:func:`formation_env.neighbors.two_nearest`'s result, from one of the two oracles."""
    B, N, _ = pos.shape
    self_idx = np.broadcast_to(np.arange(N, dtype=np.int64)[None, :, None], (B, N, 2))
    index = self_idx.copy()
    exists = np.zeros((B, N, 2), dtype=bool)
    if N == 2:
        index[:, :, 0] = 1 - np.arange(N)[None, :]
        exists[:, :, 0] = True
    elif N >= 3:
        index = oracle_kdtree_pairs(pos) if kdtree else oracle_brute_pairs(pos)
        exists[:] = True
    bidx = np.arange(B)[:, None, None]
    rel = pos[bidx, index] - pos[:, :, None, :]  # (B, N, 2, 2)
    dist = np.sqrt(np.einsum("bnsk,bnsk->bns", rel, rel))  # (B, N, 2)
    mask = exists & (dist <= sensing_radius)
    index = np.where(mask, index, self_idx)
    rel = np.where(mask[..., None], rel, 0.0)
    dist = np.where(mask, dist, NO_NEIGHBOR_DISTANCE)
    return Neighbors(index=index, rel=rel, dist=dist, mask=mask)


# ----------------------------------------------------------------------------- reward terms
# The five reward terms of :mod:`formation_env.rewards`, batch-first in plain numpy: the
# oracle of the compiled ``formation_env.core.robot.reward_terms`` (which is what runs).


def distance_term(F: ArrayLike, scale: ArrayLike) -> NDArray[np.float64]:
    """``−scale·log(1 + |F|/scale)``, ``(B, N)``: the log-compressed algebraic distance."""
    F = np.asarray(F, dtype=np.float64)
    return -scale * np.log1p(np.abs(F) / scale)


def spring_term(
    nb_dist: ArrayLike, n_robots: int, d_des: float, saturation: float
) -> NDArray[np.float64]:
    """Minus the mean saturated spring error over the existing neighbour slots, ``(B, N)``."""
    err = spring_error_saturated(nb_dist, n_robots, d_des, saturation)  # (B, N, 2)
    n_slots = min(max(n_robots - 1, 0), 2)
    if n_slots == 0:
        return np.zeros(err.shape[:-1])
    return -err.sum(axis=-1) / n_slots


def collision_term(nb_dist: ArrayLike, nb_mask: ArrayLike, radius: float) -> NDArray[np.float64]:
    """Minus the number of the two nearest neighbours in body contact, ``(B, N)``."""
    d = np.asarray(nb_dist, dtype=np.float64)
    hit = np.asarray(nb_mask, dtype=bool) & (d < 2.0 * radius)
    return 0.0 - hit.sum(axis=-1).astype(np.float64)


def effort_term(action: ArrayLike) -> NDArray[np.float64]:
    """Minus the mean squared normalised action, ``(B, N)`` from actions ``(B, N, 2)``."""
    a = np.asarray(action, dtype=np.float64)
    return 0.0 - 0.5 * (a[..., 0] ** 2 + a[..., 1] ** 2)


def tracking_term(pos: ArrayLike, target: ArrayLike) -> NDArray[np.float64]:
    """Minus the distance to the tracking target, ``(B, N)``."""
    diff = np.asarray(target, dtype=np.float64) - np.asarray(pos, dtype=np.float64)
    return -np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)


def geometric_term(pos: ArrayLike, curve_point: ArrayLike) -> NDArray[np.float64]:
    """Minus the Euclidean distance to the closest curve point, ``(B, N)`` (recomputed from
    the positions, not read from the kernel's cached distance)."""
    diff = np.asarray(curve_point, dtype=np.float64) - np.asarray(pos, dtype=np.float64)
    return -np.hypot(diff[..., 0], diff[..., 1])


def precision_term(pos: ArrayLike, curve_point: ArrayLike) -> NDArray[np.float64]:
    """``exp(−δ/0.01)`` of that distance δ, ``(B, N)``."""
    return np.exp(geometric_term(pos, curve_point) / 0.01)


def proximity_term(nb_dist: ArrayLike, nb_mask: ArrayLike) -> NDArray[np.float64]:
    """``−Σ max(0, 1 − d/0.06)`` over the sensed nearest-neighbour slots, ``(B, N)``."""
    d = np.asarray(nb_dist, dtype=np.float64)
    close = np.where(np.asarray(nb_mask, dtype=bool), np.maximum(0.0, 1.0 - d / 0.06), 0.0)
    return 0.0 - close.sum(axis=-1)


def combine(terms: Mapping[str, NDArray], weights: Mapping[str, float]) -> NDArray[np.float64]:
    """``Σ weight · term`` over the terms with a non-zero weight, ``(B, N)``."""
    total: NDArray[np.float64] | None = None
    for name, term in terms.items():
        w = float(weights.get(name, 0.0))
        if w == 0.0:
            continue
        total = w * term if total is None else total + w * term
    if total is None:
        first = next(iter(terms.values()))
        return np.zeros(np.shape(first))
    return total
