"""A decentralised barrier-certificate safety filter, compiled, for any swarm size.

Every robot filters its own command from what it senses, the poses of the robots within
its interaction radius
(:func:`~formation_env.safety.barrier_params.interaction_radius`), in two
stages:

1. **Steering** (the Robotarium's formulation, solved per robot). A unicycle's point
   ``p = (x, y) + l·(cos θ, sin θ)`` ahead of its axle moves as a single integrator,
   ``ṗ = u = R(θ)·diag(1, l)·(v, w)``; a point robot's ``u`` is its velocity. Each robot
   solves the QP ``min ‖u − u_nom‖²`` subject to its actuator box (a parallelogram in
   ``u``; for a point robot a 16-gon inscribed in the speed disc), the arena walls and,
   for every neighbour j, its half of the discrete-time pairwise barrier (the
   responsibility split of Wang, Ames & Egerstedt)::

       n̂_ij · u_i · dt ≥ −γ/2 · max(‖p_i − p_j‖ − D_ij, 0),   D_ij = D + l·‖e_i − e_j‖,

   with ``e`` the unit heading: since ``a_i − a_j = p_i − p_j − l·(e_i − e_j)``, points
   ahead D_ij apart keep the axles D apart, D for robots heading alike (a chain along
   the curve at ``d_des = 2D``) and ``D + 2l`` for robots facing each other. (A fixed
   ``D + 2l``, the worst case, made the reference lose 5 of 8 Star6-v2 episodes at
   N = 48; a fixed D left the certificate to stop robots that steering would have taken
   round each other, and crossing robots deadlocked.)

   The QP is two-dimensional, so it is solved *exactly* by the incremental
   (Seidel-type) algorithm: constraints are added one at a time, and when the current
   optimum violates one, the new optimum is the best point on its line within the
   earlier constraints. Every right-hand side is ≤ 0, so ``u = 0`` is always feasible.

2. **Certificate** (exact, on the motion the dynamics will really make). With the turn
   rate w of stage 1 fixed, a unicycle's displacement over the step is the exact arc
   of :func:`formation_env.dynamics.unicycle_update`, ``Δ = v·c(θ, w)``, linear in v.
   For every neighbour j within ``D + 2·dt·v_max`` (axles ``ρ = ‖a_i − a_j‖`` apart,
   ``n̂ = (a_i − a_j)/ρ``), robot i keeps ``n̂·Δ_i ≥ −max(½·max(ρ − D, 0) − δ, 0)``,
   and the arena walls, by clipping v to the interval these leave (it always holds 0).
   A point robot scales its velocity down by the largest ``s ∈ [0, 1]`` that keeps the
   same constraints (its motion is exactly linear).

Guarantee: robot j keeps the mirrored constraint, so ``n̂·(a_i' − a_j') ≥ ρ − (ρ − D) +
2δ``, hence for every pair and every step ``‖a_i' − a_j'‖ ≥ min(ρ, D)``: a swarm that
starts with every pair at least D apart never has a pair closer than D, whatever the
nominal commands (random, learned, adversarial), and a pair that starts closer never
gets closer. Robots never leave the arena, so the wall clamp of the dynamics never moves
them. δ = :data:`ROUND_OFF_MARGIN` absorbs floating-point round-off. It holds because
both robots of a pair see each other (the interaction radius is within the sensing
radius, checked by the task config) and because each may always stop: the constraints
are never infeasible. Where it ends: the price of safety is liveness (robots may stop
and wait: a deadlock is possible, and the task may then not succeed); a robot with more
than :data:`MAX_CONSTRAINED_NEIGHBOURS` robots within reach stops (its list would be
incomplete); robots of different swarms do not interact.

The filter is the identity where no constraint binds: a robot whose nominal command
satisfies every constraint of both stages gets its action back bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

# the cache locator must be installed before a kernel is decorated (see _numba_cache)
from formation_env import _numba_cache  # noqa: F401
from formation_env._jit import njit_variant
from formation_env._parallel_guard import parallel_section
from formation_env.dynamics import clip_unicycle, scale_point_velocity, unicycle_update
from formation_env.neighbor_search import CELL_LIST_MIN_N, _build_cells
from formation_env.safety.barrier_params import BarrierParams

__all__ = [
    "FilterResult",
    "MAX_CONSTRAINED_NEIGHBOURS",
    "PARALLEL_MIN_ROBOTS",
    "POLYGON_SIDES",
    "ROUND_OFF_MARGIN",
    "barrier_filter",
    "solve_halfplane_qp",
]

#: neighbours one robot constrains itself by; a robot with more within reach stops,
#: which is always safe
MAX_CONSTRAINED_NEIGHBOURS: int = 32
#: δ, the certificate's margin for round-off (length units)
ROUND_OFF_MARGIN: float = 1e-9
#: sides of the polygon inscribed in a point robot's speed disc (the steering QP's box)
POLYGON_SIDES: int = 16
#: below this many robots in all the serial kernel runs
PARALLEL_MIN_ROBOTS: int = 2048
#: rows for the box (at most POLYGON_SIDES) and the four walls
_FIXED_ROWS: int = POLYGON_SIDES + 4


class FilterResult(NamedTuple):
    """What :func:`barrier_filter` returns.

    Attributes:
        action: ``(B, N, 2)`` the filtered normalised actions (the input's own values for
            a robot the filter left alone).
        active: ``(B, N)`` bool, whether the filter changed the robot's command.
        correction: ``(B, N)`` how much: ``‖u − u_nom‖`` in m/s, the change of the
            velocity of the projection point (the quantity the steering QP minimises).
    """

    action: NDArray[np.float64]
    active: NDArray[np.bool_]
    correction: NDArray[np.float64]


class _Neighbours(NamedTuple):
    """One robot's neighbours within reach, in the search's visit order (by index for the
    brute force, by cell for the cell list: fixed for a swarm size, so a swarm's result
    does not depend on its batch)."""

    d2: NDArray[np.float64]  # (K,)
    index: NDArray[np.int64]  # (K,) global robot index q
    count: NDArray[np.int64]  # (1,) how many were within reach (may exceed K)


class _Cells(NamedTuple):
    """A cell list of the current positions (:func:`formation_env.neighbor_search._build_cells`)."""

    meta: NDArray[np.float64]
    start: NDArray[np.int64]
    order: NDArray[np.int64]
    xy: NDArray[np.float64]


class _Robots(NamedTuple):
    """The swarm's current state, flattened to M = B·N robots."""

    pose: NDArray[np.float64]  # (M, 3)
    action: NDArray[np.float64]  # (M, 2)
    ahead: NDArray[np.float64]  # (M, 2) the projection points
    heading_cs: NDArray[np.float64]  # (M, 2) cos θ, sin θ


