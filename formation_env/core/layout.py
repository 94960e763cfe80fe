"""The per-robot observation layout: one table that drives the spaces, the docs and tests.

Every index of the observation vector is declared once in :data:`OBS_FIELDS`; the bounds
of the Gymnasium spaces, the markdown table of the env docstring / docs, and the
analytic policy's index constants (:data:`OBS_INDEX`) are all derived from it.

Frames: "world" is the simulation frame; the *shape frame* is the world frame translated
to ``shape.center`` (no rotation, so headings are the same in both); the *robot frame* is
rotated by the robot's heading θ, ``v_robot = R(−θ)·v_world``. To rotate a robot-frame
vector back: ``v_world = (c·x − s·y, s·x + c·y)`` with ``c, s`` = observation[0], [1].
Point robots keep θ = 0, so their robot frame is the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formation_env.task.task_config import TaskConfig

__all__ = [
    "ObsField",
    "OBS_FIELDS",
    "OBS_INDEX",
    "OBS_DIM",
    "RING_FIELDS",
    "FRAME_FIELDS",
    "obs_bounds",
    "obs_dim",
    "obs_fields",
    "obs_table_markdown",
]


@dataclass(frozen=True)
class ObsField:
    """One named block of the observation vector.

    Attributes:
        name: key in :data:`OBS_INDEX`.
        size: number of entries.
        meaning: what the entries hold (markdown).
        bound: symbolic bound, one of ``"unit"`` [−1, 1], ``"flag"`` [0, 1],
            ``"pos"`` [−2A, 2A], ``"far"`` [−3A, 3A], ``"sense"`` [−R, R],
            ``"spring"`` [−d_des, R − d_des] (A: arena half size, R: sensing radius).
    """

    name: str
    size: int
    meaning: str
    bound: str


OBS_FIELDS: tuple[ObsField, ...] = (
    ObsField("cos_heading", 1, "cos θ, own heading (world = shape frame)", "unit"),
    ObsField("sin_heading", 1, "sin θ", "unit"),
    ObsField(
        "control",
        2,
        "last applied control, normalised: (u1/v_max, u2/w_max) for unicycles, "
        "(vx/v_max, vy/v_max) for points (own speed)",
        "unit",
    ),
    ObsField("position", 2, "own position in the shape frame: (x − cx, y − cy)", "pos"),
    ObsField(
        "F", 1, "tanh(F/s): normalised algebraic distance (s = shape.size; < 0 inside)", "unit"
    ),
    ObsField("grad_dir", 2, "∇F/‖∇F‖ in the robot frame (0 where ∇F = 0)", "unit"),
    ObsField("to_curve", 2, "closest EFD curve point minus own position, robot frame", "far"),
    ObsField(
        "tangent", 2, "unit tangent of the curve (counter-clockwise) there, robot frame", "unit"
    ),
    ObsField(
        "signed_distance", 1, "geometric distance to the curve, sign of F (< 0 inside)", "far"
    ),
    ObsField(
        "nb0_rel", 2, "nearest neighbour minus own position, robot frame (0 if unsensed)", "sense"
    ),
    ObsField("nb0_error", 1, "d₀ − d_des for the nearest neighbour (0 if unsensed)", "spring"),
    ObsField("nb1_rel", 2, "second-nearest neighbour minus own position, robot frame", "sense"),
    ObsField(
        "nb1_error", 1, "d₁ − d_des for the second-nearest neighbour (0 if unsensed)", "spring"
    ),
    ObsField("nb_mask", 2, "1 where neighbour slot 0 / 1 is sensed (within R), else 0", "flag"),
    ObsField(
        "to_target",
        2,
        "phase-2 EFD tracking target minus own position, robot frame (= to_curve until latched)",
        "far",
    ),
    ObsField(
        "latched", 1, "1 once the robot has latched its phase-2 target (came on the curve)", "flag"
    ),
)


#: appended on a task with a spacing (``config.spacing`` set): the robot's ring links
#: along the curve (:mod:`formation_env.task.spacing`), what it needs for either spacing
RING_FIELDS: tuple[ObsField, ...] = (
    ObsField(
        "ring_ahead_error",
        1,
        "arc gap to the next robot counter-clockwise along the curve (ring link) minus the "
        "desired gap (P/N even, d_des fixed)",
        "far",
    ),
    ObsField(
        "ring_behind_error",
        1,
        "arc gap from the previous robot to this one minus the desired gap",
        "far",
    ),
    ObsField(
        "ring_head",
        1,
        "1 if this robot's gap ahead is the swarm's largest (the chain's head, fixed spacing)",
        "flag",
    ),
    ObsField(
        "ring_tail",
        1,
        "1 if this robot's gap behind is the swarm's largest (the chain's tail, fixed spacing)",
        "flag",
    ),
)


#: appended after the ring fields on a task whose target frame moves (a schedule with a
#: motion, :mod:`formation_env.task.schedule`): what a robot needs to keep up with it
FRAME_FIELDS: tuple[ObsField, ...] = (
    ObsField(
        "frame_velocity",
        2,
        "velocity of the moving target frame at the closest curve point (translation, "
        "turn and scaling), robot frame",
        "far",
    ),
)


def obs_fields(config: TaskConfig | None = None) -> tuple[ObsField, ...]:
    """The observation's fields for a task: :data:`OBS_FIELDS`, plus :data:`RING_FIELDS`
    when the task has a spacing, plus :data:`FRAME_FIELDS` when its target frame moves."""
    if config is not None and config.spacing is not None:
        if config.schedule is not None and config.schedule.moves:
            return OBS_FIELDS + RING_FIELDS + FRAME_FIELDS
        return OBS_FIELDS + RING_FIELDS
    return OBS_FIELDS


def _index(fields: tuple[ObsField, ...]) -> dict[str, slice]:
    out: dict[str, slice] = {}
    i = 0
    for f in fields:
        out[f.name] = slice(i, i + f.size)
        i += f.size
    return out


#: name -> slice into the per-robot observation vector (the ring fields, then the frame's)
OBS_INDEX: dict[str, slice] = _index(OBS_FIELDS + RING_FIELDS + FRAME_FIELDS)
#: length of the per-robot observation of a task without a spacing (v0)
OBS_DIM: int = sum(f.size for f in OBS_FIELDS)


def obs_dim(config: TaskConfig | None = None) -> int:
    """Length of one robot's observation on a task."""
    return sum(f.size for f in obs_fields(config))


