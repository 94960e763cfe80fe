"""The fused numba step of :class:`formation_env.core.FormationCore` (the fast path).

Why: the numpy step costs ~40 array operations (≈ 2 µs each) per call whatever the size,
plus three full EFD evaluations and a 256-sample closest-point pass per robot. This module
does one step of every robot in one compiled pass over the robots: exact unicycle / point
dynamics, the two nearest neighbours, F and ∇F, the closest curve point, the phase-2
target, the observation, the reward terms and the per-robot infos.

Every per-robot result depends on that robot's inputs (and its own swarm) only: nothing is
vectorised across robots with reassociated arithmetic, so swarm b of a batch equals a
single swarm bit for bit. The formulas are those of :mod:`formation_env.dynamics`,
:mod:`formation_env.neighbors`, :mod:`formation_env.shapes.kernels` and
:mod:`formation_env.core.kernels`; ``tests/test_performance_equivalence.py`` checks this
module against the numpy reference path of the core to 1e-9.

Two algorithmic changes, both exact:

* Closest point (:mod:`formation_env.core.closest`): a certified Taylor table of the curve,
  a grid of candidate sample runs over the arena (the reference's candidates and tests),
  and *certified* cells where one Newton step from a second-order start is provably the
  global minimum, to a bound checked per robot. Points outside the grid take the full
  pass.
* Neighbours: brute force for small swarms, in SIMD over up to 64 swarms at once
  (:func:`_nb_brute`); for large ones (:func:`uses_cell_list`) a cell list: the
  3×3 block of cells first, as three contiguous ranges of cell-sorted coordinates, then a
  ring search where needed (exact: rings stop once no unvisited robot can be nearer, or
  once they lie beyond the sensing radius, where a neighbour would not be sensed). Ties
  are broken by the lower index, as in the reference.
"""

from __future__ import annotations

import math
import sys
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from formation_env._numba_cache import drop_stale_cache
from formation_env._parallel_guard import parallel_section
from formation_env.core.closest import TASK_COLUMNS, closest_block, table_point
from formation_env.core.reductions import swarm_range
from formation_env.core.robot import (
    AssemblyParams,
    NeighbourSlot,
    RobotView,
    reward_terms,
    store_terms,
    weighted_reward,
    write_observation,
)
from formation_env.neighbor_search import (
    BATCHED_BRUTE_MAX_N,
    BATCHED_BRUTE_MIN_SWARMS,
    CELL_LIST_MIN_N,
    _build_cells,
    _nb_brute,
    _nb_cells,
    uses_cell_list,
)
from formation_env.neighbors import NO_NEIGHBOR_DISTANCE
from formation_env.shapes.kernels import _block, mod_2pi

__all__ = [
    "BATCHED_BRUTE_MAX_N",
    "BATCHED_BRUTE_MIN_SWARMS",
    "CELL_LIST_MIN_N",
    "PARALLEL_MIN_ROBOTS",
    "fused_step",
    "FusedOutputs",
    "GEO_COLUMNS",
    "OUTPUT_POOL_SIZE",
    "uses_cell_list",
]

#: below this many robots in total the serial kernel runs (thread start-up dominates)
PARALLEL_MIN_ROBOTS: int = 2048
#: rows of the closest-point task buffer (refinements solved per pass)
_TASK_ROWS: int = 1024

drop_stale_cache(
    __file__,
    "shapes/kernels.py",
    "shapes/_ip_unrolled.py",
    "core/closest.py",
    "core/reductions.py",
    "core/robot.py",
)


#: columns of the float64 geometry buffer ``geo (M, len)`` the kernel fills (the phase
#: and the latch go to arrays of their own: the next step reads them, contiguous)
GEO_COLUMNS: dict[str, int] = {
    "F": 0, "Gx": 1, "Gy": 2, "theta": 3, "dist": 4, "cpx": 5, "cpy": 6, "tx": 7, "ty": 8,
    "tgx": 9, "tgy": 10, "spring_error": 11,
}  # fmt: skip
_NGEO = 12
#: columns of the bool buffer ``flags (M, 3)``: the two neighbour masks, in formation
_NFLAGS = 3
_EPS = float(np.finfo(np.float64).eps)