class _Outputs(NamedTuple):
    action: NDArray[np.float64]  # (M, 2)
    active: NDArray[np.bool_]  # (M,)
    correction: NDArray[np.float64]  # (M,)


@numba.njit(cache=True, inline="always")
def _gather(xy, q, b, N, reach2, use_cells, cells, nb):
    # every robot of swarm b within reach of robot q (current axle positions): the first K
    # are kept, all are counted. Branch-free: each candidate is written to slot min(n, K)
    # (slot K is scratch) and n advances only if it is within reach, so the loop does not
    # stall on the unpredictable test (2.4x faster at 13 neighbours)
    K = nb.d2.shape[0] - 1
    px = xy[q, 0]
    py = xy[q, 1]
    d2s = nb.d2
    idx = nb.index
    n = 0
    if not use_cells:
        for r in range(b * N, b * N + N):
            dx = xy[r, 0] - px
            dy = xy[r, 1] - py
            d2 = dx * dx + dy * dy
            slot = min(n, K)
            d2s[slot] = d2
            idx[slot] = r
            n += (d2 <= reach2) & (r != q)
        nb.count[0] = n
        return
    x0 = cells.meta[b, 0]
    y0 = cells.meta[b, 1]
    inv_h = 1.0 / cells.meta[b, 2]
    nx = int(cells.meta[b, 3])
    ny = int(cells.meta[b, 4])
    base = int(cells.meta[b, 5])
    reach = math.sqrt(reach2)
    cx0 = max(int(math.floor((px - reach - x0) * inv_h)), 0)
    cx1 = min(int(math.floor((px + reach - x0) * inv_h)), nx - 1)
    cy0 = max(int(math.floor((py - reach - y0) * inv_h)), 0)
    cy1 = min(int(math.floor((py + reach - y0) * inv_h)), ny - 1)
    order = cells.order
    sorted_xy = cells.xy
    start = cells.start
    for cy in range(cy0, cy1 + 1):
        row = base + cy * nx
        for t in range(start[row + cx0], start[row + cx1 + 1]):
            dx = sorted_xy[t, 0] - px
            dy = sorted_xy[t, 1] - py
            d2 = dx * dx + dy * dy
            r = order[t]
            slot = min(n, K)
            d2s[slot] = d2
            idx[slot] = r
            n += (d2 <= reach2) & (r != q)
    nb.count[0] = n


