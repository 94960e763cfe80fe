"""The fused numba step of :class:`formation_env.core.FormationCore` (the fast path).

Why: the numpy step costs ~40 array operations (≈ 2 µs each) per call whatever the size,
plus three full EFD evaluations and a 256-sample closest-point pass per robot. This module
does one step of every robot in one compiled pass over the robots: exact unicycle / point
dynamics, the two nearest neighbours, F and ∇F, the closest curve point, the phase-2
target, the observation, the reward terms and the per-robot infos.

Every per-robot result depends on that robot's inputs (and its own swarm) only: nothing is
vectorised across robots with reassociated arithmetic, so swarm b of a batch equals a
single swarm bit for bit. The per-robot formulas are compiled in from where they are
written once: the motion from :mod:`formation_env.dynamics`, the neighbour search from
:mod:`formation_env.neighbor_search`, F and ∇F from :mod:`formation_env.shapes.kernels`,
the latch, observation and reward terms from :mod:`formation_env.core.robot`;
``tests/test_performance_equivalence.py`` checks this module against the reference path
of the core to 1e-9.

Two algorithmic changes, both exact:

* Closest point (:mod:`formation_env.core.closest`): a certified Taylor table of the curve,
  a grid of candidate sample runs over the arena (the reference's candidates and tests),
  and *certified* cells where one Newton step from a second-order start is provably the
  global minimum, to a bound checked per robot. Points outside the grid take the full
  pass.
* Neighbours (:mod:`formation_env.neighbor_search`): brute force in SIMD over swarms, or
  a cell list for a few large swarms (:func:`uses_cell_list`); ties go to the lower index.
"""

from __future__ import annotations