class FusedOutputs(NamedTuple):
    """Everything one fused step writes, shaped ``(B, N, ...)`` (what :func:`fused_step`
    returns; the kernels get the same arrays flattened to M = B·N robots).

    Attributes:
        pose: ``(B, N, 3)``; control: ``(B, N, 2)``.
        geometry: ``(B, N, len(GEO_COLUMNS))`` float64, columns named by
            :data:`GEO_COLUMNS`.
        nb_index: ``(B, N, 2)`` neighbour indices (self where unsensed).
        nb_features: ``(B, N, 2, 3)`` relative position and distance per slot.
        flags: ``(B, N, 3)`` bool: slot 0 / 1 sensed, robot in formation.
        obs: ``(B, N, D)`` float32; terms: ``(5, B, N)``; reward: ``(B, N)``.
        phase: ``(B, N)``; latched: ``(B, N)`` bool.
        swarm_means: ``(B, 9)`` per-swarm means; all_in: ``(B,)`` every robot in formation.
    """

    pose: NDArray[np.float64]
    control: NDArray[np.float64]
    geometry: NDArray[np.float64]
    nb_index: NDArray[np.int64]
    nb_features: NDArray[np.float64]
    flags: NDArray[np.bool_]
    obs: NDArray[np.float32]
    terms: NDArray[np.float64]
    reward: NDArray[np.float64]
    phase: NDArray[np.float64]
    latched: NDArray[np.bool_]
    swarm_means: NDArray[np.float64]
    all_in: NDArray[np.bool_]


# indices of the float64 parameter vector
_P_DT, _P_VMAX, _P_WMAX, _P_S0, _P_S1, _P_LIM, _P_RATE_DT, _P_CTOL = 0, 1, 2, 3, 4, 5, 6, 7
_P_DDES, _P_SAT, _P_RAD, _P_SENSE, _P_STOL, _P_W = 8, 9, 10, 11, 12, 13  # weights 13..17


#: |y| up to which :func:`_cos_small` is a polynomial (its truncation error there is
#: below 1e-20)
_SMALL_ANGLE = 0.5
_COS_TAYLOR = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(9))


@numba.njit(cache=True, inline="always")
def _cos_small(y):
    """cos y: its Taylor polynomial to y¹⁶ for |y| ≤ 0.5, else libm. Why: the half-turn of
    a step is small, and the observation's heading cosine and sine then follow from the
    dynamics' own sines by angle addition instead of two more libm calls."""
    if abs(y) > _SMALL_ANGLE:
        return math.cos(y)
    z = y * y
    acc = _COS_TAYLOR[8]
    for k in range(7, -1, -1):
        acc = _COS_TAYLOR[k] + z * acc
    return acc