@numba.njit(cache=True)
def solve_halfplane_qp(rows, rhs, count, target_x, target_y):
    """``argmin ‖u − target‖²`` over ``{u : rows[k]·u ≥ rhs[k], k < count}``, exactly.

    ``rows`` are unit vectors and every ``rhs ≤ 0``, so ``u = 0`` is feasible and the
    optimum exists. The incremental algorithm: when the optimum over the first k
    constraints violates constraint k, the optimum over k + 1 lies on its line (the
    objective is strictly convex), where it is the clipped projection of the target onto
    the interval the earlier constraints leave. Returns ``(ux, uy)``; ``(0, 0)`` if
    round-off empties an interval (the always-feasible point)."""
    x = target_x
    y = target_y
    for k in range(count):
        ax = rows[k, 0]
        ay = rows[k, 1]
        bk = rhs[k]
        if ax * x + ay * y >= bk:
            continue
        foot_x = ax * bk  # the line's point nearest the origin (unit row)
        foot_y = ay * bk
        dx = -ay
        dy = ax
        t = dx * (target_x - foot_x) + dy * (target_y - foot_y)
        lo = -math.inf
        hi = math.inf
        for j in range(k):
            along = rows[j, 0] * dx + rows[j, 1] * dy
            slack = rhs[j] - (rows[j, 0] * foot_x + rows[j, 1] * foot_y)
            if along > 1e-14:
                lo = max(lo, slack / along)
            elif along < -1e-14:
                hi = min(hi, slack / along)
            elif slack > 1e-12:
                return 0.0, 0.0
        if lo > hi:
            return 0.0, 0.0
        t = min(max(t, lo), hi)
        x = foot_x + t * dx
        y = foot_y + t * dy
    return x, y


@numba.njit(cache=True, inline="always")
def _wall_rows(rows, rhs, n, coord, speed_bound, gain, dt, half, axis):
    # the two walls of one axis for the point that moves with u: coord + dt·u ≤ half and
    # ≥ −half, as rows·u ≥ rhs with rhs ≤ 0; a wall out of one step's reach is left out
    for sign in (1.0, -1.0):
        room = max(half - sign * coord, 0.0)
        bound = -gain * room / dt
        if bound > -speed_bound:
            rows[n, axis] = -sign
            rows[n, 1 - axis] = 0.0
            rhs[n] = bound
            n += 1
    return n


@numba.njit(cache=True, inline="always")
def _keep(lo, hi, k, rhs):
    # the v (or s) interval with v·k ≥ rhs added (rhs ≤ 0, so 0 stays inside)
    if k > 0.0:
        lo = max(lo, rhs / k)
    elif k < 0.0:
        hi = min(hi, rhs / k)
    return lo, hi


