"""A dynamic schedule that the episode cannot run as given is refused when the environment
is made, with a ``ValueError`` that names the argument, the time and the numbers: motions
too fast for a sampled check, a ``pose_fn`` or ``shape_index`` with invalid answers, bad
arguments, and episodes whose checks would allocate with their length."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from formation_env.config import TaskConfig
from formation_env.core import FormationCore
from formation_env.shapes import get_shape
from formation_env.task import registry
from formation_env.task.schedule import (
    FormationSchedule,
    FramedShape,
    FrameMotion,
    FramePose,
    curve_hull,
    curve_reach,
    curve_speed,
    step_times,
)


def _config(**changes) -> TaskConfig:
    return TaskConfig.from_kwargs(**{**registry.get_task("moving_v1").env_kwargs, **changes})


def _star(motion: FrameMotion) -> FormationSchedule:
    return FormationSchedule(("star",), motion=motion)


def _pose_fn_at_rest(t: np.ndarray) -> FramePose:
    n = t.size
    return FramePose(np.zeros((n, 2)), np.zeros(n), np.ones(n), np.zeros((n, 2)), np.zeros(n),
                     np.zeros(n))  # fmt: skip


def _nan_center_off_the_quarter_seconds(t: np.ndarray) -> FramePose:
    pose = _pose_fn_at_rest(t)
    pose.center[np.isclose(t, 12.35)] = np.nan
    return pose


def _nan_velocity(t: np.ndarray) -> FramePose:
    pose = _pose_fn_at_rest(t)
    pose.velocity[:] = np.nan
    return pose


def _nan_at_reset(t: np.ndarray) -> FramePose:
    pose = _pose_fn_at_rest(t)
    pose.center[t == 0.0] = np.nan
    return pose


def _velocity_of_three_columns(t: np.ndarray) -> FramePose:
    return _pose_fn_at_rest(t)._replace(velocity=np.zeros((t.size, 3)))


def _index_point_nine(t: np.ndarray) -> np.ndarray:
    return np.full(t.shape, 0.9)


def _index_two_after_a_second(t: np.ndarray) -> np.ndarray:
    return np.where(t > 1.0, 2, 0)


# ------------------------------------------------------------------ defect 1
def test_the_fit_check_sees_every_step_of_a_fast_motion():
    """A scale or a path faster than a 0.25 s sampling is checked at every step time; the
    reach and speed of the check are upper bounds, exact to the curve's sampling."""
    with pytest.raises(ValueError, match=r"reaches 4\.7 from the origin at t = .* outside"):
        FormationCore(_config(schedule=_star(FrameMotion(scale_range=(0.3, 4.0),
                                                         scale_period=0.5))))  # fmt: skip
    lap = FrameMotion(waypoints=registry.MOVING_PATH, speed=9.2 / 0.25)  # a lap in 0.25 s
    with pytest.raises(ValueError, match=r"moves at 36\.\d units/s .* bound 12"):
        FormationCore(_config(schedule=_star(lap)))
    with pytest.raises(ValueError, match="shrinks|smallest scale"):
        FormationCore(_config(schedule=_star(FrameMotion(scale_range=(0.01, 1.0),
                                                         scale_period=0.5))))  # fmt: skip
    # the bounds against 20,000 points of the curve at random poses: never below, and
    # above by at most the stated slack
    motion = FrameMotion(waypoints=registry.MOVING_PATH, speed=0.7, rotation_rate=1.3,
                         scale_range=(0.5, 1.5), scale_period=3.7, angle=0.4)  # fmt: skip
    pose = motion.pose(np.random.default_rng(0).uniform(0.0, 100.0, 200))
    for name in ("star", "heart"):
        shape, hull = get_shape(name), curve_hull(get_shape(name))
        fs = FramedShape(shape, *(np.asarray(a)[:, None] for a in pose))
        pts = fs.sample(20000)
        brute = np.abs(pts).max(axis=(1, 2))
        speed = np.linalg.norm(fs.frame_velocity(pts), axis=-1).max(axis=1)
        for bound, exact in ((curve_reach(hull, pose), brute),
                             (curve_speed(hull, pose, 0.0), speed)):  # fmt: skip
            assert np.all(bound >= exact) and np.all(bound - exact <= 3.0 * hull.slack)
    # the times are those of the core, bit for bit, in chunks
    times = np.concatenate(list(step_times(1000, 0.05, chunk=64)))
    np.testing.assert_array_equal(times, np.arange(1001) * 0.05)


