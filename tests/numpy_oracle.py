"""The plain-numpy oracle of a step's observation and reward terms.

Why in the tests: the running code writes a robot's observation and rewards once, in
compiled form (:mod:`formation_env.core.robot`, inlined into the fused step and the
reference path). This module recomputes them from a core's cached geometry with plain
numpy and :mod:`formation_env.rewards`, the slow and obviously-right way, so that the
compiled formulas have an independent computation to be checked against. Nothing in the
package runs it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from formation_env import rewards
from formation_env.core.layout import OBS_INDEX

__all__ = ["oracle_terms", "oracle_observation"]

_TINY = 1e-12


def oracle_terms(core: Any) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.float64]]:
    """The unweighted reward terms ``(B, N)`` and the weighted reward of ``core``'s state."""
    cfg = core.config
    nb = core.nb
    pos = core.pose[..., :2]
    terms = {
        "distance": rewards.distance_term(core.F, core._shape_size),
        "spring": rewards.spring_term(nb.dist, core.N, cfg.d_des, cfg.spring_saturation),
        "collision": rewards.collision_term(nb.dist, nb.mask, cfg.limits.radius),
        "effort": rewards.effort_term(core._last_action),
        "tracking": rewards.tracking_term(pos, core.target),
    }
    return terms, rewards.combine(terms, core._weights)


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