@numba.njit(cache=True)
def _dynamics(pose, action, step_params, unicycle, out_pose, out_control, xy, heading_cs, q0, q1):
    # Pose bit-identical to dynamics.unicycle_step / point_step;
    # heading_cs (M, 2): cos and sin of the new heading, for the observation
    dt = step_params[_P_DT]
    vmax = step_params[_P_VMAX]
    wmax = step_params[_P_WMAX]
    lim = step_params[_P_LIM]
    for q in range(q0, q1):
        a0 = min(max(action[q, 0], -1.0), 1.0)
        a1 = min(max(action[q, 1], -1.0), 1.0)
        u0 = a0 * step_params[_P_S0]
        u1 = a1 * step_params[_P_S1]
        if unicycle:
            v = min(max(u0, -vmax), vmax)
            w = min(max(u1, -wmax), wmax)
            th = pose[q, 2]
            half = 0.5 * w * dt
            y = math.pi * (half / math.pi)  # np.sinc(half / π), as numpy computes it
            if y == 0.0:
                y = _EPS
            sy = math.sin(y)
            chord = v * dt * (sy / y)
            mid = th + half
            cm = math.cos(mid)
            sm = math.sin(mid)
            x = pose[q, 0] + chord * cm
            yy = pose[q, 1] + chord * sm
            out_pose[q, 2] = math.pi - mod_2pi(math.pi - (th + w * dt))
            # the new heading is mid + y up to round-off (and a whole turn)
            cy = _cos_small(y)
            heading_cs[q, 0] = cm * cy - sm * sy
            heading_cs[q, 1] = sm * cy + cm * sy
            out_control[q, 0] = a0
            out_control[q, 1] = a1
        else:
            speed = math.sqrt(u0 * u0 + u1 * u1)
            scale = min(1.0, vmax / max(speed, 1e-300))
            vx = u0 * scale
            vy = u1 * scale
            x = pose[q, 0] + dt * vx
            yy = pose[q, 1] + dt * vy
            out_pose[q, 2] = 0.0
            heading_cs[q, 0] = 1.0
            heading_cs[q, 1] = 0.0
            out_control[q, 0] = vx / vmax
            out_control[q, 1] = vy / vmax
        x = min(max(x, -lim), lim)
        yy = min(max(yy, -lim), lim)
        out_pose[q, 0] = x
        out_pose[q, 1] = yy
        xy[q, 0] = x
        xy[q, 1] = yy