# ------------------------------------------------------------------ defect 2
@pytest.mark.parametrize(
    ("pose_fn", "message"),
    [
        (_nan_center_off_the_quarter_seconds, r"pose_fn returned a non-finite center .* 12\.35"),
        (_nan_velocity, r"pose_fn returned a non-finite velocity"),
        (_nan_at_reset, r"pose_fn returned a non-finite center \[nan, nan\] at t = 0 s"),
        (_velocity_of_three_columns, r"pose_fn returned velocity of shape \(1201, 3\)"),
    ],
)
def test_pose_fn_answers_are_checked_at_every_step(pose_fn, message):
    with pytest.raises(ValueError, match=message):
        FormationCore(_config(schedule=_star(FrameMotion(pose_fn=pose_fn))))


# ------------------------------------------------------------------ defect 3
def test_checking_a_long_episode_does_not_allocate_with_its_length():
    """The checks of a moving target run over the episode in chunks: making an episode of
    200,000 steps allocates no more than one of 1200 (it took 20 bytes a step per pose and
    curve sample before, 2.5 GB at 10⁶ steps)."""
    peaks = []
    for max_cycles in (1200, 200_000):
        cfg = _config(max_cycles=max_cycles)
        tracemalloc.start()
        core = FormationCore(cfg)
        core.target_extent()
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        del core
    assert peaks[1] < peaks[0] + 16 * 2**20, peaks


# ------------------------------------------------------------------ minor
def test_schedule_arguments_of_the_wrong_kind_are_value_errors():
    with pytest.raises(ValueError, match=r"scale_range must be a pair \(low, high\), got 1\.0"):
        FrameMotion(scale_range=1.0)
    with pytest.raises(ValueError, match="switch_times must be a sequence of seconds, got None"):
        FormationSchedule(("star", "heart"), switch_times=None)


def test_shape_index_must_give_integers_in_range_over_the_whole_episode():
    fraction = FormationSchedule(("star", "heart"), shape_index=_index_point_nine)
    with pytest.raises(ValueError, match=r"shape_index returned 0\.9 at t = 0 s: not an integer"):
        FormationCore(_config(schedule=fraction))
    late = FormationSchedule(("star", "heart"), shape_index=_index_two_after_a_second)
    with pytest.raises(ValueError, match=r"returned 2 at t = 1\.05 s, outside the 2 shapes"):
        FormationCore(_config(schedule=late))  # at make, not at step 21


# ------------------------------------------------------------------ found here
def test_a_repeated_waypoint_is_refused_by_name():
    """Closing the path by hand (last = first) gave scipy's "x must be strictly increasing"
    from the spline, far from the argument."""
    with pytest.raises(ValueError, match=r"waypoints 3 and 0 are the same point \(0\.0, 0\.0\)"):
        FrameMotion(waypoints=((0, 0), (1, 0), (1, 1), (0, 0)), speed=0.1)
    with pytest.raises(ValueError, match=r"waypoints 1 and 2 are the same point"):
        FrameMotion(waypoints=((0, 0), (1, 0), (1, 0), (0, 1)), speed=0.1)


def test_a_speed_without_a_path_is_refused():
    """It was ignored: the frame stayed at the origin."""
    with pytest.raises(ValueError, match=r"speed=0\.3 needs waypoints"):
        FrameMotion(speed=0.3)


def test_a_curve_faster_than_the_observation_bound_is_refused():
    """A fast turn moved the star's tips at 24 units/s; ``frame_velocity`` was clipped
    to its bound of 12 without a word."""
    with pytest.raises(ValueError, match=r"moves at 24\.\d+ units/s at t = .* bound 12"):
        FormationCore(_config(schedule=_star(FrameMotion(rotation_rate=20.0))))


def test_the_shape_frame_grid_of_a_small_scale_is_bounded():
    """The closest-point grid covers the shape-frame image of the arena, which grows as
    1/s²: capped at four arena half-sizes (a robot outside takes the full search)."""
    core = FormationCore(_config(schedule=_star(FrameMotion(scale_range=(0.2, 1.0)))))
    assert core._grid_half == pytest.approx(4.0 * core.config.arena_half_size)