@numba.njit(cache=True)
def _filter_range(robots, params, use_cells, cells, N, out, q0, q1):
    # robots [q0, q1): out.action, out.active, out.correction
    K = MAX_CONSTRAINED_NEIGHBOURS
    nb = _Neighbours(np.empty(K + 1), np.empty(K + 1, dtype=np.int64), np.zeros(1, dtype=np.int64))
    rows = np.empty((K + _FIXED_ROWS, 2))
    rhs = np.empty(K + _FIXED_ROWS)
    pose = robots.pose
    action = robots.action
    # few robots a swarm (brute force): each robot's point ahead where it is needed;
    # more (the cell list, crowded): all of them first, in _ahead_range
    lazy = not use_cells
    D = params.safety_distance
    gain = params.gain
    l = params.projection_distance
    dt = params.dt
    vmax = params.v_max
    wmax = params.w_max
    half = params.arena_half_size
    reach2 = params.reach * params.reach
    unicycle = params.unicycle
    half_rate = 0.5 * gain / dt
    speed_bound = math.sqrt(vmax * vmax + l * l * wmax * wmax) if unicycle else vmax
    certify = D + 2.0 * dt * vmax + ROUND_OFF_MARGIN  # pairs the certificate checks
    certify2 = certify * certify
    delta = ROUND_OFF_MARGIN
    # a wall binds stage 1 only within a step's reach at the barrier rate, stage 2 only
    # within a step
    wall_zone_1 = dt * speed_bound / gain
    wall_zone_2 = dt * vmax + delta
    polygon = np.empty((POLYGON_SIDES, 2))  # a point robot's box: the inscribed 16-gon
    for m in range(POLYGON_SIDES):
        phi = 2.0 * math.pi * m / POLYGON_SIDES
        polygon[m, 0] = -math.cos(phi)
        polygon[m, 1] = -math.sin(phi)
    b = q0 // N
    next_swarm = (b + 1) * N
    for q in range(q0, q1):
        if q == next_swarm:
            b += 1
            next_swarm += N
        _gather(pose, q, b, N, reach2, use_cells, cells, nb)
        x = pose[q, 0]
        y = pose[q, 1]
        near_wall = (
            half - 2.0 * l - max(abs(x), abs(y)) < wall_zone_1  # |p| ≤ |a| + l
            or half - max(abs(x), abs(y)) < wall_zone_2
        )
        if nb.count[0] == 0 and not near_wall:  # nothing to avoid: the identity
            out.action[q, 0] = action[q, 0]
            out.action[q, 1] = action[q, 1]
            out.active[q] = False
            out.correction[q] = 0.0
            continue
        a0 = min(max(action[q, 0], -1.0), 1.0)
        a1 = min(max(action[q, 1], -1.0), 1.0)
        theta = pose[q, 2]
        ct, st, pqx, pqy = _ahead_of(robots, q, l, lazy)
        if unicycle:
            v0, w0 = clip_unicycle(a0 * vmax, a1 * wmax, vmax, wmax)
            ux0 = ct * v0 - st * l * w0
            uy0 = st * v0 + ct * l * w0
        else:
            ux0, uy0 = scale_point_velocity(a0 * vmax, a1 * vmax, vmax)
            v0 = 0.0
            w0 = 0.0
        found = min(nb.count[0], K)
        # ---- stage 1: the steering QP over the box, the walls and the pairs
        n = 0
        if unicycle:
            for sign in (1.0, -1.0):  # |e·u| ≤ v_max, |e⊥·u| ≤ l·w_max
                rows[n, 0] = -sign * ct
                rows[n, 1] = -sign * st
                rhs[n] = -vmax
                rows[n + 1, 0] = sign * st
                rows[n + 1, 1] = -sign * ct
                rhs[n + 1] = -l * wmax
                n += 2
        else:
            for m in range(POLYGON_SIDES):
                rows[n, 0] = polygon[m, 0]
                rows[n, 1] = polygon[m, 1]
                rhs[n] = -vmax * math.cos(math.pi / POLYGON_SIDES)
                n += 1
        boxed = n
        # the optimum is nearer u_nom than u = 0 is, so |u| ≤ 2|u_nom|: a row that no such
        # u can violate is left out (all of them for a robot at rest)
        reach_u = min(speed_bound, 2.0 * math.sqrt(ux0 * ux0 + uy0 * uy0))
        n = _wall_rows(rows, rhs, n, pqx, reach_u, gain, dt, half - l, 0)
        n = _wall_rows(rows, rhs, n, pqy, reach_u, gain, dt, half - l, 1)
        far = D + 2.0 * l + 2.0 * dt * reach_u / gain  # rows beyond cannot bind
        far2 = far * far
        for k in range(found):
            r = nb.index[k]
            crx, srx, prx, pry = _ahead_of(robots, r, l, lazy)
            zx = pqx - prx
            zy = pqy - pry
            z2 = zx * zx + zy * zy
            if z2 >= far2:
                continue
            dist = math.sqrt(z2)
            if dist < 1e-12:
                continue  # no direction: the certificate decides
            # a_i − a_j = p_i − p_j − l·(e_i − e_j): points ahead this far apart keep the
            # axles D apart (D for robots heading alike, D + 2l for opposite headings)
            dcx = ct - crx
            dcy = st - srx
            gap = D + l * math.sqrt(dcx * dcx + dcy * dcy)
            bound = -half_rate * max(dist - gap, 0.0)
            if bound > -reach_u:
                inv = 1.0 / dist
                rows[n, 0] = zx * inv
                rows[n, 1] = zy * inv
                rhs[n] = bound
                n += 1
        ux = ux0
        uy = uy0
        for k in range(boxed, n):
            if rows[k, 0] * ux0 + rows[k, 1] * uy0 < rhs[k]:
                ux, uy = solve_halfplane_qp(rows, rhs, n, ux0, uy0)
                break
        # ---- stage 2: the certificate on the motion the dynamics will make
        overflow = nb.count[0] > K
        v = 0.0
        w = 0.0
        if unicycle:
            if ux == ux0 and uy == uy0:
                v = v0
                w = w0
            else:
                v = min(max(ct * ux + st * uy, -vmax), vmax)
                w = min(max((ct * uy - st * ux) / l, -wmax), wmax)
            speed = abs(v)
        else:
            speed = math.sqrt(ux * ux + uy * uy)
        # a pair binds only if a step of this speed can use up its slack
        binds = D + 2.0 * dt * speed + 2.0 * delta
        binds2 = min(binds * binds, certify2)
        near = near_wall  # a wall or a pair this step can reach (at rest: none)
        if not near:
            for k in range(found):
                if nb.d2[k] < binds2:
                    near = True
                    break
        lo = -vmax if unicycle else 0.0
        hi = vmax if unicycle else 1.0
        if near and speed > 0.0:  # else nothing can bind: v (s) stays
            if unicycle:
                moved = unicycle_update(0.0, 0.0, theta, 1.0, w, dt)  # Δ per unit v
                scale_x = moved.x
                scale_y = moved.y
            else:
                scale_x = dt * ux
                scale_y = dt * uy
            if near_wall:
                lo, hi = _keep(lo, hi, -scale_x, -max(half - delta - x, 0.0))
                lo, hi = _keep(lo, hi, scale_x, -max(x + half - delta, 0.0))
                lo, hi = _keep(lo, hi, -scale_y, -max(half - delta - y, 0.0))
                lo, hi = _keep(lo, hi, scale_y, -max(y + half - delta, 0.0))
            # the final v (s) lies between 0 and this step's: a pair it moves apart holds
            heading = v if unicycle else 1.0
            for k in range(found):
                d2 = nb.d2[k]
                if d2 >= binds2:
                    continue  # out of this step's reach
                r = nb.index[k]
                if d2 == 0.0:
                    lo = 0.0
                    hi = 0.0
                    break
                dot = (x - pose[r, 0]) * scale_x + (y - pose[r, 1]) * scale_y
                if dot * heading >= 0.0:
                    continue  # moving apart (or sideways): holds for every v from 0 to this
                rho = math.sqrt(d2)
                lo, hi = _keep(lo, hi, dot / rho, -max(0.5 * max(rho - D, 0.0) - delta, 0.0))
        if overflow:
            lo = 0.0
            hi = 0.0
        if unicycle:
            v = min(max(v, lo), hi)
            active = v != v0 or w != w0
            du = v - v0
            dw = l * (w - w0)
            out.correction[q] = math.sqrt(du * du + dw * dw)
            if active:
                out.action[q, 0] = v / vmax
                out.action[q, 1] = w / wmax
        else:
            s = min(1.0, hi)
            fx = s * ux
            fy = s * uy
            active = fx != ux0 or fy != uy0
            dx = fx - ux0
            dy = fy - uy0
            out.correction[q] = math.sqrt(dx * dx + dy * dy)
            if active:
                out.action[q, 0] = fx / vmax
                out.action[q, 1] = fy / vmax
        out.active[q] = active
        if not active:
            out.action[q, 0] = action[q, 0]
            out.action[q, 1] = action[q, 1]