@numba.njit(cache=True)
def _robots(
    xy,
    heading_cs,
    pose,
    control,
    latched_old,
    phase_old,
    action,
    B,
    N,
    step_params,
    exists0,
    exists1,
    use_cells,
    meta,
    start,
    order,
    sorted_xy,
    coef,
    tab_h,
    padded,
    spacing,
    g_origin,
    g_cell,
    g_n,
    g_start,
    g_runs,
    g_cert,
    ip_ox,
    ip_oy,
    ip_inv,
    cheb,
    center,
    fscale,
    low,
    high,
    geo,
    nb_index,
    nb_f,
    flags,
    obs,
    terms,
    reward,
    phase_new,
    latched_new,
    q0,
    q1,
    gxy,
    frame,
    framed,
):
    # One contiguous range of robots [q0, q1). ``gxy`` holds the
    # positions the geometry is computed at: ``xy`` itself, or with a moving target
    # (``framed``) the positions in each swarm's shape frame, ``frame[b]`` = (cx, cy,
    # cos φ, sin φ, s); the geometry is then mapped back to the world (see _to_world)
    d = cheb.shape[0]
    bs = 64
    cheb_u = np.empty((d, bs))
    dcheb_u = np.empty((d, bs))
    cheb_v = np.empty((d, bs))
    dcheb_v = np.empty((d, bs))
    g = np.empty(bs)
    gd = np.empty(bs)
    f = np.empty(bs)
    fu = np.empty(bs)
    fv = np.empty(bs)
    f_block = np.empty(q1 - q0)
    grad_block = np.empty((q1 - q0, 2))
    nb_pair = np.empty((q1 - q0, 2), dtype=np.int64)
    if not use_cells:
        _nb_brute(xy, N, q0, q1, nb_pair)
    for s in range(q0, q1, bs):
        mm = min(bs, q1 - s)
        _block(
            gxy[q0:q1],
            ip_ox,
            ip_oy,
            ip_inv,
            cheb,
            s - q0,
            mm,
            f_block,
            grad_block,
            cheb_u,
            dcheb_u,
            cheb_v,
            dcheb_v,
            g,
            gd,
            f,
            fu,
            fv,
        )
    closest_rows = np.empty((q1 - q0, 6))
    closest_block(
        coef,
        tab_h,
        padded,
        spacing,
        g_origin,
        g_cell,
        g_n,
        g_start,
        g_runs,
        g_cert,
        gxy,
        q0,
        q1,
        closest_rows,
        np.empty((_TASK_ROWS, TASK_COLUMNS)),
    )
    sense = step_params[_P_SENSE]
    d_des = step_params[_P_DDES]
    sat = step_params[_P_SAT]
    radius = step_params[_P_RAD]
    ctol = step_params[_P_CTOL]
    stol = step_params[_P_STOL]
    rate_dt = step_params[_P_RATE_DT]
    params = AssemblyParams(center[0], center[1], fscale, d_des, sat, radius)
    weights = step_params[_P_W:]
    for q in range(q0, q1):
        b = q // N
        i = q - b * N
        x = xy[q, 0]
        y = xy[q, 1]
        # --- neighbours (neighbors.two_nearest)
        if use_cells:
            k0, k1 = _nb_cells(xy, q, b, N, meta, start, order, sorted_xy, sense)
        else:
            k0 = nb_pair[q - q0, 0]
            k1 = nb_pair[q - q0, 1]
        se_sum = 0.0
        se_cnt = 0
        ok_all = True
        for slot in range(2):
            k = k0 if slot == 0 else k1
            ex = exists0 if slot == 0 else exists1
            m = False
            rx = 0.0
            ry = 0.0
            dist = NO_NEIGHBOR_DISTANCE
            if k >= 0:
                rx = xy[b * N + k, 0] - x
                ry = xy[b * N + k, 1] - y
                dd = math.sqrt(rx * rx + ry * ry)
                if dd <= sense:
                    m = True
                    dist = dd
                else:
                    rx = 0.0
                    ry = 0.0
            nb_index[q, slot] = k if m else i
            nb_f[q, slot, 0] = rx
            nb_f[q, slot, 1] = ry
            nb_f[q, slot, 2] = dist
            flags[q, slot] = m
            if m:
                se_sum += abs(dist - d_des)
                se_cnt += 1
            if ex and not (abs(dist - d_des) <= stol):
                ok_all = False
        # --- F, grad F, closest point, tangent
        fq = f_block[q - q0]
        gx = grad_block[q - q0, 0]
        gy = grad_block[q - q0, 1]
        r = q - q0
        th_c = closest_rows[r, 0]
        cdist = closest_rows[r, 1]
        cpx = closest_rows[r, 2]
        cpy = closest_rows[r, 3]
        tx = closest_rows[r, 4]
        ty = closest_rows[r, 5]
        if framed:  # the shape frame's results in the world (FramedShape's formulas)
            fc = frame[b, 2]
            fs = frame[b, 3]
            sc = frame[b, 4]
            gx, gy = (fc * gx - fs * gy) * (1.0 / sc), (fs * gx + fc * gy) * (1.0 / sc)
            cdist = cdist * sc
            cpx, cpy = _to_world(frame, b, cpx, cpy)
            tx, ty = (fc * tx - fs * ty) * sc, (fs * tx + fc * ty) * sc
        # --- phase-2 target (FormationCore.step / _latch / _targets)
        was = latched_old[q]
        ph = mod_2pi(phase_old[q] + (rate_dt if was else 0.0))
        lat = was
        if not was and cdist <= ctol:
            ph = th_c
            lat = True
        if lat:
            tgx, tgy, _, _, _, _ = table_point(coef, tab_h, ph)
            if framed:
                tgx, tgy = _to_world(frame, b, tgx, tgy)
        else:
            tgx = cpx
            tgy = cpy
        latched_new[q] = lat
        flags[q, 2] = (cdist <= ctol) and ok_all
        geo[q, 0] = fq
        geo[q, 1] = gx
        geo[q, 2] = gy
        geo[q, 3] = th_c
        geo[q, 4] = cdist
        geo[q, 5] = cpx
        geo[q, 6] = cpy
        geo[q, 7] = tx
        geo[q, 8] = ty
        geo[q, 9] = tgx
        geo[q, 10] = tgy
        phase_new[q] = ph
        geo[q, 11] = se_sum / se_cnt if se_cnt > 0 else 0.0
        # --- observation and reward terms (core.robot, as on the reference path)
        robot = RobotView(
            x, y, heading_cs[q, 0], heading_cs[q, 1], control[q, 0], control[q, 1], fq, gx,
            gy, cpx, cpy, tx, ty, cdist, tgx, tgy, lat,
        )  # fmt: skip
        slot0 = NeighbourSlot(nb_f[q, 0, 0], nb_f[q, 0, 1], nb_f[q, 0, 2], flags[q, 0], exists0)
        slot1 = NeighbourSlot(nb_f[q, 1, 0], nb_f[q, 1, 1], nb_f[q, 1, 2], flags[q, 1], exists1)
        write_observation(obs, q, robot, slot0, slot1, params, low, high)
        aa0 = min(max(action[q, 0], -1.0), 1.0)
        aa1 = min(max(action[q, 1], -1.0), 1.0)
        t = reward_terms(robot, slot0, slot1, aa0, aa1, params)
        store_terms(terms, q, t)
        reward[q] = weighted_reward(t, weights)


