"""The reference path's assembly: observations and rewards of every robot, compiled.

With one swarm of six robots a numpy step pays ~2 µs per array operation, and assembling
25 observation entries and five reward terms takes ~40 of them. This kernel does it in
one pass over the robots, with the per-robot formulas of :mod:`formation_env.core.robot`
that the fused step uses too; the tests compare it with the numpy oracle of
``tests/numpy_oracle.py``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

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

__all__ = [
    "AssemblyConstants",
    "AssemblyInputs",
    "AssemblyOutputs",
    "FrameMotion",
    "ObsColumns",
    "advance_phases",
    "assemble",
    "frame_fields",
]


class AssemblyInputs(NamedTuple):
    """The cached state and geometry after a reference-path step (float64 unless stated).

    Attributes:
        pose: ``(B, N, 3)`` x, y, heading.
        control: ``(B, N, 2)`` the applied control, normalised.
        action: ``(B, N, 2)`` the clipped action (the effort term's input).
        center: ``(B, 1, 2)`` each swarm's shape centre.
        shape_size: ``(B, 1)`` each swarm's ``shape.size``.
        F: ``(B, N)``; G: ``(B, N, 2)`` ∇F.
        curve_point: ``(B, N, 2)``; tangent: ``(B, N, 2)``; curve_distance: ``(B, N)``.
        nb_rel: ``(B, N, 2, 2)``; nb_dist: ``(B, N, 2)``; nb_mask: ``(B, N, 2)`` bool.
        target: ``(B, N, 2)`` the tracking target; latched: ``(B, N)`` bool.
    """

    pose: NDArray[np.float64]
    control: NDArray[np.float64]
    action: NDArray[np.float64]
    center: NDArray[np.float64]
    shape_size: NDArray[np.float64]
    F: NDArray[np.float64]
    G: NDArray[np.float64]
    curve_point: NDArray[np.float64]
    tangent: NDArray[np.float64]
    curve_distance: NDArray[np.float64]
    nb_rel: NDArray[np.float64]
    nb_dist: NDArray[np.float64]
    nb_mask: NDArray[np.bool_]
    target: NDArray[np.float64]
    latched: NDArray[np.bool_]


class AssemblyConstants(NamedTuple):
    """Task constants of the assembly.

    Attributes:
        exists: ``(2,)`` bool, whether neighbour slot 0 / 1 exists at this N.
        d_des, spring_saturation, radius: as in :class:`~formation_env.core.robot.AssemblyParams`.
        weights: ``(K,)`` reward weights in ``rewards.TERM_NAMES`` order.
        low, high: ``(D,)`` float32 observation bounds.
    """

    exists: NDArray[np.bool_]
    d_des: float
    spring_saturation: float
    radius: float
    weights: NDArray[np.float64]
    low: NDArray[np.float32]
    high: NDArray[np.float32]


class AssemblyOutputs(NamedTuple):
    """Arrays the assembly fills: ``obs (B, N, D)`` float32, ``terms (K, B, N)``,
    ``reward (B, N)``."""

    obs: NDArray[np.float32]
    terms: NDArray[np.float64]
    reward: NDArray[np.float64]


@numba.njit(cache=True)
def _assemble(inp, const, obs, terms, reward):
    # obs (M, D), terms (K, M), reward (M,) with M = B·N, robot q = b·N + i. The arrays
    # are read from the tuples once, outside the loops (a read per robot costs)
    pose = inp.pose
    control = inp.control
    action = inp.action
    center = inp.center
    shape_size = inp.shape_size
    F = inp.F
    G = inp.G
    curve_point = inp.curve_point
    tangent = inp.tangent
    curve_distance = inp.curve_distance
    nb_rel = inp.nb_rel
    nb_dist = inp.nb_dist
    nb_mask = inp.nb_mask
    target = inp.target
    latched = inp.latched
    exists0 = const.exists[0]
    exists1 = const.exists[1]
    low = const.low
    high = const.high
    weights = const.weights
    B, N = F.shape
    for b in range(B):
        params = AssemblyParams(
            center[b, 0, 0], center[b, 0, 1], shape_size[b, 0], const.d_des,
            const.spring_saturation, const.radius,
        )  # fmt: skip
        for i in range(N):
            q = b * N + i
            th = pose[b, i, 2]
            robot = RobotView(
                pose[b, i, 0], pose[b, i, 1], math.cos(th), math.sin(th), control[b, i, 0],
                control[b, i, 1], F[b, i], G[b, i, 0], G[b, i, 1], curve_point[b, i, 0],
                curve_point[b, i, 1], tangent[b, i, 0], tangent[b, i, 1],
                curve_distance[b, i], target[b, i, 0], target[b, i, 1], latched[b, i],
            )  # fmt: skip
            slot0 = NeighbourSlot(
                nb_rel[b, i, 0, 0], nb_rel[b, i, 0, 1], nb_dist[b, i, 0], nb_mask[b, i, 0],
                exists0,
            )  # fmt: skip
            slot1 = NeighbourSlot(
                nb_rel[b, i, 1, 0], nb_rel[b, i, 1, 1], nb_dist[b, i, 1], nb_mask[b, i, 1],
                exists1,
            )  # fmt: skip
            write_observation(obs, q, robot, slot0, slot1, params, low, high)
            t = reward_terms(robot, slot0, slot1, action[b, i, 0], action[b, i, 1], params)
            store_terms(terms, q, t)
            reward[q] = weighted_reward(t, weights)


def assemble(inputs: AssemblyInputs, constants: AssemblyConstants, out: AssemblyOutputs) -> None:
    """Fill ``out`` with every robot's observation, reward terms and weighted reward."""
    B, N = inputs.F.shape
    M = B * N
    _assemble(
        inputs,
        constants,
        out.obs.reshape(M, -1),
        out.terms.reshape(REWARD_TERM_COUNT, M),
        out.reward.reshape(M),
    )


@numba.njit(cache=True)
def advance_phases(latched, phase, curve_distance, theta, phase_advance, curve_tolerance):
    """Every robot's phase-2 latch after a step, ``(phase, latched)`` ``(B, N)``, from the
    arrays before it (:func:`~formation_env.core.robot.advance_phase`, as in the fused
    step)."""
    B, N = phase.shape
    new_phase = np.empty((B, N))
    new_latched = np.empty((B, N), dtype=np.bool_)
    for b in range(B):
        for i in range(N):
            new_phase[b, i], new_latched[b, i] = advance_phase(
                latched[b, i], phase[b, i], phase_advance, curve_distance[b, i],
                curve_tolerance, theta[b, i],
            )  # fmt: skip
    return new_phase, new_latched


class FrameMotion(NamedTuple):
    """Each swarm's moving target frame at the step's end: translation ``center (B, 2)``,
    its ``velocity (B, 2)``, ``angular_rate (B,)`` φ̇ and ``relative_scale_rate (B,)``
    ṡ/s."""

    center: NDArray[np.float64]
    velocity: NDArray[np.float64]
    angular_rate: NDArray[np.float64]
    relative_scale_rate: NDArray[np.float64]


class ObsColumns(NamedTuple):
    """Two columns of the observation ``obs (B, N, D)`` float32 to write, from
    ``column``, clipped to ``low`` / ``high`` ``(2,)`` float32."""

    obs: NDArray[np.float32]
    column: int
    low: NDArray[np.float32]
    high: NDArray[np.float32]


@numba.njit(cache=True)
def frame_fields(pose, curve_point, motion, world, target):
    """The moving frame's velocity at each robot's curve point, ``ċ + φ̇·J(x − c) +
    (ṡ/s)(x − c)``, into ``world (B, N, 2)`` and, in the robot frame and clipped, into the
    observation's ``frame_velocity`` (``target``, an :class:`ObsColumns`), from ``pose
    (B, N, 3)``, ``curve_point (B, N, 2)`` and ``motion`` (a :class:`FrameMotion`); one
    pass instead of ~15 numpy operations."""
    center = motion.center
    velocity = motion.velocity
    rate = motion.angular_rate
    scale_rate = motion.relative_scale_rate
    obs = target.obs
    j = target.column
    low = target.low
    high = target.high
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