@numba.njit(cache=True, inline="always")
def _ahead_of(robots, q, l, lazy):
    # (cos θ, sin θ, px, py) of robot q: computed, or read from _ahead_range's arrays; the
    # same formula either way, so the same bits
    if lazy:
        c = math.cos(robots.pose[q, 2])
        s = math.sin(robots.pose[q, 2])
        return c, s, robots.pose[q, 0] + l * c, robots.pose[q, 1] + l * s
    h = robots.heading_cs
    a = robots.ahead
    return h[q, 0], h[q, 1], a[q, 0], a[q, 1]


@numba.njit(cache=True)
def _ahead_range(robots, l, q0, q1):
    # the projection points, and the headings' cos and sin, of robots [q0, q1)
    pose = robots.pose
    for q in range(q0, q1):
        c = math.cos(pose[q, 2])
        s = math.sin(pose[q, 2])
        robots.heading_cs[q, 0] = c
        robots.heading_cs[q, 1] = s
        robots.ahead[q, 0] = pose[q, 0] + l * c
        robots.ahead[q, 1] = pose[q, 1] + l * s


def _body(threaded: bool):
    def _run(robots, params, use_cells, cells, N, out, nchunks):
        M = robots.pose.shape[0]
        chunks = nchunks if threaded else 1
        per = (M + chunks - 1) // chunks
        for ch in numba.prange(chunks):
            q0 = ch * per
            q1 = min(M, q0 + per)
            if q0 < q1 and use_cells:
                _ahead_range(robots, params.projection_distance, q0, q1)
        for ch in numba.prange(chunks):
            q0 = ch * per
            q1 = min(M, q0 + per)
            if q0 < q1:
                _filter_range(robots, params, use_cells, cells, N, out, q0, q1)

    return _run