import math
import sys
from typing import Any, NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from formation_env._jit import njit_variant
from formation_env._parallel_guard import parallel_section
from formation_env.core.closest import (
    TASK_COLUMNS,
    CurveTable,
    RunGrid,
    closest_block,
    table_point,
)
from formation_env.core.reductions import RobotResults, SwarmMeans, swarm_range
from formation_env.core.robot import (
    REWARD_TERM_COUNT,
    AssemblyParams,
    NeighbourSlot,
    RobotView,
    advance_phase,
    reward_terms,
    store_terms,
    weighted_reward,
    write_observation,
)
from formation_env.core.shape_bank import TASK_ROWS
from formation_env.dynamics import (
    clip_unicycle,
    point_update,
    scale_point_velocity,
    unicycle_update,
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
from formation_env.shapes.arclength import ArcTable, arc_at
from formation_env.shapes.kernels import IPTables, ip_chunk_into, new_ip_scratch

__all__ = [
    "BATCHED_BRUTE_MAX_N",
    "BATCHED_BRUTE_MIN_SWARMS",
    "CELL_LIST_MIN_N",
    "PARALLEL_MIN_ROBOTS",
    "fused_reset",
    "fused_step",
    "merge_rows",
    "zero_outputs",
    "FusedOutputs",
    "FusedStatic",
    "StepLayout",
    "StepParams",
    "StepState",
    "StepWork",
    "FLAG_IN_FORMATION",
    "FLAG_SLOT0",
    "FLAG_SLOT1",
    "GEO_COLUMNS",
    "GeometryViews",
    "geometry_views",
    "OUTPUT_POOL_SIZE",
    "shape_views",
    "uses_cell_list",
]

#: below this many robots in total the serial kernel runs (thread start-up dominates)
PARALLEL_MIN_ROBOTS: int = 2048


#: columns of the float64 geometry buffer ``geometry (M, len)`` the kernel fills (the phase
#: and the latch go to arrays of their own: the next step reads them, contiguous)
GEO_COLUMNS: dict[str, int] = {
    "F": 0, "Gx": 1, "Gy": 2, "theta": 3, "dist": 4, "cpx": 5, "cpy": 6, "tx": 7, "ty": 8,
    "tgx": 9, "tgy": 10, "spring_error": 11, "arc": 12,
}  # fmt: skip
_NGEO = 13
_GEO_F, _GEO_GX, _GEO_GY = GEO_COLUMNS["F"], GEO_COLUMNS["Gx"], GEO_COLUMNS["Gy"]
_GEO_THETA, _GEO_DIST = GEO_COLUMNS["theta"], GEO_COLUMNS["dist"]
_GEO_CPX, _GEO_CPY = GEO_COLUMNS["cpx"], GEO_COLUMNS["cpy"]
_GEO_TX, _GEO_TY = GEO_COLUMNS["tx"], GEO_COLUMNS["ty"]
_GEO_TGX, _GEO_TGY = GEO_COLUMNS["tgx"], GEO_COLUMNS["tgy"]
_GEO_SPRING = GEO_COLUMNS["spring_error"]
_GEO_ARC = GEO_COLUMNS["arc"]
#: columns of ``flags``
FLAG_SLOT0, FLAG_SLOT1, FLAG_IN_FORMATION = 0, 1, 2


class GeometryViews(NamedTuple):
    """Named views of a step's geometry buffer ``(B, N, len(GEO_COLUMNS))`` (no copies):
    ``F (B, N)``, ``G (B, N, 2)`` ∇F, ``theta`` and ``distance`` of the closest curve
    point, ``curve_point`` and ``tangent`` ``(B, N, 2)`` there, the tracking ``target``
    ``(B, N, 2)``, each robot's mean ``spring_error (B, N)`` and the ``arc`` length
    ``(B, N)`` of its closest curve point along the curve, from θ = 0 (world units)."""

    F: NDArray[np.float64]
    G: NDArray[np.float64]
    theta: NDArray[np.float64]
    distance: NDArray[np.float64]
    curve_point: NDArray[np.float64]
    tangent: NDArray[np.float64]
    target: NDArray[np.float64]
    spring_error: NDArray[np.float64]
    arc: NDArray[np.float64]


def geometry_views(geometry: NDArray[np.float64]) -> GeometryViews:
    """The :class:`GeometryViews` of a geometry buffer, by :data:`GEO_COLUMNS`."""
    return GeometryViews(
        F=geometry[..., _GEO_F],
        G=geometry[..., _GEO_GX : _GEO_GY + 1],
        theta=geometry[..., _GEO_THETA],
        distance=geometry[..., _GEO_DIST],
        curve_point=geometry[..., _GEO_CPX : _GEO_CPY + 1],
        tangent=geometry[..., _GEO_TX : _GEO_TY + 1],
        target=geometry[..., _GEO_TGX : _GEO_TGY + 1],
        spring_error=geometry[..., _GEO_SPRING],
        arc=geometry[..., _GEO_ARC],
    )


#: columns of the bool buffer ``flags (M, 3)``: the two neighbour masks, in formation
_NFLAGS = 3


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
        obs: ``(B, N, D)`` float32; terms: ``(K, B, N)`` (K = ``REWARD_TERM_COUNT``);
        reward: ``(B, N)``.
        phase: ``(B, N)``; latched: ``(B, N)`` bool.
        swarm_means: ``(B, K + 4)`` per-swarm means; all_in: ``(B,)`` every robot in formation.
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


class StepParams(NamedTuple):
    """The constants of a core's fused step, from its task config (built once by
    :meth:`FormationCore._fused_constants`; the reference path reads the same config fields;
    each swarm's shape is in the :class:`~formation_env.core.shape_bank.ShapeBank`).

    Attributes:
        dt: control period; v_max, w_max: the actuator limits.
        action_scale_0, action_scale_1: action → command (``TaskConfig.action_scale``).
        arena_half_size: positions are clipped to ``[−h, h]²``.
        phase_advance: ``tracking_rate · dt``, the phase step of a latched robot.
        curve_tolerance: a robot this close to the curve latches and may be in formation.
        d_des, spring_saturation, robot_radius: as in
            :class:`~formation_env.core.robot.AssemblyParams`.
        sensing_radius: neighbours beyond it are not sensed.
        spring_tolerance: an existing link within ``|d − d_des| ≤`` this is in formation.
        unicycle: the robot model (else point robots).
        slot0_exists, slot1_exists: whether neighbour slot 0 / 1 exists at this N.
        arc_length: compute each robot's arc position (a task with a spacing; else 0).
        weights: ``(K,)`` reward weights in ``rewards.TERM_NAMES`` order.
        obs_low, obs_high: ``(D,)`` float32 observation bounds.
    """

    dt: float
    v_max: float
    w_max: float
    action_scale_0: float
    action_scale_1: float
    arena_half_size: float
    phase_advance: float
    curve_tolerance: float
    d_des: float
    spring_saturation: float
    robot_radius: float
    sensing_radius: float
    spring_tolerance: float
    unicycle: bool
    slot0_exists: bool
    slot1_exists: bool
    arc_length: bool
    weights: NDArray[np.float64]
    obs_low: NDArray[np.float32]
    obs_high: NDArray[np.float32]


class FusedStatic(NamedTuple):
    """Everything the fused step reads besides the state: the step's parameters, the
    typed list of the batch's shape entries (:attr:`ShapeBank.entries
    <formation_env.core.shape_bank.ShapeBank>`), and the two as the kernel receives them
    (``fields``: the parameters as a plain tuple, see :func:`fused_step`). Build it with
    :meth:`of`."""

    params: StepParams
    bank: Any
    fields: tuple

    @classmethod
    def of(cls, params: StepParams, bank: Any) -> FusedStatic:
        """The static part of a core's step, with its plain-tuple fields."""
        return cls(params, bank, (tuple(params), bank))


class StepState(NamedTuple):
    """The inputs of one step, flattened to M = B·N robots (robot q = b·N + i).

    Attributes:
        pose: ``(M, 3)``; action: ``(M, 2)``; latched: ``(M,)`` bool; phase: ``(M,)``.
        frame: ``(B, 5)`` each swarm's target frame at the step's end as (cx, cy, cos φ,
            sin φ, s), read only when :attr:`StepLayout.framed`.
        shape_slot: ``(B,)`` int64, each swarm's entry in the shape bank.
        obs_center: ``(B, 2)`` each swarm's origin of the observed position (the centre of
            the shape it was reset on).
    """

    pose: NDArray[np.float64]
    action: NDArray[np.float64]
    latched: NDArray[np.bool_]
    phase: NDArray[np.float64]
    frame: NDArray[np.float64]
    shape_slot: NDArray[np.int64]
    obs_center: NDArray[np.float64]


class StepLayout(NamedTuple):
    """How a step is laid out: B swarms of N robots, in ``nchunks`` contiguous ranges of
    robots (one per thread task; 1 for the serial kernel); ``use_cells``: neighbours by
    the cell list (else brute force); ``framed``: a moving target (geometry in the shape
    frame, see :func:`_to_frame`); ``resetting``: the state of a reset, not a step (the
    robots stay where they are, with zero controls: :func:`fused_reset`)."""

    num_swarms: int
    num_robots: int
    nchunks: int
    use_cells: bool
    framed: bool
    resetting: bool


class StepWork(NamedTuple):
    """The step's intermediate arrays, shared by every range of robots.

    Attributes:
        xy: ``(M, 2)`` positions after the dynamics; heading_cs: ``(M, 2)`` cos and sin of
            the new heading; geometry_xy: ``(M, 2)`` where the geometry is computed (``xy``
            itself, or each robot in its swarm's shape frame).
        cell_meta, cell_start, cell_order, cell_xy: the cell list (:func:`_build_cells`),
            placeholders when neighbours are found by brute force.
    """

    xy: NDArray[np.float64]
    heading_cs: NDArray[np.float64]
    geometry_xy: NDArray[np.float64]
    cell_meta: NDArray[np.float64]
    cell_start: NDArray[np.int64]
    cell_order: NDArray[np.int64]
    cell_xy: NDArray[np.float64]


@numba.njit(cache=True)
def _dynamics(state, params, work, out, layout, q0, q1):
    # Robots [q0, q1): out.pose and out.control, work.xy and work.heading_cs (the cos and
    # sin of the new heading, for the observation), by the per-robot formulas of
    # formation_env.dynamics (which its array functions run too)
    dt = params.dt
    vmax = params.v_max
    wmax = params.w_max
    lim = params.arena_half_size
    scale0 = params.action_scale_0
    scale1 = params.action_scale_1
    unicycle = params.unicycle
    # (arrays read from the tuples once, outside the loop: each read of a tuple's array
    # is a reference-count increment and decrement)
    pose = state.pose
    action = state.action
    out_pose = out.pose
    control = out.control
    heading_cs = work.heading_cs
    xy = work.xy
    if layout.resetting:  # the spawned pose, at rest
        for q in range(q0, q1):
            for c in range(3):
                out_pose[q, c] = pose[q, c]
            heading_cs[q, 0] = math.cos(pose[q, 2]) if unicycle else 1.0
            heading_cs[q, 1] = math.sin(pose[q, 2]) if unicycle else 0.0
            control[q, 0] = 0.0
            control[q, 1] = 0.0
            xy[q, 0] = pose[q, 0]
            xy[q, 1] = pose[q, 1]
        return
    for q in range(q0, q1):
        a0 = min(max(action[q, 0], -1.0), 1.0)
        a1 = min(max(action[q, 1], -1.0), 1.0)
        u0 = a0 * scale0
        u1 = a1 * scale1
        if unicycle:
            v, w = clip_unicycle(u0, u1, vmax, wmax)
            moved = unicycle_update(pose[q, 0], pose[q, 1], pose[q, 2], v, w, dt)
            x = moved.x
            yy = moved.y
            out_pose[q, 2] = moved.theta
            heading_cs[q, 0] = moved.cos_theta
            heading_cs[q, 1] = moved.sin_theta
            control[q, 0] = a0
            control[q, 1] = a1
        else:
            vx, vy = scale_point_velocity(u0, u1, vmax)
            x, yy = point_update(pose[q, 0], pose[q, 1], vx, vy, dt)
            out_pose[q, 2] = 0.0
            heading_cs[q, 0] = 1.0
            heading_cs[q, 1] = 0.0
            control[q, 0] = vx / vmax
            control[q, 1] = vy / vmax
        x = min(max(x, -lim), lim)
        yy = min(max(yy, -lim), lim)
        out_pose[q, 0] = x
        out_pose[q, 1] = yy
        xy[q, 0] = x
        xy[q, 1] = yy


@numba.njit(cache=True)
def shape_views(entry):
    """The named tables of one shape-bank entry (:func:`~formation_env.core.shape_bank.
    shape_entry`): ``(IPTables, CurveTable, RunGrid, ArcTable, (shape size,))``."""
    return (
        IPTables(*entry[0]),
        CurveTable(*entry[1]),
        RunGrid(*entry[2]),
        ArcTable(*entry[3]),
        entry[4],
    )


@numba.njit(cache=True)
def _robots(state, params, bank, work, out, layout, q0, q1):
    # One contiguous range of robots [q0, q1), after the dynamics of every robot, in runs
    # of consecutive swarms on one shape (bank[state.shape_slot[b]]). The geometry is
    # computed at work.geometry_xy: the positions themselves, or with a moving target
    # (layout.framed) the positions in each swarm's shape frame, state.frame[b] =
    # (cx, cy, cos φ, sin φ, s); the geometry is then mapped back to the world (_to_world)
    N = layout.num_robots
    use_cells = layout.use_cells
    framed = layout.framed
    frame = state.frame
    shape_slot = state.shape_slot
    obs_center = state.obs_center
    xy = work.xy
    gxy = work.geometry_xy
    geometry = out.geometry
    nb_features = out.nb_features
    flags = out.flags
    nb_index = out.nb_index
    control = out.control
    obs = out.obs
    terms = out.terms
    reward = out.reward
    phase_new = out.phase
    latched_new = out.latched
    phase_old = state.phase
    latched_old = state.latched
    action = state.action
    heading_cs = work.heading_cs
    weights = params.weights
    obs_low = params.obs_low
    obs_high = params.obs_high
    phase_advance = params.phase_advance
    cell_meta = work.cell_meta
    cell_start = work.cell_start
    cell_order = work.cell_order
    cell_xy = work.cell_xy
    nb_pair = np.empty((q1 - q0, 2), dtype=np.int64)
    if not use_cells:
        _nb_brute(xy, N, q0, q1, nb_pair)
    tasks = np.empty((TASK_ROWS, TASK_COLUMNS))
    f_block = np.empty(q1 - q0)
    grad_block = np.empty((q1 - q0, 2))
    closest_all = np.empty((q1 - q0, 6))
    scratch = new_ip_scratch(1)
    sense = params.sensing_radius
    d_des = params.d_des
    ctol = params.curve_tolerance
    stol = params.spring_tolerance
    exists0 = params.slot0_exists
    exists1 = params.slot1_exists
    with_arc = params.arc_length
    s0 = q0
    while s0 < q1:
        # --- the run [s0, s1) of swarms on one shape: F, grad F and the closest point
        slot = shape_slot[s0 // N]
        b1 = s0 // N + 1
        while b1 * N < q1 and shape_slot[b1] == slot:
            b1 += 1
        s1 = min(q1, b1 * N)
        ip, table, grid, arc, look = shape_views(bank[slot])
        if scratch.cheb_u.shape[0] != ip.cheb.shape[0]:
            scratch = new_ip_scratch(ip.cheb.shape[0])
        ip_chunk_into(gxy[q0:q1], ip, s0 - q0, s1 - q0, f_block, grad_block, scratch)
        closest_rows = closest_all[s0 - q0 :]
        closest_block(table, grid, gxy, s0, s1, closest_rows, tasks)
        coef = table.coef
        tab_h = table.h
        arc_s = arc.s
        arc_speed = arc.speed
        arc_step = arc.step
        perimeter = arc.perimeter
        size = look[0]
        for q in range(s0, s1):
            b = q // N
            i = q - b * N
            x = xy[q, 0]
            y = xy[q, 1]
            assembly = AssemblyParams(
                obs_center[b, 0], obs_center[b, 1], size, d_des, params.spring_saturation,
                params.robot_radius,
            )  # fmt: skip
            # --- neighbours (neighbors.two_nearest)
            if use_cells:
                k0, k1 = _nb_cells(xy, q, b, N, cell_meta, cell_start, cell_order, cell_xy, sense)
            else:
                k0 = nb_pair[q - q0, 0]
                k1 = nb_pair[q - q0, 1]
            se_sum = 0.0
            se_cnt = 0
            ok_all = True
            # each slot as the range sensor reports it: neighbor_search.sensed_slot's
            # formula, written out here because calling it slows this loop
            # (docs/performance.md)
            for slot_k in range(2):
                k = k0 if slot_k == 0 else k1
                ex = exists0 if slot_k == 0 else exists1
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
                nb_index[q, slot_k] = k if m else i
                nb_features[q, slot_k, 0] = rx
                nb_features[q, slot_k, 1] = ry
                nb_features[q, slot_k, 2] = dist
                flags[q, slot_k] = m
                if m:
                    se_sum += abs(dist - d_des)
                    se_cnt += 1
                if ex and not (abs(dist - d_des) <= stol):
                    ok_all = False
            # --- F, grad F, closest point, tangent, arc length
            r = q - s0
            fq = f_block[q - q0]
            gx = grad_block[q - q0, 0]
            gy = grad_block[q - q0, 1]
            th_c = closest_rows[r, 0]
            cdist = closest_rows[r, 1]
            cpx = closest_rows[r, 2]
            cpy = closest_rows[r, 3]
            tx = closest_rows[r, 4]
            ty = closest_rows[r, 5]
            s_arc = arc_at(th_c, arc_s, arc_speed, arc_step, perimeter) if with_arc else 0.0
            if framed:  # the shape frame's results in the world (FramedShape's formulas)
                fc = frame[b, 2]
                fs = frame[b, 3]
                sc = frame[b, 4]
                gx, gy = (fc * gx - fs * gy) * (1.0 / sc), (fs * gx + fc * gy) * (1.0 / sc)
                cdist = cdist * sc
                cpx, cpy = _to_world(frame, b, cpx, cpy)
                tx, ty = (fc * tx - fs * ty) * sc, (fs * tx + fc * ty) * sc
                s_arc = s_arc * sc
            # --- phase-2 target (FormationCore.step / _latch / _targets)
            ph, lat = advance_phase(latched_old[q], phase_old[q], phase_advance, cdist, ctol, th_c)
            if lat:
                tgx, tgy, _, _, _, _ = table_point(coef, tab_h, ph)
                if framed:
                    tgx, tgy = _to_world(frame, b, tgx, tgy)
            else:
                tgx = cpx
                tgy = cpy
            latched_new[q] = lat
            flags[q, FLAG_IN_FORMATION] = (cdist <= ctol) and ok_all
            geometry[q, _GEO_F] = fq
            geometry[q, _GEO_GX] = gx
            geometry[q, _GEO_GY] = gy
            geometry[q, _GEO_THETA] = th_c
            geometry[q, _GEO_DIST] = cdist
            geometry[q, _GEO_CPX] = cpx
            geometry[q, _GEO_CPY] = cpy
            geometry[q, _GEO_TX] = tx
            geometry[q, _GEO_TY] = ty
            geometry[q, _GEO_TGX] = tgx
            geometry[q, _GEO_TGY] = tgy
            geometry[q, _GEO_ARC] = s_arc
            phase_new[q] = ph
            geometry[q, _GEO_SPRING] = se_sum / se_cnt if se_cnt > 0 else 0.0
            # --- observation and reward terms (core.robot, as on the reference path)
            robot = RobotView(
                x, y, heading_cs[q, 0], heading_cs[q, 1], control[q, 0], control[q, 1], fq,
                gx, gy, cpx, cpy, tx, ty, cdist, tgx, tgy, lat,
            )  # fmt: skip
            slot0 = NeighbourSlot(
                nb_features[q, 0, 0], nb_features[q, 0, 1], nb_features[q, 0, 2],
                flags[q, FLAG_SLOT0], exists0,
            )  # fmt: skip
            slot1 = NeighbourSlot(
                nb_features[q, 1, 0], nb_features[q, 1, 1], nb_features[q, 1, 2],
                flags[q, FLAG_SLOT1], exists1,
            )  # fmt: skip
            write_observation(obs, q, robot, slot0, slot1, assembly, obs_low, obs_high)
            aa0 = min(max(action[q, 0], -1.0), 1.0)
            aa1 = min(max(action[q, 1], -1.0), 1.0)
            t = reward_terms(robot, slot0, slot1, aa0, aa1, assembly)
            store_terms(terms, q, t)
            reward[q] = weighted_reward(t, weights)
        s0 = s1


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


def _step_kernel(threaded: bool) -> Any:
    """The body of the fused step, for the threaded or the serial kernel (``threaded`` is
    a constant of the compiled code)."""

    def _step(state_fields, params_fields, bank, out_fields, layout_fields):
        """One step of every robot: ``_step(state, params, bank, out, layout)`` with a
        :class:`StepState`, :class:`StepParams`, the typed list of shape entries
        (:mod:`formation_env.core.shape_bank`), :class:`FusedOutputs` (arrays flattened to
        M = B·N robots, filled here) and :class:`StepLayout`, each named tuple passed as the
        plain tuple of its fields and named again here. Why plain tuples: numba's
        dispatcher types a named tuple field by field in Python, about 5 µs per step for
        these, and a plain tuple in C.

        Compiled twice from this one body: the threaded kernel, and the serial one, where
        ``prange`` is ``range`` and ``nchunks`` is the constant 1 (so that the compiler sees
        the one range [0, M); a run-time 1 costs about 5 % at (4096, 5)). Each range of
        robots depends only on its own robots' inputs, so both give the same bits."""
        state = StepState(*state_fields)
        params = StepParams(*params_fields)
        out = FusedOutputs(*out_fields)
        layout = StepLayout(*layout_fields)
        B = layout.num_swarms
        N = layout.num_robots
        nchunks = layout.nchunks if threaded else 1
        M = B * N
        xy = np.empty((M, 2))
        heading_cs = np.empty((M, 2))
        gxy = np.empty((M, 2)) if layout.framed else xy
        per = (M + nchunks - 1) // nchunks
        # (each tuple the threaded loops read is built by one call: numba's parfor lowering
        # finds a named tuple's class from its single definition)
        no_meta = np.empty((1, 6))  # cell-list placeholders (brute force, or not built yet)
        no_start = np.empty(1, dtype=np.int64)
        no_order = np.empty(1, dtype=np.int64)
        no_xy = np.empty((1, 2))
        moved = StepWork(xy, heading_cs, gxy, no_meta, no_start, no_order, no_xy)
        for ch in numba.prange(nchunks):
            q0 = ch * per
            q1 = min(M, q0 + per)
            if q0 < q1:
                _dynamics(state, params, moved, out, layout, q0, q1)
                if layout.framed:
                    _to_frame(xy, state.frame, N, gxy, q0, q1)
        if layout.use_cells:
            meta, start, order, sorted_xy = _build_cells(xy, B, N, params.sensing_radius)
        else:
            meta, start, order, sorted_xy = no_meta, no_start, no_order, no_xy
        work = StepWork(xy, heading_cs, gxy, meta, start, order, sorted_xy)
        for ch in numba.prange(nchunks):
            q0 = ch * per
            q1 = min(M, q0 + per)
            if q0 < q1:
                _robots(state, params, bank, work, out, layout, q0, q1)
        per_swarm = (B + nchunks - 1) // nchunks
        robots = RobotResults(
            out.geometry[:, _GEO_DIST], out.geometry[:, _GEO_SPRING],
            out.flags[:, FLAG_IN_FORMATION], out.terms, out.reward,
        )  # fmt: skip
        means = SwarmMeans(out.swarm_means, out.all_in)
        for ch in numba.prange(nchunks):
            b0 = ch * per_swarm
            b1 = min(B, b0 + per_swarm)
            if b0 < b1:
                swarm_range(robots, N, b0, b1, means)

    return _step


_step_serial = njit_variant(_step_kernel(False), parallel=False)
_step_parallel = njit_variant(_step_kernel(True), parallel=True)


def _new_outputs(B: int, N: int, D: int) -> FusedOutputs:
    """One set of the kernel's output arrays (see :class:`FusedOutputs`)."""
    return FusedOutputs(
        pose=np.empty((B, N, 3)), control=np.empty((B, N, 2)),
        geometry=np.empty((B, N, _NGEO)), nb_index=np.empty((B, N, 2), dtype=np.int64),
        nb_features=np.empty((B, N, 2, 3)), flags=np.empty((B, N, _NFLAGS), dtype=np.bool_),
        obs=np.empty((B, N, D), dtype=np.float32), terms=np.empty((REWARD_TERM_COUNT, B, N)),
        reward=np.empty((B, N)), phase=np.empty((B, N)),
        latched=np.empty((B, N), dtype=np.bool_), swarm_means=np.empty((B, REWARD_TERM_COUNT + 4)),
        all_in=np.empty(B, dtype=np.bool_),
    )  # fmt: skip


def zero_outputs(B: int, N: int, D: int) -> FusedOutputs:
    """A set of output arrays, all zero (the rows of swarms not reset yet)."""
    return FusedOutputs(*(np.zeros_like(a) for a in _new_outputs(B, N, D)))


def merge_rows(base: FusedOutputs, rows: FusedOutputs, index: NDArray[np.int64]) -> FusedOutputs:
    """``base`` with the swarms ``index`` replaced by ``rows`` (outputs of ``len(index)``
    swarms), in new arrays: a reset of some swarms keeps the others' last results."""
    merged = []
    for name, old, new in zip(FusedOutputs._fields, base, rows):
        out = old.copy()
        if name == "terms":  # (K, B, N)
            out[:, index] = new
        else:
            out[index] = new
        merged.append(out)
    return FusedOutputs(*merged)


def _refcount_when_unused() -> int:
    """``sys.getrefcount`` of a pooled array that nothing outside the pool references: held
    by its set and by the set's flat fields (itself or a view of it), as :func:`_outputs`
    reads it."""
    held = (np.empty((1, 1)),)
    flat = (held[0].reshape(1),)  # noqa: F841 (the view holds a reference)
    return max(sys.getrefcount(a) for a in held)


_UNUSED = _refcount_when_unused()
#: output sets a core keeps for reuse (the last step's is always in use)
OUTPUT_POOL_SIZE: int = 3


def _flat_fields(outs: FusedOutputs, M: int) -> tuple:
    """The fields of ``outs`` as the kernel reads them: views flattened to M = B·N robots."""
    return tuple(outs._replace(
        pose=outs.pose.reshape(M, 3), control=outs.control.reshape(M, 2),
        geometry=outs.geometry.reshape(M, _NGEO), nb_index=outs.nb_index.reshape(M, 2),
        nb_features=outs.nb_features.reshape(M, 2, 3),
        flags=outs.flags.reshape(M, _NFLAGS), obs=outs.obs.reshape(M, -1),
        terms=outs.terms.reshape(outs.terms.shape[0], M), reward=outs.reward.reshape(M),
        phase=outs.phase.reshape(M), latched=outs.latched.reshape(M),
    ))  # fmt: skip


def _outputs(core: Any, B: int, N: int, D: int) -> tuple[FusedOutputs, tuple]:
    """A set of output arrays that nothing outside the pool references, and its flat
    fields (:func:`_flat_fields`, made once per set).

    Why a pool: a new set is 7.7 MB at (4096, 5), and fresh memory from the allocator
    (returned to the system and faulted in again, or cold in the caches) made the kernel
    up to 25 % slower than with reused buffers. A set is reused only when no array, view
    or info dict of an earlier step still refers to it (its reference counts are those of
    the pool alone), so no returned array ever shares memory with one that is still alive.
    """
    pool = core._output_pool
    for outs, flat in pool:
        # a view counts on the array that owns the memory: pooled arrays always own theirs
        # (unpickled arrays may be views of a buffer, so pickling drops the pool)
        if max(sys.getrefcount(a) for a in outs) == _UNUSED:
            return outs, flat
    outs = _new_outputs(B, N, D)
    flat = _flat_fields(outs, B * N)
    if len(pool) < OUTPUT_POOL_SIZE:
        pool.append((outs, flat))
    return outs, flat


_NO_FRAME = np.zeros((1, 5))


def _frame_array(frame: NDArray[np.float64] | None) -> NDArray[np.float64]:
    return _NO_FRAME if frame is None else np.ascontiguousarray(frame, dtype=np.float64)


_LAYOUTS: dict[tuple[int, int, int, bool, bool], tuple[bool, tuple]] = {}


def _layout(B: int, N: int, framed: bool, resetting: bool) -> tuple[bool, tuple]:
    """Whether the threaded kernel runs, and the :class:`StepLayout` as a plain tuple, for
    this size and thread count (kept: a step's layout is the same every step)."""
    nthreads = numba.get_num_threads()
    key = (B, N, nthreads, framed, resetting)
    got = _LAYOUTS.get(key)
    if got is None:
        M = B * N
        parallel = M >= PARALLEL_MIN_ROBOTS and nthreads > 1
        nchunks = max(1, min(4 * nthreads, M // 256)) if parallel else 1
        # the brute force's SIMD lanes are the swarms of one chunk
        use_cells = uses_cell_list(-(-B // nchunks), N)
        layout = StepLayout(
            num_swarms=B, num_robots=N, nchunks=nchunks, use_cells=use_cells,
            framed=framed, resetting=resetting,
        )  # fmt: skip
        got = _LAYOUTS[key] = (parallel, tuple(layout))
    return got


def _launch(state: StepState, static: FusedStatic, out_fields: tuple, resetting: bool) -> None:
    """Run the serial or the threaded kernel on ``state`` (B·N robots) into ``out_fields``."""
    B = state.shape_slot.shape[0]
    parallel, layout = _layout(B, state.pose.shape[0] // B, state.frame is not _NO_FRAME,
                               resetting)  # fmt: skip
    # named where they are built, plain tuples across the dispatcher (see _step)
    args = (tuple(state), *static.fields, out_fields, layout)
    if parallel:
        with parallel_section():  # workqueue layer: one launch at a time
            _step_parallel(*args)
    else:
        _step_serial(*args)


def fused_step(
    core: Any,
    action: NDArray[np.float64],
    static: FusedStatic,
    shape_slot: NDArray[np.int64],
    obs_center: NDArray[np.float64],
    frame: NDArray[np.float64] | None = None,
) -> FusedOutputs:
    """One step of every robot; returns its :class:`FusedOutputs`, none of which shares
    memory with an array of an earlier step that is still referenced.

    ``static`` holds the per-core constants prepared once (:meth:`FormationCore._fused_constants`),
    ``shape_slot (B,)`` each swarm's entry in its shape bank, ``obs_center (B, 2)`` its
    observation's position origin. ``frame`` ``(B, 5)``, each
    swarm's target frame at the step's end as (cx, cy, cos φ, sin φ, s), maps the geometry
    into the shape frame and back (a moving target); ``None`` for a target at rest.
    """
    B, N = core.B, core.N
    M = B * N
    outs, out_fields = _outputs(core, B, N, static.params.obs_high.shape[0])
    state = StepState(
        pose=np.ascontiguousarray(core.pose).reshape(M, 3),
        action=np.ascontiguousarray(action, dtype=np.float64).reshape(M, 2),
        latched=np.ascontiguousarray(core.latched).reshape(M),
        phase=np.ascontiguousarray(core.phase).reshape(M),
        frame=_frame_array(frame),
        shape_slot=np.ascontiguousarray(shape_slot, dtype=np.int64),
        obs_center=np.ascontiguousarray(obs_center, dtype=np.float64),
    )
    _launch(state, static, out_fields, resetting=False)
    return outs


def fused_reset(
    pose: NDArray[np.float64],
    static: FusedStatic,
    shape_slot: NDArray[np.int64],
    obs_center: NDArray[np.float64],
    frame: NDArray[np.float64] | None = None,
) -> FusedOutputs:
    """The state right after a reset of the swarms ``pose (B', N, 3)`` (robots at rest,
    zero controls and actions, no phase latched before): what the step computes for a
    robot that did not move, in fresh arrays of B' swarms. ``shape_slot (B',)``,
    ``obs_center (B', 2)`` and ``frame`` as in :func:`fused_step`, for these swarms.

    Why through the step's kernel: a reset and a step then share every formula, and a
    reset of some swarms of a batch leaves the others' arrays as the last step made them.
    """
    Bp, N = pose.shape[0], pose.shape[1]
    M = Bp * N
    outs = _new_outputs(Bp, N, static.params.obs_high.shape[0])
    state = StepState(
        pose=np.ascontiguousarray(pose, dtype=np.float64).reshape(M, 3),
        action=np.zeros((M, 2)),
        latched=np.zeros(M, dtype=np.bool_),
        phase=np.zeros(M),
        frame=_frame_array(frame),
        shape_slot=np.ascontiguousarray(shape_slot, dtype=np.int64),
        obs_center=np.ascontiguousarray(obs_center, dtype=np.float64),
    )
    _launch(state, static, _flat_fields(outs, M), resetting=True)
    return outs
