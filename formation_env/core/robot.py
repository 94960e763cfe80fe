"""One robot's phase latch, observation and reward terms: the formulas, once, for both
step paths.

Why a module of its own: the fused step (:mod:`formation_env.core.fast`) and the
reference path (:mod:`formation_env.core.assembly`) both advance a robot's phase-2 latch
and end its step by writing its observation and its reward terms. Both call the
functions here, compiled into them (``inline="always"``), so a change to the latch, an
observation entry or a reward term is made in one place and runs on every path. The
plain-numpy oracle the tests compare against is ``tests/numpy_oracle.py``.

A robot's inputs come as named tuples of scalars (:class:`RobotView`,
:class:`NeighbourSlot`, :class:`AssemblyParams`); numba keeps them in registers, so the
names cost nothing at run time. Observation indices are the layout table's
(:data:`formation_env.core.layout.OBS_INDEX`), read once here as constants.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba

from formation_env.angles import mod_2pi
from formation_env.core.layout import OBS_INDEX
from formation_env.rewards import PRECISION_LENGTH, PROXIMITY_MARGIN, SPACING_PRECISION_FRACTION

__all__ = [
    "advance_phase",
    "RobotView",
    "NeighbourSlot",
    "AssemblyParams",
    "unit",
    "write_observation",
    "reward_terms",
    "weighted_reward",
    "store_terms",
    "REWARD_TERM_COUNT",
    "PER_ROBOT_ENTRIES",
    "spacing_rows",
    "spacing_terms_of",
]

#: below this length a direction is reported as (0, 0)
_TINY = 1e-12
#: number of per-robot reward terms (``rewards.TERM_NAMES``: distance, spring, collision,
#: effort, tracking, geometric, precision, proximity)
REWARD_TERM_COUNT = 8

# observation indices, from the layout table (numba reads module ints as constants)
_COS = OBS_INDEX["cos_heading"].start
_SIN = OBS_INDEX["sin_heading"].start
_CONTROL = OBS_INDEX["control"].start
_POSITION = OBS_INDEX["position"].start
_F = OBS_INDEX["F"].start
_GRAD = OBS_INDEX["grad_dir"].start
_TO_CURVE = OBS_INDEX["to_curve"].start
_TANGENT = OBS_INDEX["tangent"].start
_SIGNED = OBS_INDEX["signed_distance"].start
_NB0_REL = OBS_INDEX["nb0_rel"].start
_NB0_ERR = OBS_INDEX["nb0_error"].start
_NB1_REL = OBS_INDEX["nb1_rel"].start
_NB1_ERR = OBS_INDEX["nb1_error"].start
_NB_MASK = OBS_INDEX["nb_mask"].start
_TO_TARGET = OBS_INDEX["to_target"].start
_LATCHED = OBS_INDEX["latched"].start
#: entries this module writes; ring fields, where a task has them, follow
PER_ROBOT_ENTRIES = _LATCHED + 1


class RobotView(NamedTuple):
    """One robot after the step's dynamics and geometry (world frame unless stated).

    Attributes:
        x, y: position.
        cos, sin: cosine and sine of the heading (1, 0 for point robots).
        control0, control1: the applied control, normalised.
        F: the implicit polynomial at the robot.
        grad_x, grad_y: ∇F there.
        closest_x, closest_y: the closest curve point.
        tangent_x, tangent_y: the curve's tangent there (any length).
        curve_distance: the distance to that point.
        target_x, target_y: the tracking target (the closest point until latched).
        latched: whether the robot has latched its phase-2 target.
    """

    x: float
    y: float
    cos: float
    sin: float
    control0: float
    control1: float
    F: float
    grad_x: float
    grad_y: float
    closest_x: float
    closest_y: float
    tangent_x: float
    tangent_y: float
    curve_distance: float
    target_x: float
    target_y: float
    latched: bool


class NeighbourSlot(NamedTuple):
    """One of a robot's two nearest-neighbour slots.

    Attributes:
        rel_x, rel_y: neighbour minus own position, world frame (0 if unsensed).
        distance: the distance (``NO_NEIGHBOR_DISTANCE`` if there is no neighbour).
        sensed: within the sensing radius.
        exists: the slot exists in this swarm size (N ≥ 2 for slot 0, N ≥ 3 for slot 1);
            only existing slots count in the spring term.
    """

    rel_x: float
    rel_y: float
    distance: float
    sensed: bool
    exists: bool


class AssemblyParams(NamedTuple):
    """The task constants a robot's observation and rewards need.

    Attributes:
        center_x, center_y: the shape's centre (the observation's position origin).
        shape_size: ``shape.size``, the scale of the F observation and distance reward.
        d_des: the desired neighbour distance.
        spring_saturation: the spring error's cap.
        radius: the robot radius (a contact is a distance below twice this).
    """

    center_x: float
    center_y: float
    shape_size: float
    d_des: float
    spring_saturation: float
    radius: float


@numba.njit(cache=True, inline="always")
def advance_phase(was_latched, phase, phase_advance, curve_distance, curve_tolerance, theta):
    """One step of a robot's phase-2 latch: ``(phase, latched)`` after the step.

    A latched robot's target phase advances by ``phase_advance`` (ω·dt, wrapped to
    [0, 2π)); an unlatched robot latches once its distance to the curve is within
    ``curve_tolerance``, with the phase of its closest curve point ``theta``. The target
    is then the curve point at that phase (else the closest point).
    """
    advanced = mod_2pi(phase + (phase_advance if was_latched else 0.0))
    if not was_latched and curve_distance <= curve_tolerance:
        return theta, True
    return advanced, was_latched


@numba.njit(cache=True, inline="always")
def unit(x, y):
    """(x, y) scaled to unit length, or (0, 0) below 1e-12."""
    n = math.sqrt(x * x + y * y)
    if n > _TINY:
        return x / n, y / n
    return 0.0, 0.0


@numba.njit(cache=True, inline="always")
def _write_slot(obs, q, rel, err, mask, c, s, slot, d_des):
    obs[q, rel] = c * slot.rel_x + s * slot.rel_y
    obs[q, rel + 1] = c * slot.rel_y - s * slot.rel_x
    obs[q, err] = (slot.distance - d_des) if slot.sensed else 0.0
    obs[q, mask] = 1.0 if slot.sensed else 0.0


@numba.njit(cache=True, inline="always")
def write_observation(obs, q, robot, slot0, slot1, params, low, high):
    """Write robot ``q``'s observation into row ``q`` of ``obs (M, D)`` (float32), clipped
    to ``[low, high]`` over the whole row (ring fields, if any, are written later).

    Why a row index rather than a row: a row view per robot costs a reference count
    increment and decrement in the fused step's loop. Vectors are rotated into the robot
    frame, ``v_robot = R(−θ)·v_world``.
    """
    c = robot.cos
    s = robot.sin
    obs[q, _COS] = c
    obs[q, _SIN] = s
    obs[q, _CONTROL] = robot.control0
    obs[q, _CONTROL + 1] = robot.control1
    obs[q, _POSITION] = robot.x - params.center_x
    obs[q, _POSITION + 1] = robot.y - params.center_y
    obs[q, _F] = math.tanh(robot.F / params.shape_size)
    gx, gy = unit(robot.grad_x, robot.grad_y)
    obs[q, _GRAD] = c * gx + s * gy
    obs[q, _GRAD + 1] = c * gy - s * gx
    vx = robot.closest_x - robot.x
    vy = robot.closest_y - robot.y
    obs[q, _TO_CURVE] = c * vx + s * vy
    obs[q, _TO_CURVE + 1] = c * vy - s * vx
    tx, ty = unit(robot.tangent_x, robot.tangent_y)
    obs[q, _TANGENT] = c * tx + s * ty
    obs[q, _TANGENT + 1] = c * ty - s * tx
    obs[q, _SIGNED] = -robot.curve_distance if robot.F < 0.0 else robot.curve_distance
    _write_slot(obs, q, _NB0_REL, _NB0_ERR, _NB_MASK, c, s, slot0, params.d_des)
    _write_slot(obs, q, _NB1_REL, _NB1_ERR, _NB_MASK + 1, c, s, slot1, params.d_des)
    wx = robot.target_x - robot.x
    wy = robot.target_y - robot.y
    obs[q, _TO_TARGET] = c * wx + s * wy
    obs[q, _TO_TARGET + 1] = c * wy - s * wx
    obs[q, _LATCHED] = 1.0 if robot.latched else 0.0
    for j in range(obs.shape[1]):
        if obs[q, j] < low[j]:
            obs[q, j] = low[j]
        elif obs[q, j] > high[j]:
            obs[q, j] = high[j]


@numba.njit(cache=True, inline="always")
def _slot_spring(slot, params):
    """One slot's share of the spring, collision and proximity terms: (capped error, 1 or 0,
    hit, closeness ``max(0, 1 − d/m)``)."""
    spring = 0.0
    count = 0
    if slot.exists:
        e = abs(slot.distance - params.d_des)
        spring = e if e < params.spring_saturation else params.spring_saturation
        count = 1
    hit = 1.0 if slot.sensed and slot.distance < 2.0 * params.radius else 0.0
    close = 0.0
    if slot.sensed and slot.distance < PROXIMITY_MARGIN:
        close = 1.0 - slot.distance / PROXIMITY_MARGIN
    return spring, count, hit, close


@numba.njit(cache=True, inline="always")
def store_terms(terms, q, t):
    """Write the eight terms of :func:`reward_terms` into column ``q`` of ``terms (8, M)``."""
    terms[0, q] = t[0]
    terms[1, q] = t[1]
    terms[2, q] = t[2]
    terms[3, q] = t[3]
    terms[4, q] = t[4]
    terms[5, q] = t[5]
    terms[6, q] = t[6]
    terms[7, q] = t[7]


@numba.njit(cache=True, inline="always")
def reward_terms(robot, slot0, slot1, action0, action1, params):
    """The eight unweighted per-robot reward terms (described in :mod:`formation_env.rewards`):
    distance ``−s·log1p(|F|/s)``, spring ``−mean over existing slots of min(|d − d_des|,
    cap)``, collision ``−contacts``, effort ``−½‖a‖²`` of the clipped action, tracking
    ``−‖target − x‖``, geometric ``−δ``, precision ``exp(−δ/ℓ)`` and proximity
    ``−Σ max(0, 1 − d/m)`` over the sensed slots."""
    s_f = params.shape_size
    spring0, count0, hit0, close0 = _slot_spring(slot0, params)
    spring1, count1, hit1, close1 = _slot_spring(slot1, params)
    spring = spring0 + spring1
    n_slots = count0 + count1
    hits = hit0 + hit1
    t_dist = -s_f * math.log1p(abs(robot.F) / s_f)
    t_spring = -spring / n_slots if n_slots > 0 else 0.0
    t_coll = 0.0 - hits
    t_eff = 0.0 - 0.5 * (action0 * action0 + action1 * action1)
    wx = robot.target_x - robot.x
    wy = robot.target_y - robot.y
    t_track = -math.sqrt(wx * wx + wy * wy)
    t_geo = 0.0 - robot.curve_distance
    t_prec = math.exp(-robot.curve_distance / PRECISION_LENGTH)
    t_prox = 0.0 - (close0 + close1)
    return t_dist, t_spring, t_coll, t_eff, t_track, t_geo, t_prec, t_prox


@numba.njit(cache=True, inline="always")
def weighted_reward(terms, weights):
    """``Σ_k weights[k]·terms[k]`` in the terms' order (left to right, as the reference).

    A term of weight 0 adds ``±0.0``, which leaves any sum unchanged, so adding terms at
    the end keeps the reward of a task that does not weight them bit for bit."""
    t_dist, t_spring, t_coll, t_eff, t_track, t_geo, t_prec, t_prox = terms
    return (
        weights[0] * t_dist
        + weights[1] * t_spring
        + weights[2] * t_coll
        + weights[3] * t_eff
        + weights[4] * t_track
        + weights[5] * t_geo
        + weights[6] * t_prec
        + weights[7] * t_prox
    )


@numba.njit(cache=True, inline="always")
def spacing_terms_of(link_error, gap_limit):
    """``(spacing, spacing_precision)`` of one robot: ``−e`` and ``exp(−e/(τ/2))`` of its
    link error e, with τ its swarm's link tolerance (the one formula of both terms, also
    compiled into the core's formation pass)."""
    return 0.0 - link_error, math.exp(-link_error / (SPACING_PRECISION_FRACTION * gap_limit))


@numba.njit(cache=True)
def spacing_rows(e, tau, term, bonus):
    """Both spacing terms of every robot of ``e (B, N)`` with ``tau (B,)``."""
    for b in range(e.shape[0]):
        for i in range(e.shape[1]):
            term[b, i], bonus[b, i] = spacing_terms_of(e[b, i], tau[b])