@numba.njit(cache=True, inline="always")
def _to_world(frame, b, x, y):
    """Shape-frame point -> world: ``c + s·R(φ)·(x, y)`` (FramedShape.to_world)."""
    fc = frame[b, 2]
    fs = frame[b, 3]
    sc = frame[b, 4]
    return frame[b, 0] + (fc * x - fs * y) * sc, frame[b, 1] + (fs * x + fc * y) * sc


@numba.njit(cache=True)
def _to_frame(xy, frame, N, gxy, q0, q1):
    """World positions -> each swarm's shape frame, ``R(φ)ᵀ(x − c)/s`` (FramedShape's)."""
    for q in range(q0, q1):
        b = q // N
        dx = xy[q, 0] - frame[b, 0]
        dy = xy[q, 1] - frame[b, 1]
        fc = frame[b, 2]
        fs = frame[b, 3]
        sc = frame[b, 4]
        gxy[q, 0] = (fc * dx + fs * dy) / sc
        gxy[q, 1] = (fc * dy - fs * dx) / sc


@numba.njit(cache=True)
def _step_serial(
    pose_old,
    action,
    latched_old,
    phase_old,
    B,
    N,
    step_params,
    unicycle,
    exists0,
    exists1,
    coef,
    tab_h,
    padded,
    spacing,
    g_origin,
    g_cell,
    g_n,
    g_start,
    g_runs,
    g_cert,
    ip_ox,
    ip_oy,
    ip_inv,
    cheb,
    center,
    fscale,
    low,
    high,
    pose,
    control,
    geo,
    nb_index,
    nb_f,
    flags,
    obs,
    terms,
    reward,
    phase_new,
    latched_new,
    use_cells,
    means,
    all_in,
    frame,
    framed,
):
    M = B * N
    xy = np.empty((M, 2))
    heading_cs = np.empty((M, 2))
    _dynamics(pose_old, action, step_params, unicycle, pose, control, xy, heading_cs, 0, M)
    gxy = xy
    if framed:
        gxy = np.empty((M, 2))
        _to_frame(xy, frame, N, gxy, 0, M)
    if use_cells:
        meta, start, order, sorted_xy = _build_cells(xy, B, N, step_params[_P_SENSE])
    else:
        meta = np.empty((1, 6))
        start = np.empty(1, dtype=np.int64)
        order = np.empty(1, dtype=np.int64)
        sorted_xy = np.empty((1, 2))
    _robots(
        xy,
        heading_cs,
        pose,
        control,
        latched_old,
        phase_old,
        action,
        B,
        N,
        step_params,
        exists0,
        exists1,
        use_cells,
        meta,
        start,
        order,
        sorted_xy,
        coef,
        tab_h,
        padded,
        spacing,
        g_origin,
        g_cell,
        g_n,
        g_start,
        g_runs,
        g_cert,
        ip_ox,
        ip_oy,
        ip_inv,
        cheb,
        center,
        fscale,
        low,
        high,
        geo,
        nb_index,
        nb_f,
        flags,
        obs,
        terms,
        reward,
        phase_new,
        latched_new,
        0,
        M,
        gxy,
        frame,
        framed,
    )
    swarm_range(geo[:, 4], geo[:, 11], flags[:, 2], terms, reward, N, 0, B, means, all_in)


