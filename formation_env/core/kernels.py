"""A fused numba kernel for the per-step bookkeeping of the core: observations and rewards.

With one swarm of six robots a numpy step pays ~2 µs per array operation, and assembling
25 observation entries and five reward terms takes ~40 of them. This kernel does the same
work in one pass over the robots (same formulas as :mod:`formation_env.rewards` and
:mod:`formation_env.core.layout`; the tests compare it with the numpy reference
:meth:`formation_env.core.sim.FormationCore._assemble_numpy`).
"""

from __future__ import annotations

import math

import numba

__all__ = ["assemble", "frame_fields"]

_TINY = 1e-12


@numba.njit(cache=True)
def assemble(
    pose,  # (B, N, 3)
    control,  # (B, N, 2)
    center,  # (B, 1, 2)
    fscale,  # (B, 1)
    F,  # (B, N)
    G,  # (B, N, 2)
    curve_point,  # (B, N, 2)
    tangent,  # (B, N, 2)
    curve_dist,  # (B, N)
    nb_rel,  # (B, N, 2, 2)
    nb_dist,  # (B, N, 2)
    nb_mask,  # (B, N, 2) bool
    target,  # (B, N, 2)
    latched,  # (B, N) bool
    action,  # (B, N, 2)
    exists,  # (2,) bool
    d_des,
    saturation,
    radius,
    weights,  # (5,) distance, spring, collision, effort, tracking
    low,  # (D,) float32
    high,  # (D,) float32
    obs,  # out (B, N, D) float32
    terms,  # out (5, B, N) float64
    reward,  # out (B, N) float64
):  # pragma: no cover - compiled; covered through FormationCore
    B, N = F.shape
    D = obs.shape[2]
    n_slots = 0
    for k in range(2):
        if exists[k]:
            n_slots += 1
    for b in range(B):
        s_f = fscale[b, 0]
        cx = center[b, 0, 0]
        cy = center[b, 0, 1]
        for i in range(N):
            x = pose[b, i, 0]
            y = pose[b, i, 1]
            c = math.cos(pose[b, i, 2])
            s = math.sin(pose[b, i, 2])
            o = obs[b, i]
            o[0] = c
            o[1] = s
            o[2] = control[b, i, 0]
            o[3] = control[b, i, 1]
            o[4] = x - cx
            o[5] = y - cy
            f = F[b, i]
            o[6] = math.tanh(f / s_f)
            gx = G[b, i, 0]
            gy = G[b, i, 1]
            gn = math.sqrt(gx * gx + gy * gy)
            if gn > _TINY:
                gx /= gn
                gy /= gn
            else:
                gx = 0.0
                gy = 0.0
            o[7] = c * gx + s * gy
            o[8] = c * gy - s * gx
            vx = curve_point[b, i, 0] - x
            vy = curve_point[b, i, 1] - y
            o[9] = c * vx + s * vy
            o[10] = c * vy - s * vx
            tx = tangent[b, i, 0]
            ty = tangent[b, i, 1]
            tn = math.sqrt(tx * tx + ty * ty)
            if tn > _TINY:
                tx /= tn
                ty /= tn
            else:
                tx = 0.0
                ty = 0.0
            o[11] = c * tx + s * ty
            o[12] = c * ty - s * tx
            dist = curve_dist[b, i]
            o[13] = -dist if f < 0.0 else dist
            spring = 0.0
            hits = 0.0
            for k in range(2):
                m = nb_mask[b, i, k]
                rx = nb_rel[b, i, k, 0]
                ry = nb_rel[b, i, k, 1]
                d = nb_dist[b, i, k]
                base = 14 + 3 * k
                o[base] = c * rx + s * ry
                o[base + 1] = c * ry - s * rx
                o[base + 2] = (d - d_des) if m else 0.0
                o[20 + k] = 1.0 if m else 0.0
                if exists[k]:
                    e = abs(d - d_des)
                    spring += e if e < saturation else saturation
                if m and d < 2.0 * radius:
                    hits += 1.0
            wx = target[b, i, 0] - x
            wy = target[b, i, 1] - y
            o[22] = c * wx + s * wy
            o[23] = c * wy - s * wx
            o[24] = 1.0 if latched[b, i] else 0.0
            for j in range(D):
                if o[j] < low[j]:
                    o[j] = low[j]
                elif o[j] > high[j]:
                    o[j] = high[j]
            # reward terms (formation_env.rewards)
            t_dist = -s_f * math.log1p(abs(f) / s_f)
            t_spring = -spring / n_slots if n_slots > 0 else 0.0
            t_coll = 0.0 - hits
            a0 = action[b, i, 0]
            a1 = action[b, i, 1]
            t_eff = 0.0 - 0.5 * (a0 * a0 + a1 * a1)
            t_track = -math.sqrt(wx * wx + wy * wy)
            terms[0, b, i] = t_dist
            terms[1, b, i] = t_spring
            terms[2, b, i] = t_coll
            terms[3, b, i] = t_eff
            terms[4, b, i] = t_track
            reward[b, i] = (
                weights[0] * t_dist
                + weights[1] * t_spring
                + weights[2] * t_coll
                + weights[3] * t_eff
                + weights[4] * t_track
            )


@numba.njit(cache=True)
def frame_fields(
    pose,  # (B, N, 3)
    curve_point,  # (B, N, 2)
    center,  # (B, 2) the frame's translation c
    velocity,  # (B, 2) ċ
    rate,  # (B,) φ̇
    scale_rate,  # (B,) ṡ / s
    low,  # (2,) float32
    high,  # (2,) float32
    world,  # out (B, N, 2) float64
    obs,  # out (B, N, D) float32, columns j, j + 1
    j,
):  # pragma: no cover - compiled; covered through FormationCore
    """The moving frame's velocity at each robot's curve point, ``ċ + φ̇·J(x − c) +
    (ṡ/s)(x − c)``, in the world and (clipped) in the robot frame as the observation's
    ``frame_velocity`` (one pass instead of ~15 numpy operations)."""
    B, N = curve_point.shape[:2]
    for b in range(B):
        for i in range(N):
            dx = curve_point[b, i, 0] - center[b, 0]
            dy = curve_point[b, i, 1] - center[b, 1]
            vx = velocity[b, 0] - rate[b] * dy + scale_rate[b] * dx
            vy = velocity[b, 1] + rate[b] * dx + scale_rate[b] * dy
            world[b, i, 0] = vx
            world[b, i, 1] = vy
            c = math.cos(pose[b, i, 2])
            s = math.sin(pose[b, i, 2])
            lx = c * vx + s * vy
            ly = c * vy - s * vx
            obs[b, i, j] = min(max(lx, low[0]), high[0])
            obs[b, i, j + 1] = min(max(ly, low[1]), high[1])
