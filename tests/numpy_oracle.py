"""The plain-numpy oracle of a step's observation and reward terms.

Why in the tests: the running code writes a robot's observation and rewards once, in
compiled form (:mod:`formation_env.core.robot`, inlined into the fused step and the
reference path). This module recomputes them from a core's cached geometry with plain
numpy (the reward terms are at its end), the slow and obviously-right way, so that the
compiled formulas have an independent computation to be checked against. Nothing in the
package runs it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from formation_env.core.layout import OBS_INDEX
from formation_env.metrics import spring_error_saturated

__all__ = [
    "oracle_terms",
    "oracle_observation",
    "distance_term",
    "spring_term",
    "collision_term",
    "effort_term",
    "tracking_term",
    "combine",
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