@numba.njit(cache=True, parallel=True)
def _step_parallel(
    pose_old,
    action,
    latched_old,
    phase_old,
    B,
    N,
    step_params,
    unicycle,
    exists0,
    exists1,
    coef,
    tab_h,
    padded,
    spacing,
    g_origin,
    g_cell,
    g_n,
    g_start,
    g_runs,
    g_cert,
    ip_ox,
    ip_oy,
    ip_inv,
    cheb,
    center,
    fscale,
    low,
    high,
    pose,
    control,
    geo,
    nb_index,
    nb_f,
    flags,
    obs,
    terms,
    reward,
    phase_new,
    latched_new,
    use_cells,
    means,
    all_in,
    nchunks,
    frame,
    framed,
):
    M = B * N
    xy = np.empty((M, 2))
    heading_cs = np.empty((M, 2))
    gxy = np.empty((M, 2)) if framed else xy
    per = (M + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        q0 = ch * per
        q1 = min(M, q0 + per)
        if q0 < q1:
            _dynamics(
                pose_old, action, step_params, unicycle, pose, control, xy, heading_cs, q0, q1
            )
            if framed:
                _to_frame(xy, frame, N, gxy, q0, q1)
    if use_cells:
        meta, start, order, sorted_xy = _build_cells(xy, B, N, step_params[_P_SENSE])
    else:
        meta = np.empty((1, 6))
        start = np.empty(1, dtype=np.int64)
        order = np.empty(1, dtype=np.int64)
        sorted_xy = np.empty((1, 2))
    for ch in numba.prange(nchunks):
        q0 = ch * per
        q1 = min(M, q0 + per)
        if q0 < q1:
            _robots(
                xy,
                heading_cs,
                pose,
                control,
                latched_old,
                phase_old,
                action,
                B,
                N,
                step_params,
                exists0,
                exists1,
                use_cells,
                meta,
                start,
                order,
                sorted_xy,
                coef,
                tab_h,
                padded,
                spacing,
                g_origin,
                g_cell,
                g_n,
                g_start,
                g_runs,
                g_cert,
                ip_ox,
                ip_oy,
                ip_inv,
                cheb,
                center,
                fscale,
                low,
                high,
                geo,
                nb_index,
                nb_f,
                flags,
                obs,
                terms,
                reward,
                phase_new,
                latched_new,
                q0,
                q1,
                gxy,
                frame,
                framed,
            )
    per_swarm = (B + nchunks - 1) // nchunks
    for ch in numba.prange(nchunks):
        b0 = ch * per_swarm
        b1 = min(B, b0 + per_swarm)
        if b0 < b1:
            swarm_range(geo[:, 4], geo[:, 11], flags[:, 2], terms, reward, N, b0, b1, means, all_in)


def _new_outputs(B: int, N: int, D: int) -> FusedOutputs:
    """One set of the kernel's output arrays (see :class:`FusedOutputs`)."""
    return FusedOutputs(
        pose=np.empty((B, N, 3)), control=np.empty((B, N, 2)),
        geometry=np.empty((B, N, _NGEO)), nb_index=np.empty((B, N, 2), dtype=np.int64),
        nb_features=np.empty((B, N, 2, 3)), flags=np.empty((B, N, _NFLAGS), dtype=np.bool_),
        obs=np.empty((B, N, D), dtype=np.float32), terms=np.empty((5, B, N)),
        reward=np.empty((B, N)), phase=np.empty((B, N)),
        latched=np.empty((B, N), dtype=np.bool_), swarm_means=np.empty((B, 5 + 4)),
        all_in=np.empty(B, dtype=np.bool_),
    )  # fmt: skip


def _refcount_when_unused() -> int:
    """``sys.getrefcount`` of an array held only by a tuple, as :func:`_outputs` reads it."""
    held = (np.empty(0),)
    return max(sys.getrefcount(a) for a in held)


_UNUSED = _refcount_when_unused()
#: output sets a core keeps for reuse (the last step's is always in use)
OUTPUT_POOL_SIZE: int = 3


def _outputs(core: Any, B: int, N: int, D: int) -> FusedOutputs:
    """A set of output arrays that nothing outside the pool references.

    Why a pool: a new set is 7.7 MB at (4096, 5), and fresh memory from the allocator
    (returned to the system and faulted in again, or cold in the caches) made the kernel
    up to 25 % slower than with reused buffers. A set is reused only when no array, view
    or info dict of an earlier step still refers to it (its reference counts are those of
    the pool alone), so no returned array ever shares memory with one that is still alive.
    """
    pool = core._output_pool
    for outs in pool:
        # a view counts on the array that owns the memory: pooled arrays always own theirs
        # (unpickled arrays may be views of a buffer, so pickling drops the pool)
        if max(sys.getrefcount(a) for a in outs) == _UNUSED:
            return outs
    outs = _new_outputs(B, N, D)
    if len(pool) < OUTPUT_POOL_SIZE:
        pool.append(outs)
    return outs


_NO_FRAME = np.zeros((1, 5))


def fused_step(
    core: Any, action: NDArray[np.float64], static: tuple, frame: NDArray[np.float64] | None = None
) -> FusedOutputs:
    """One step of every robot; returns its :class:`FusedOutputs`, none of which shares
    memory with an array of an earlier step that is still referenced.

    ``static`` holds the per-core constants prepared once (:meth:`FormationCore._fast_static`).
    ``frame`` ``(B, 5)``, each swarm's target frame at the step's end as (cx, cy, cos φ,
    sin φ, s), maps the geometry into the shape frame and back (a moving target; every
    swarm's target is then the same shape); ``None`` for a target at rest.
    """
    B, N = core.B, core.N
    M = B * N
    outs = _outputs(core, B, N, static[-1].shape[0])
    pose, control, geo, nb_index, nb_f, flags, obs, terms, reward, phase, latched = outs[:11]
    means, all_in = outs.swarm_means, outs.all_in
    act = np.ascontiguousarray(action, dtype=np.float64).reshape(M, 2)
    nthreads = numba.get_num_threads()
    parallel = M >= PARALLEL_MIN_ROBOTS and nthreads > 1
    nchunks = max(1, min(4 * nthreads, M // 256)) if parallel else 1
    # the brute force's SIMD lanes are the swarms of one chunk
    use_cells = uses_cell_list(-(-B // nchunks), N)
    args = (
        np.ascontiguousarray(core.pose).reshape(M, 3),
        act,
        np.ascontiguousarray(core.latched).reshape(M),
        np.ascontiguousarray(core.phase).reshape(M),
        B,
        N,
        *static,
        pose.reshape(M, 3),
        control.reshape(M, 2),
        geo.reshape(M, _NGEO),
        nb_index.reshape(M, 2),
        nb_f.reshape(M, 2, 3),
        flags.reshape(M, _NFLAGS),
        obs.reshape(M, -1),
        terms.reshape(5, M),
        reward.reshape(M),
        phase.reshape(M),
        latched.reshape(M),
        use_cells,
        means,
        all_in,
    )
    framed = frame is not None
    fr = np.ascontiguousarray(frame, dtype=np.float64) if framed else _NO_FRAME
    if parallel:
        with parallel_section():  # workqueue layer: one launch at a time
            _step_parallel(*args, nchunks, fr, framed)
    else:
        _step_serial(*args, fr, framed)
    return outs