def _bound_values(bound: str, config: TaskConfig) -> tuple[float, float]:
    a = config.arena_half_size
    r = config.sensing_radius
    if bound == "unit":
        return -1.0, 1.0
    if bound == "flag":
        return 0.0, 1.0
    if bound == "pos":
        return -2.0 * a, 2.0 * a
    if bound == "far":
        return -3.0 * a, 3.0 * a
    if bound == "sense":
        return -r, r
    if bound == "spring":
        return -config.d_des, r - config.d_des
    raise ValueError(f"unknown bound kind {bound!r}")


def obs_bounds(config: TaskConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 arrays ``(obs_dim(config),)`` of the per-robot observation."""
    dim = obs_dim(config)
    low = np.empty(dim, dtype=np.float32)
    high = np.empty(dim, dtype=np.float32)
    for f in obs_fields(config):
        lo, hi = _bound_values(f.bound, config)
        sl = OBS_INDEX[f.name]
        low[sl] = lo
        high[sl] = hi
    return low, high


_BOUND_TEXT = {
    "unit": ("−1", "1"),
    "flag": ("0", "1"),
    "pos": ("−2A", "2A"),
    "far": ("−3A", "3A"),
    "sense": ("−R", "R"),
    "spring": ("−d_des", "R − d_des"),
}


def obs_table_markdown(with_ring: bool = True) -> str:
    """The observation table (index / name / meaning / min / max) as markdown; the ring
    fields (tasks with a spacing only) last."""
    rows = ["| index | name | meaning | min | max |", "| --- | --- | --- | --- | --- |"]
    for f in OBS_FIELDS + (RING_FIELDS if with_ring else ()):
        sl = OBS_INDEX[f.name]
        idx = str(sl.start) if f.size == 1 else f"{sl.start}–{sl.stop - 1}"
        lo, hi = _BOUND_TEXT[f.bound]
        rows.append(f"| {idx} | `{f.name}` | {f.meaning} | {lo} | {hi} |")
    return "\n".join(rows)