_run_serial = njit_variant(_body(False), parallel=False)
_run_parallel = njit_variant(_body(True), parallel=True)
_NO_CELLS = _Cells(
    np.zeros((1, 6)), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros((1, 2))
)


def _check(pose: NDArray[np.float64], action: NDArray[np.float64]) -> None:
    """Refuse shapes that do not match, and non-finite values."""
    if pose.ndim != 3 or pose.shape[-1] != 3:
        raise ValueError(f"pose must be (B, N, 3), got shape {pose.shape}")
    if action.shape != pose.shape[:2] + (2,):
        raise ValueError(f"action must be (B, N, 2) = {pose.shape[:2] + (2,)}, got {action.shape}")
    if not (np.isfinite(pose).all() and np.isfinite(action).all()):
        raise ValueError("pose and action must be finite")


def barrier_filter(
    pose: ArrayLike, action: ArrayLike, params: BarrierParams, *, validate: bool = True
) -> FilterResult:
    """Filter every robot's action (see the module docstring for the two stages and the
    guarantee).

    Args:
        pose: ``(B, N, 3)`` the current poses (x, y, θ), before the step.
        action: ``(B, N, 2)`` the nominal normalised actions (clipped to [−1, 1] as the
            dynamics clip them).
        params: :class:`~formation_env.safety.barrier_params.BarrierParams`.
        validate: check the shapes and finiteness (the core skips it: its environments
            have validated the actions, and its poses are finite).

    Returns:
        A :class:`FilterResult`: the actions to step with, and which robots were changed,
        by how much.

    Raises:
        ValueError: on shapes that do not match, or a non-finite pose or action.
    """
    pose = np.ascontiguousarray(pose, dtype=np.float64)
    action = np.ascontiguousarray(action, dtype=np.float64)
    if validate:
        _check(pose, action)
    B, N = pose.shape[:2]
    M = B * N
    flat_pose = pose.reshape(M, 3)
    robots = _Robots(flat_pose, action.reshape(M, 2), np.empty((M, 2)), np.empty((M, 2)))
    out = _Outputs(np.empty((M, 2)), np.empty(M, dtype=np.bool_), np.empty(M))
    # the search method depends on N only, and both give the same neighbour lists
    use_cells = N >= CELL_LIST_MIN_N
    if use_cells:
        xy = np.ascontiguousarray(flat_pose[:, :2])
        # cells of at most half the reach (the builder caps them at 4 x its radius): a
        # robot scans about 5 x 5 cells of one robot each, not 5 x 5 cells of two
        cells = _Cells(*_build_cells(xy, B, N, params.reach / 8.0))
    else:
        cells = _NO_CELLS
    nthreads = numba.get_num_threads()
    if M >= PARALLEL_MIN_ROBOTS and nthreads > 1:
        nchunks = max(1, min(4 * nthreads, M // 256))
        with parallel_section():
            _run_parallel(robots, params, use_cells, cells, N, out, nchunks)
    else:
        _run_serial(robots, params, use_cells, cells, N, out, 1)
    return FilterResult(
        action=out.action.reshape(B, N, 2),
        active=out.active.reshape(B, N),
        correction=out.correction.reshape(B, N),
    )
